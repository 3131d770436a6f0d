"""Tracking quality against a simulated recording's ground truth (pixels, millimetres, swaps)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from app.capture.track import DOUBTFUL, FLAG_NAMES, PREDICTED, TRACKED, Tracks


def evaluate_2d(tracks: Tracks, gt_2d: np.ndarray, gt_visible: np.ndarray) -> dict:
    """Compare (T, K, 2) tracked pixels with the ground truth over the tracked frames.

    Returns: median / p95 error (px) of tracked samples of visible dots, median / p95 error of
    predicted samples (hidden dots, where the prediction is all there is), share of visible
    samples that are tracked, share of hidden-then-reappearing dots tracked again within 2
    frames, identity swaps (onsets of a tracked dot sitting on another dot's true position),
    and the share of samples per flag.
    """
    s = tracks.start
    T = tracks.n_frames
    gt = np.asarray(gt_2d, dtype=np.float64)[s:s + T]
    vis = np.asarray(gt_visible, dtype=bool)[s:s + T]
    err = np.linalg.norm(tracks.positions - gt, axis=2)
    tr = tracks.flags == TRACKED
    pr = tracks.flags == PREDICTED
    e_tr = err[tr & vis]
    e_pr = err[pr]
    # re-acquisition: dot hidden at r-1, visible at r (and stays visible for 3 frames)
    events = hits = 0
    for r in range(1, T - 2):
        back = (~vis[r - 1]) & vis[r] & vis[r + 1] & vis[r + 2]
        for i in np.flatnonzero(back):
            events += 1
            w = slice(r, min(r + 3, T))
            if np.any(tr[w, i] & (err[w, i] < 2.0)):
                hits += 1
    swaps_onsets = int(swap_onsets(swap_samples(tracks, gt_2d), tr).sum())
    def pct(a, q):
        return float(np.percentile(a, q)) if a.size else float("nan")
    return {"median_px": pct(e_tr, 50), "p95_px": pct(e_tr, 95),
            "pred_median_px": pct(e_pr, 50), "pred_p95_px": pct(e_pr, 95),
            "visible_tracked_share": float((tr & vis).sum() / max(vis.sum(), 1)),
            "reacquired_share": hits / events if events else float("nan"),
            "reappear_events": events, "swaps": swaps_onsets,
            "swaps_incl_doubtful": int(swap_onsets(swap_samples(tracks, gt_2d),
                                                   tr | (tracks.flags == DOUBTFUL)).sum()),
            **{f"share_{FLAG_NAMES[f]}": float((tracks.flags == f).mean()) for f in FLAG_NAMES}}


def evaluate_3d(points: np.ndarray, gt_3d: np.ndarray, gt_visible: np.ndarray, start: int = 0
                ) -> dict:
    """(T, K, 3) lifted dots (camera frame, mm, NaN = none) vs ground truth: median / p95 mm
    over visible dots with a 3D point, and the share of visible samples that have one."""
    T = points.shape[0]
    gt = np.asarray(gt_3d, dtype=np.float64)[start:start + T]
    vis = np.asarray(gt_visible, dtype=bool)[start:start + T]
    e = np.linalg.norm(points - gt, axis=2)
    ok = vis & np.isfinite(e)
    v = e[ok]
    return {"median_mm": float(np.median(v)) if v.size else float("nan"),
            "p95_mm": float(np.percentile(v, 95)) if v.size else float("nan"),
            "lifted_share": float(ok.sum() / max(vis.sum(), 1))}


def swap_samples(tracks: Tracks, gt_2d: np.ndarray) -> np.ndarray:
    """(T, K) bool: the sample sits on another dot's true position (nearer to it than to its
    own by more than a pixel), whatever its flag."""
    s, T = tracks.start, tracks.n_frames
    gt = np.asarray(gt_2d, dtype=np.float64)[s:s + T]
    K = gt.shape[1]
    out = np.zeros((T, K), bool)
    err = np.linalg.norm(tracks.positions - gt, axis=2)
    for t in range(T):
        d, j = cKDTree(gt[t]).query(np.nan_to_num(tracks.positions[t], nan=-1e6))
        out[t] = (j != np.arange(K)) & (err[t] > d + 1.0)
    return out


def swap_onsets(swapped: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """(T, K) bool onsets of runs of ``swapped & counted`` samples (an identity swap starts)."""
    sw = swapped & counted
    prev = np.vstack([np.zeros((1, sw.shape[1]), bool), sw[:-1]])
    return sw & ~prev


def flag_quality(tracks: Tracks, gt_2d: np.ndarray) -> dict:
    """How well the doubtful flags find identity swaps on a take tracked with the check on and
    the repair off (the positions are then those of the unchecked tracker):

    precision: share of doubtful samples that sit on another dot's true position;
    recall: share of swap runs (consecutive swapped samples of a dot, tracked or doubtful)
    with at least one doubtful sample; also the counts."""
    sw = swap_samples(tracks, gt_2d)
    doubt = tracks.flags == DOUBTFUL
    shown = doubt | (tracks.flags == TRACKED)
    runs = flagged = 0
    T, K = sw.shape
    for k in range(K):
        col = sw[:, k] & shown[:, k]
        t = 0
        while t < T:
            if col[t]:
                a = t
                while t < T and col[t]:
                    t += 1
                runs += 1
                flagged += int(doubt[a:t, k].any())
            else:
                t += 1
    n_d = int(doubt.sum())
    return {"doubtful_samples": n_d, "doubtful_on_swaps": int((doubt & sw).sum()),
            "precision": float((doubt & sw).sum() / n_d) if n_d else float("nan"),
            "swap_runs": runs, "swap_runs_flagged": flagged,
            "recall": flagged / runs if runs else float("nan")}


def strict_visibility(gt, triangles: np.ndarray, tol_mm: float = 0.2) -> np.ndarray:
    """(T, K) bool: the recorded visibility of a simulated take, tightened where its z-buffer
    test is too lenient.

    The renderer counts a disc sample as seen when the z-buffer is not more than 2 mm in front
    of it, so a dot on the lower lip with the upper lip pressed 1-2 mm in front of it (a
    bilabial closure, the lips rolling in) counts as visible though the image shows skin there
    and no dot. Here each of the dot's 9 disc samples (:func:`app.model.head.dot_layout.
    dot_samples`) is ray-cast against the frame's skin (``gt.vertices`` through
    ``gt.head_to_camera``, ``triangles`` the template's): it is seen when no skin lies more
    than ``tol_mm`` in front of it along its camera ray (the sample is on the rendered mesh,
    so its own surface is met at its own depth). A dot is visible when the recording says so
    (teeth, grazing angle), at least half of its samples are seen this way and its surface
    faces the camera."""
    from types import SimpleNamespace

    from app.model.head.dot_layout import DotLayout, dot_samples, triangle_normals

    tris = np.asarray(triangles, dtype=np.int64)
    K = gt.n_dots
    radius = np.asarray(gt.meta.get("dot_radius_mm", [2.0] * K), dtype=np.float64)
    layout = DotLayout(gt.dot_names, gt.dot_triangles, gt.dot_bary,
                       np.asarray(gt.meta.get("dot_groups", [""] * K)), radius)
    s_tris, s_bary = dot_samples(layout, SimpleNamespace(
        vertices=np.asarray(gt.neutral_vertices, dtype=np.float64), triangles=lambda: tris))
    out = np.asarray(gt.dots_visible, dtype=bool).copy()
    for t in range(gt.n_frames):
        H = np.asarray(gt.head_to_camera[t], dtype=np.float64)
        V = np.asarray(gt.vertices[t], dtype=np.float64) @ H[:3, :3].T + H[:3, 3]
        corners = V[tris[s_tris]]                                         # (K, S, 3, 3)
        pts = np.einsum("ksj,ksjc->ksc", s_bary, corners).reshape(-1, 3)
        seen = _first_surface(V, tris, pts, tol_mm).reshape(K, -1).mean(1) >= 0.5
        n = triangle_normals(V, tris[gt.dot_triangles])                    # (K, 3)
        c = np.einsum("kj,kjc->kc", gt.dot_bary, V[tris[gt.dot_triangles]])
        facing = np.einsum("kc,kc->k", n, -c) > 0
        out[t] &= seen & facing
    return out


def _first_surface(V: np.ndarray, tris: np.ndarray, pts: np.ndarray, tol_mm: float
                   ) -> np.ndarray:
    """(n,) bool: no triangle of the mesh (camera frame, the camera at the origin) crosses the
    ray from the camera to each point more than ``tol_mm`` before it."""
    z = np.maximum(V[:, 2], 1e-6)
    uv = V[:, :2] / z[:, None]                                       # normalised image coords
    tuv = uv[tris]
    cen = tuv.mean(1)
    reach = np.linalg.norm(tuv - cen[:, None], axis=2).max(1)
    q = pts[:, :2] / np.maximum(pts[:, 2:3], 1e-6)
    # small triangles through a tree on their centres, the few big ones against every point
    r0 = float(np.percentile(reach, 95))
    small = np.flatnonzero(reach <= r0)
    big = np.flatnonzero(reach > r0)
    cand = cKDTree(cen[small]).query_ball_point(q, r0 + 1e-9)
    ii = np.repeat(np.arange(len(pts)), [len(c) for c in cand])
    jj = small[np.fromiter((j for c in cand for j in c), dtype=np.int64, count=len(ii))]
    ii = np.concatenate([ii, np.repeat(np.arange(len(pts)), len(big))])
    jj = np.concatenate([jj, np.tile(big, len(pts))])
    near = np.linalg.norm(q[ii] - cen[jj], axis=1) <= reach[jj]
    ii, jj = ii[near], jj[near]
    seen = np.ones(len(pts), bool)
    if not len(ii):
        return seen
    dist = np.linalg.norm(pts[ii], axis=1)
    d = pts[ii] / dist[:, None]
    a, b, c = V[tris[jj, 0]], V[tris[jj, 1]], V[tris[jj, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("nc,nc->n", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = -a
    u = np.einsum("nc,nc->n", s, p) * inv
    qv = np.cross(s, e1)
    v = np.einsum("nc,nc->n", d, qv) * inv
    tt = np.einsum("nc,nc->n", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (tt > 0) & (tt < dist - tol_mm)
    seen[ii[hit]] = False
    return seen
