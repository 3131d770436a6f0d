"""Vertex normals of triangle meshes (numpy/scipy only), for exporters and renderers.

A mesh whose UV map has a seam carries two vertices at one position along it (the generic
head's back column, regions ``back_seam_left``/``back_seam_right``). Computed per vertex, each
copy would see only the faces on its own side and the shading would break along the seam, so
vertices at the same position share one normal here (:func:`coincident_groups`).
"""

from __future__ import annotations

import numpy as np

#: vertices closer than this (mm) on every axis count as one point for the normals
WELD_MM = 1e-4


def coincident_groups(vertices: np.ndarray) -> np.ndarray | None:
    """(n,) group id per vertex (vertices at the same position, to ``WELD_MM``, share one), or
    None when all positions differ."""
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) < 2:
        return None
    key = np.round(v / WELD_MM).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if counts.max() < 2:
        return None
    return inverse.reshape(-1)


def weld_matrix(vertices: np.ndarray):
    """(n, n) sparse matrix that sums a per-vertex quantity over the vertices at one position
    (identity when all positions differ), or None when there are no coincident vertices."""
    from scipy.sparse import csr_matrix

    grp = coincident_groups(vertices)
    if grp is None:
        return None
    n = len(grp)
    member = csr_matrix((np.ones(n), (np.arange(n), grp)), shape=(n, int(grp.max()) + 1))
    return (member @ member.T).tocsr()


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals of a triangle mesh; vertices on no triangle get
    +z (the facing direction), so every normal has unit length as glTF requires. Vertices at one
    position (a UV seam) get the same normal."""
    return batch_vertex_normals(np.asarray(vertices)[None], triangles)[0]


def batch_vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(k, n, 3) unit area-weighted vertex normals of ``k`` poses ``(k, n, 3)`` of one
    triangle mesh ``(t, 3)``; coincident vertices (found on the first pose) share a normal."""
    from scipy.sparse import csr_matrix

    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    k, n_v = v.shape[0], v.shape[1]
    fn = np.cross(v[:, t[:, 1]] - v[:, t[:, 0]], v[:, t[:, 2]] - v[:, t[:, 0]])  # (k, t, 3)
    inc = csr_matrix((np.ones(t.size), (t.ravel(), np.repeat(np.arange(len(t)), 3))),
                     shape=(n_v, len(t)))
    weld = weld_matrix(v[0]) if k else None
    if weld is not None:
        inc = weld @ inc
    n = (inc @ fn.transpose(1, 0, 2).reshape(len(t), -1)).reshape(n_v, k, 3).transpose(1, 0, 2)
    length = np.linalg.norm(n, axis=2)
    bad = length < 1e-12
    n[bad] = (0.0, 0.0, 1.0)
    length[bad] = 1.0
    return n / length[..., None]
