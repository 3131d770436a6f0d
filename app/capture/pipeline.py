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
from app.capture.track import (
    DOUBTFUL,
    FILLED,
    PREDICTED,
    TRACKED,
    TrackerSettings,
    Tracks,
    track_dots,
)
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


NO_DEPTH_NOTE = ("no depth frames: the dots are tracked in 2D only (pixels); lifting them to "
                 "3D needs registered depth frames (a recording folder with depth/) or a second "
                 "camera view")


def dot_prior(source, neutral_3d: np.ndarray) -> np.ndarray:
    """(K, 2) expected pixels of the neutral dots through the source's camera; without one (a
    plain video) the layout seen from the front (x right, y up, any scale: the assignment
    matches the scale and place to the dots it finds)."""
    cam = source.camera
    if cam is None:
        n = np.asarray(neutral_3d, dtype=np.float64)
        return np.stack([n[:, 0], -n[:, 1]], 1)
    return cam.project(cam.to_camera(neutral_3d))


@dataclass
class TrackResult:
    assignment: Assignment
    tracks: Tracks                # 2D, flags (filled samples marked FILLED)
    points_cam: np.ndarray        # (T, K, 3) camera frame, mm, after gap filling
    head_motion: np.ndarray       # (T, 4, 4) rigid motion relative to the start frame
    points_head: np.ndarray       # (T, K, 3) head motion removed (start frame's pose), mm
    names: np.ndarray
    notes: tuple[str, ...] = ()   # what the user should know (e.g. 2D only: no depth)


def run_tracking(source, *, template, settings: TrackerSettings | None = None, start: int = 0,
                 stop: int | None = None, fill: str | None = "relational", max_gap: int = 50,
                 layout=None,
                 progress: Callable[[float, str], None] | None = None,
                 cancelled: Callable[[], bool] | None = None) -> TrackResult:
    st = settings or TrackerSettings()
    neutral, names = layout_neutral_dots(source, template, layout)
    groups = np.array([n.rsplit("_", 1)[0] for n in names])
    prior = dot_prior(source, neutral)
    first = source.gray(start)                  # decoded once: detection and tracking share it
    det = detect_dots(first, st.radius_px)
    asg = assign_dots(det, prior, frame=start)
    shared = _FirstFrame(source, start, first)

    def sub(a, b):
        return (lambda f, m="": progress(a + (b - a) * f, m)) if progress else None

    guess = prior @ asg.affine[:, :2].T + asg.affine[:, 2]        # the layout through the fit
    tracks = track_dots(shared, asg.positions, names, neutral=neutral, settings=st, start=start,
                        stop=stop, progress=sub(0.0, 0.8), cancelled=cancelled,
                        start_guess=guess)
    notes: tuple[str, ...] = ()
    if not (source.has_depth and source.camera is not None):
        notes = (NO_DEPTH_NOTE,)
        if fill:                                # fill the gaps in the image instead
            from app.capture.cleanup import fill_tracks_2d

            tracks.positions, tracks.flags = fill_tracks_2d(
                tracks, "linear" if fill == "linear" else "spline" if fill == "spline"
                else "relational", max_gap=max_gap)
        if progress:
            progress(1.0, "done")
        T, K = tracks.flags.shape
        nan = np.full((T, K, 3), np.nan)
        return TrackResult(asg, tracks, nan, np.repeat(np.eye(4)[None], T, 0), nan.copy(),
                           names, notes)
    pts = lift_tracks(source, tracks, progress=sub(0.8, 0.95))
    valid = (tracks.flags == TRACKED) & np.isfinite(pts).all(2)
    if fill:
        pts_f, filled = fill_gaps(pts, valid, fill, max_gap=max_gap, rest=neutral)
        filled &= tracks.flags != DOUBTFUL          # doubtful samples stay (and are shown)
        tracks.flags[filled & (tracks.flags != TRACKED)] = FILLED
        # the filled 3D sample also gives the dot's pixel
        if source.camera is not None:
            f = filled & (tracks.flags == FILLED)
            tracks.positions[f] = source.camera.project(pts_f[f])
        pts = np.where(filled[..., None], pts_f, pts)
    keep = np.isin(tracks.flags, (TRACKED, PREDICTED, FILLED, DOUBTFUL))
    pts = np.where(keep[..., None], pts, np.nan)
    stable = np.isin(groups, STABLE_GROUPS)
    motion = head_motion(pts, stable)
    head = remove_head_motion(pts, motion)
    if progress:
        progress(1.0, "done")
    return TrackResult(asg, tracks, pts, motion, head, names, notes)


class _FirstFrame:
    """The source with its start frame already decoded (the tracker reads every frame once)."""

    def __init__(self, source, start: int, gray: np.ndarray):
        self._src, self._start, self._gray = source, start, gray
        self.n_frames, self.fps = source.n_frames, source.fps

    def gray(self, i: int) -> np.ndarray:
        return self._gray if i == self._start else self._src.gray(i)
