"""Distance from points to a triangle mesh (for fit figures): exact point-triangle distances
to the nearest candidates of a k-d tree over triangle centres. Units follow the inputs (mm)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _point_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(n,) distances of (n, 3) points to (n, 3)-cornered triangles (Ericson's region tests)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(invalid="ignore", divide="ignore"):
        den = va + vb + vc
        v = np.where(den != 0, vb / den, 0.0)
        w = np.where(den != 0, vc / den, 0.0)
        q = a + ab * v[:, None] + ac * w[:, None]                       # inside the face
        t_ab = np.clip(d1 / np.where(d1 - d3 != 0, d1 - d3, 1), 0, 1)
        t_ac = np.clip(d2 / np.where(d2 - d6 != 0, d2 - d6, 1), 0, 1)
        t_bc = np.clip((d4 - d3) / np.where((d4 - d3) + (d5 - d6) != 0,
                                            (d4 - d3) + (d5 - d6), 1), 0, 1)
    cands = [q, a, b, c, a + ab * t_ab[:, None], a + ac * t_ac[:, None],
             b + (c - b) * t_bc[:, None]]
    inside = (va >= 0) & (vb >= 0) & (vc >= 0) & (den > 0)
    dist = np.stack([np.linalg.norm(p - x, axis=1) for x in cands], axis=1)
    edge_best = dist[:, 1:].min(axis=1)
    return np.where(inside, dist[:, 0], edge_best)


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray,
                        k: int = 12) -> np.ndarray:
    """(n,) distance of each of (n, 3) ``points`` to the surface of (v, 3) ``vertices`` and
    (t, 3) ``triangles`` (checked against the ``k`` triangles with the nearest centres)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    tree = cKDTree(v[t].mean(axis=1))
    k = min(k, len(t))
    _, idx = tree.query(p, k=k)
    idx = np.asarray(idx).reshape(len(p), k)
    best = np.full(len(p), np.inf)
    for j in range(k):
        tri = t[idx[:, j]]
        best = np.minimum(best, _point_triangle(p, v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]))
    return best
