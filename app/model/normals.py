"""Vertex normals of triangle meshes (numpy/scipy only), for exporters and renderers."""

from __future__ import annotations

import numpy as np


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals of a triangle mesh; vertices on no triangle get
    +z (the facing direction), so every normal has unit length as glTF requires."""
    return batch_vertex_normals(np.asarray(vertices)[None], triangles)[0]


def batch_vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(k, n, 3) unit area-weighted vertex normals of ``k`` poses ``(k, n, 3)`` of one
    triangle mesh ``(t, 3)``."""
    from scipy.sparse import csr_matrix

    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    k, n_v = v.shape[0], v.shape[1]
    fn = np.cross(v[:, t[:, 1]] - v[:, t[:, 0]], v[:, t[:, 2]] - v[:, t[:, 0]])  # (k, t, 3)
    inc = csr_matrix((np.ones(t.size), (t.ravel(), np.repeat(np.arange(len(t)), 3))),
                     shape=(n_v, len(t)))
    n = (inc @ fn.transpose(1, 0, 2).reshape(len(t), -1)).reshape(n_v, k, 3).transpose(1, 0, 2)
    length = np.linalg.norm(n, axis=2)
    bad = length < 1e-12
    n[bad] = (0.0, 0.0, 1.0)
    length[bad] = 1.0
    return n / length[..., None]
