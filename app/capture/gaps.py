"""Gap filling of marker trajectories, as mocap clean-up tools offer it.

All functions take ``points`` (T, K, D) (D = 2 px or 3 mm) and ``valid`` (T, K) bool, and
return the filled points and a (T, K) bool mask of the samples they filled. Gaps at the start
or end of a take (no sample on one side) are not filled, and gaps longer than ``max_gap``
frames are left alone.

- ``linear``: straight line between the samples either side of the gap.
- ``cubic``: a cubic spline through all valid samples of the dot (global interpolation).
- ``spline``: a cubic spline through ``context`` valid samples either side of the gap
  (local; follows the curvature at the gap's ends).
- ``relational``: the dot rides on its neighbours (the ``n_neighbours`` nearest dots present
  throughout the gap): its coordinates in their moving frame (rigid, Kabsch, for D = 3; affine
  for D = 2) are interpolated across the gap (cubic spline through ``context`` samples either
  side for gaps up to 2 * context frames, linearly for longer ones) and carried by the neighbours' motion at each frame of the gap, so the fill
  follows the face's motion and meets both ends exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from app.capture.lift import kabsch

METHODS = ("linear", "cubic", "spline", "relational")


def find_gaps(valid: np.ndarray) -> list[tuple[int, int, int]]:
    """(T, K) bool -> [(dot, first, last)] of interior runs of invalid samples (inclusive)."""
    v = np.asarray(valid, dtype=bool)
    T, K = v.shape
    out = []
    for k in range(K):
        col = v[:, k]
        if not col.any():
            continue
        first, last = np.flatnonzero(col)[[0, -1]]
        t = first
        while t <= last:
            if not col[t]:
                s = t
                while not col[t]:
                    t += 1
                out.append((k, s, t - 1))
            t += 1
    return out


def _relational(p, v, k, a, b, nb, context):
    """Fill dot k's gap a..b in the moving frame of its neighbours ``nb``: the dot's coordinates
    relative to them (rigid for 3D, affine for 2D, fitted against frame a-1) are interpolated
    across the gap (a cubic spline through ``context`` samples either side for gaps up to
    2 * context frames, a straight line beyond, where a spline overshoots), then carried by the
    neighbours' motion at each gap frame."""
    T = p.shape[0]
    lo, hi = max(0, a - context), min(T, b + 1 + context)
    ref = p[a - 1, nb]
    frames = [t for t in range(lo, hi) if v[t, nb].all() and (t < a or t > b) and v[t, k]]
    local, ts = [], []
    for t in frames:
        fwd, inv = _motion_pair(ref, p[t, nb])
        local.append(inv(p[t, k][None])[0])
        ts.append(t)
    ts = np.asarray(ts)
    local = np.asarray(local)
    idx = np.arange(a, b + 1)
    if len(ts) >= 4 and (ts < a).any() and (ts > b).any() and len(idx) <= 2 * context:
        loc = CubicSpline(ts, local, axis=0)(idx)
    else:
        loc = np.array([np.interp(idx, ts, local[:, c]) for c in range(local.shape[1])]).T
    out = np.empty((len(idx), p.shape[2]))
    for j, t in enumerate(idx):
        fwd, _ = _motion_pair(ref, p[t, nb])
        out[j] = fwd(loc[j][None])[0]
    return out


def _motion_pair(src: np.ndarray, dst: np.ndarray):
    """Maps src-frame -> dst-frame and back for the neighbours' motion (rigid 3D, affine 2D)."""
    if src.shape[1] == 3:
        r, t = kabsch(src, dst)
        return (lambda q: q @ r.T + t), (lambda q: (q - t) @ r)
    X = np.hstack([src, np.ones((len(src), 1))])
    sol = np.linalg.lstsq(X, dst, rcond=None)[0]              # (3, 2)
    A, c = sol[:2].T, sol[2]
    Ai = np.linalg.pinv(A)
    return (lambda q: q @ A.T + c), (lambda q: (q - c) @ Ai.T)


def fill_gaps(points: np.ndarray, valid: np.ndarray, method: str = "relational", *,
              max_gap: int = 250, context: int = 8, n_neighbours: int = 5,
              rest: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fill interior gaps; see the module docstring. ``rest`` (K, D) positions that define the
    neighbours (default: the mean of the valid samples)."""
    if method not in METHODS:
        raise ValueError(f"unknown gap filling method {method!r} (one of {', '.join(METHODS)})")
    p = np.array(points, dtype=np.float64)
    v = np.asarray(valid, dtype=bool) & np.isfinite(p).all(2)
    T, K, D = p.shape
    filled = np.zeros((T, K), bool)
    if rest is None:
        cnt = v.sum(0)[:, None]
        rest = np.where(cnt > 0, np.where(v[..., None], p, 0.0).sum(0) / np.maximum(cnt, 1),
                        np.nan)
    rest = np.nan_to_num(np.asarray(rest, dtype=np.float64), nan=1e9)
    for k, a, b in find_gaps(v):
        n = b - a + 1
        if n > max_gap:
            continue
        idx = np.arange(a, b + 1)
        vk = np.flatnonzero(v[:, k])
        if method == "linear":
            for c in range(D):
                p[idx, k, c] = np.interp(idx, vk, p[vk, k, c])
        elif method == "cubic":
            p[idx, k] = CubicSpline(vk, p[vk, k], axis=0)(idx)
        elif method == "spline":
            before = vk[vk < a][-context:]
            after = vk[vk > b][:context]
            ts = np.concatenate([before, after])
            p[idx, k] = CubicSpline(ts, p[ts, k], axis=0)(idx) if len(ts) >= 4 else \
                np.array([np.interp(idx, ts, p[ts, k, c]) for c in range(D)]).T
        else:
            ok = v[a - 1] & v[b + 1] & v[a:b + 1].all(0)
            ok[k] = False
            cand = np.flatnonzero(ok)
            need = 3 if D == 3 else 3
            if cand.size < need:                         # too few companions: local spline
                return_p, _ = fill_gaps(p[:, k:k + 1], v[:, k:k + 1], "spline", max_gap=max_gap,
                                        context=context)
                p[idx, k] = return_p[idx, 0]
            else:
                d = np.linalg.norm(rest[cand] - rest[k], axis=1)
                nb = cand[np.argsort(d)[:n_neighbours]]
                p[idx, k] = _relational(p, v, k, a, b, nb, context)
        filled[idx, k] = True
    return p, filled
