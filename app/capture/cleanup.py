"""Clean-up edits on tracks: re-track one dot from a technician's fix, fill 2D gaps, gap list.

Each function returns new arrays (the caller keeps the old ones for undo).
"""

from __future__ import annotations

import cv2
import numpy as np

from app.capture.gaps import fill_gaps, find_gaps
from app.capture.patches import FrameMeasure, ncc
from app.capture.track import FILLED, MISSING, PREDICTED, TRACKED, TrackerSettings, Tracks


def retrack_dot(source, tracks: Tracks, dot: int, frame: int, uv, *,
                settings: TrackerSettings | None = None, frames=None) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """The technician put dot ``dot`` at pixel ``uv`` on ``frame`` (an index into the tracks):
    snap it to the dark centre there and follow it forward and backward with Lucas-Kanade
    (round-trip and appearance checks against its patch at the fix) until it is lost or meets a
    sample already tracked within a pixel. Returns new (positions (T, K, 2), flags (T, K))."""
    st = settings or TrackerSettings()
    pos = tracks.positions.copy()
    flags = tracks.flags.copy()
    T = tracks.n_frames
    get = (lambda i: frames[i]) if frames is not None else source.gray
    g = get(tracks.start + frame)
    meas = FrameMeasure(g, st.radius_px)
    q, con, ok = meas.refine(np.asarray(uv, dtype=np.float64).reshape(1, 2), iters=3)
    if not ok[0]:
        q = np.asarray(uv, dtype=np.float64).reshape(1, 2)
        con = np.array([1.0])
    if np.linalg.norm(q[0] - np.asarray(uv, float)) > 2 * st.radius_px:   # no dot near: as placed
        q = np.asarray(uv, dtype=np.float64).reshape(1, 2)
    pos[frame, dot] = q[0]
    flags[frame, dot] = TRACKED
    ref = meas.patches(q)
    ref_con = max(float(con[0]), 1.0)
    lk = dict(winSize=(st.win, st.win), maxLevel=st.levels,
              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))
    for step in (1, -1):
        t, prev_g, p = frame, g, q.astype(np.float32).reshape(1, 1, 2)
        while 0 <= t + step < T:
            t += step
            cur = get(tracks.start + t)
            b, s1, _ = cv2.calcOpticalFlowPyrLK(prev_g, cur, p, None, **lk)
            c, s2, _ = cv2.calcOpticalFlowPyrLK(cur, prev_g, b, None, **lk)
            if not (s1[0, 0] and s2[0, 0]) or np.linalg.norm(c - p) > st.fb_px:
                break
            m = FrameMeasure(cur, st.radius_px)
            r, cn, okr = m.refine(b.reshape(1, 2).astype(np.float64))
            if not okr[0] or cn[0] < st.min_contrast_share * ref_con or \
                    ncc(m.patches(r), ref)[0] < st.min_ncc:
                break
            if flags[t, dot] == TRACKED and np.linalg.norm(pos[t, dot] - r[0]) < 1.0:
                break                                   # joined the existing good track
            pos[t, dot] = r[0]
            flags[t, dot] = TRACKED
            prev_g, p = cur, r.astype(np.float32).reshape(1, 1, 2)
    return pos, flags


def fill_tracks_2d(tracks: Tracks, method: str = "relational", max_gap: int = 50,
                   dots=None) -> tuple[np.ndarray, np.ndarray]:
    """Fill the gaps (samples not tracked) of the tracks' pixels; filled samples get FILLED.
    ``dots`` restricts the fill to those dot indices. Returns new (positions, flags)."""
    valid = tracks.flags == TRACKED
    out, filled = fill_gaps(tracks.positions, valid, method, max_gap=max_gap)
    if dots is not None:
        keep = np.zeros(tracks.flags.shape[1], bool)
        keep[list(dots)] = True
        filled &= keep[None, :]
    pos = np.where(filled[..., None], out, tracks.positions)
    flags = np.where(filled, FILLED, tracks.flags).astype(np.uint8)
    return pos, flags


def gap_list(tracks: Tracks) -> list[tuple[str, int, int, str]]:
    """[(dot name, first frame, last frame, what fills it now)] of the samples not tracked,
    frames as take frame numbers; "what" is predicted / filled / missing (the commonest)."""
    out = []
    for k, a, b in find_gaps(tracks.flags == TRACKED):
        f = tracks.flags[a:b + 1, k]
        counts = {PREDICTED: (f == PREDICTED).sum(), FILLED: (f == FILLED).sum(),
                  MISSING: (f == MISSING).sum()}
        what = {PREDICTED: "predicted", FILLED: "filled", MISSING: "missing"}[
            max(counts, key=counts.get)]
        out.append((str(tracks.names[k]), tracks.start + a, tracks.start + b, what))
    return out
