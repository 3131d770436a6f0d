"""The whole Track stage headless: detect, assign, track, lift to 3D, remove head motion, fill.

Used by ``viseme-studio track`` and the benchmark (the GUI calls the same functions).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.capture.dot_detect import Assignment, assign_dots, detect_dots
from app.capture.gaps import fill_gaps
from app.capture.lift import STABLE_GROUPS, head_motion, lift_tracks, remove_head_motion
from app.capture.track import FILLED, PREDICTED, TRACKED, TrackerSettings, Tracks, track_dots
from app.errors import UserError


def layout_neutral_dots(source, template, layout=None) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) dot centres on the neutral face in the head frame (mm) and their (K,) names.

    From a simulated take's ground truth (the layout the dots were painted by), or from a
    :class:`app.model.head.dot_layout.DotLayout` on ``template``'s neutral skin. ``template``:
    the head template the take's skin and dots are on (the caller loads it: capture code does
    not read template files).
    """
    if template is None:
        raise ValueError("layout_neutral_dots needs the template the take is on")
    if layout is not None:
        return layout.positions(template.vertices, template.triangles()), layout.names
    gt = source.groundtruth
    if gt is None:
        raise UserError(f"{source.path}: no dot layout given and the recording has no "
                        f"groundtruth.npz naming its dots (pass --layout DOTS.json)")
    tris = template.triangles()
    corners = np.asarray(gt.neutral_vertices, dtype=np.float64)[tris[gt.dot_triangles]]
    return np.einsum("kj,kjc->kc", gt.dot_bary, corners), np.asarray(gt.dot_names).astype(str)


def dot_prior(source, neutral_3d: np.ndarray) -> np.ndarray:
    """(K, 2) expected pixels of the neutral dots through the source's camera."""
    cam = source.camera
    if cam is None:
        raise UserError(f"{source.path}: camera intrinsics are needed to place the dot layout")
    return cam.project(cam.to_camera(neutral_3d))


@dataclass
class TrackResult:
    assignment: Assignment
    tracks: Tracks                # 2D, flags (filled samples marked FILLED)
    points_cam: np.ndarray        # (T, K, 3) camera frame, mm, after gap filling
    head_motion: np.ndarray       # (T, 4, 4) rigid motion relative to the start frame
    points_head: np.ndarray       # (T, K, 3) head motion removed (start frame's pose), mm
    names: np.ndarray


def run_tracking(source, *, template, settings: TrackerSettings | None = None, start: int = 0,
                 stop: int | None = None, fill: str | None = "relational", max_gap: int = 50,
                 layout=None,
                 progress: Callable[[float, str], None] | None = None,
                 cancelled: Callable[[], bool] | None = None) -> TrackResult:
    st = settings or TrackerSettings()
    neutral, names = layout_neutral_dots(source, template, layout)
    groups = np.array([n.rsplit("_", 1)[0] for n in names])
    prior = dot_prior(source, neutral)
    det = detect_dots(source.gray(start), st.radius_px)
    asg = assign_dots(det, prior, frame=start)

    def sub(a, b):
        return (lambda f, m="": progress(a + (b - a) * f, m)) if progress else None

    tracks = track_dots(source, asg.positions, names, neutral=neutral, settings=st, start=start,
                        stop=stop, progress=sub(0.0, 0.8), cancelled=cancelled)
    pts = lift_tracks(source, tracks, progress=sub(0.8, 0.95))
    valid = (tracks.flags == TRACKED) & np.isfinite(pts).all(2)
    if fill:
        pts_f, filled = fill_gaps(pts, valid, fill, max_gap=max_gap, rest=neutral)
        tracks.flags[filled & (tracks.flags != TRACKED)] = FILLED
        # the filled 3D sample also gives the dot's pixel
        if source.camera is not None:
            f = filled & (tracks.flags == FILLED)
            tracks.positions[f] = source.camera.project(pts_f[f])
        pts = np.where(filled[..., None], pts_f, pts)
    keep = np.isin(tracks.flags, (TRACKED, PREDICTED, FILLED))
    pts = np.where(keep[..., None], pts, np.nan)
    stable = np.isin(groups, STABLE_GROUPS)
    motion = head_motion(pts, stable)
    head = remove_head_motion(pts, motion)
    if progress:
        progress(1.0, "done")
    return TrackResult(asg, tracks, pts, motion, head, names)
