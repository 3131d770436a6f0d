"""Clean-up edits on tracks: re-track one dot from a technician's fix, fill 2D gaps, gap list,
swap two dots' identities from a frame on, delete and fill a stretch, fix a start-frame
assignment, find the next doubtful sample, take in markers from other systems.

Each function returns new arrays (the caller keeps the old ones for undo).
"""

from __future__ import annotations

import cv2
import numpy as np

from app.capture.gaps import fill_gaps, find_gaps
from app.capture.patches import FrameMeasure, ncc
from app.capture.track import (
    DOUBTFUL,
    FILLED,
    MISSING,
    PREDICTED,
    TRACKED,
    TrackerSettings,
    Tracks,
)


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


def swap_identities(tracks: Tracks, a: int, b: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """Dots ``a`` and ``b`` exchange their samples from ``frame`` (an index into the tracks) to
    the end: the fix of an identity swap that started there. Doubtful samples of the two become
    tracked (the technician has decided). Returns new (positions, flags)."""
    if a == b:
        raise ValueError("pick two different dots to swap")
    pos = tracks.positions.copy()
    flags = tracks.flags.copy()
    pos[frame:, [a, b]] = pos[frame:, [b, a]]
    flags[frame:, [a, b]] = flags[frame:, [b, a]]
    d = flags[frame:, [a, b]]
    d[d == DOUBTFUL] = TRACKED
    flags[frame:, [a, b]] = d
    return pos, flags


def delete_stretch(tracks: Tracks, dot: int, first: int, last: int, method: str = "relational",
                   max_gap: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Delete dot ``dot``'s samples ``first..last`` (indices into the tracks, inclusive) and
    fill the stretch by ``method`` (relational / spline / linear, from the tracked samples
    around it; "none" leaves it missing). Samples the method cannot fill (the stretch touches
    the take's start or end) are left missing. Returns new (positions, flags)."""
    first, last = sorted((int(first), int(last)))
    first, last = max(first, 0), min(last, tracks.n_frames - 1)
    pos = tracks.positions.copy()
    flags = tracks.flags.copy()
    pos[first:last + 1, dot] = np.nan
    flags[first:last + 1, dot] = MISSING
    if method != "none":
        valid = flags == TRACKED
        out, filled = fill_gaps(pos, valid, method, max_gap=max_gap)
        mine = np.zeros_like(filled)
        mine[first:last + 1, dot] = filled[first:last + 1, dot]
        pos[mine] = out[mine]
        flags[mine] = FILLED
    return pos, flags


def fix_start_assignment(source, tracks: Tracks, dot: int, uv, *,
                         settings: TrackerSettings | None = None, frames=None
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The technician says dot ``dot`` is the blob at pixel ``uv`` in the start frame (the
    tracks' first frame). If another dot was assigned that blob, the two exchange their whole
    tracks (the start frame's assignment swapped them); otherwise the dot's old track is
    dropped and it is tracked afresh from the blob. Returns new (positions, flags)."""
    st = settings or TrackerSettings()
    g = (frames[tracks.start] if frames is not None else source.gray(tracks.start))
    q, _, ok = FrameMeasure(g, st.radius_px).refine(np.asarray(uv, float).reshape(1, 2), iters=3)
    q = q[0] if ok[0] else np.asarray(uv, float)
    d = np.linalg.norm(tracks.positions[0] - q, axis=1)
    d[dot] = np.inf
    d[~np.isfinite(d)] = np.inf
    other = int(np.argmin(d))
    if d[other] < 2 * st.radius_px:
        return swap_identities(tracks, dot, other, 0)
    cleared = Tracks(tracks.positions.copy(), tracks.flags.copy(), tracks.names, tracks.fps,
                     tracks.start)
    cleared.positions[:, dot] = np.nan
    cleared.flags[:, dot] = MISSING
    return retrack_dot(source, cleared, dot, 0, q, settings=st, frames=frames)


def next_flagged(flags: np.ndarray, after: int, backwards: bool = False,
                 state: int = DOUBTFUL) -> tuple[int, int] | None:
    """(frame index, dot) of the first sample in ``state`` that starts a run of such samples
    after frame index ``after`` (before it with ``backwards``), wrapping round the take;
    None when there is none."""
    f = np.asarray(flags) == state
    if not f.any():
        return None
    onset = f & ~np.vstack([np.zeros((1, f.shape[1]), bool), f[:-1]])
    frames_with = np.flatnonzero(onset.any(1))
    if backwards:
        before = frames_with[frames_with < after]
        t = int(before[-1]) if before.size else int(frames_with[-1])
    else:
        later = frames_with[frames_with > after]
        t = int(later[0]) if later.size else int(frames_with[0])
    return t, int(np.flatnonzero(onset[t])[0])


def markers_to_tracks(ms) -> Tracks:
    """A :class:`app.io.markers.MarkerSet` (3D trajectories from another system) as tracks to
    clean in the Track tab: positions (T, K, 3) mm, the markers' flags."""
    return Tracks(np.asarray(ms.points, dtype=np.float64), np.asarray(ms.flags, np.uint8).copy(),
                  np.asarray(ms.labels).astype(str), float(ms.rate), 0,
                  meta={"imported": True})
