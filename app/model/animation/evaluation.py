"""Realism metrics of synthetic speech against captured ground truth (SPEC step 10).

Both take skins on one topology, ``synth`` and ``truth`` (T, n, 3) mm, frame by frame:

* :func:`lip_vertex_error`: per frame the largest distance over the lip vertices, averaged
  over frames (the "lip vertex error" VOCA and FaceFormer report);
* :func:`mean_vertex_error`: the mean distance over the chosen vertices and all frames.
"""

from __future__ import annotations

import numpy as np


def _dist(synth: np.ndarray, truth: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
    s = np.asarray(synth, dtype=np.float64)
    g = np.asarray(truth, dtype=np.float64)
    if s.shape != g.shape or s.ndim != 3 or s.shape[2] != 3:
        raise ValueError(f"skins must both be (T, n, 3); got {s.shape} and {g.shape}")
    if idx is not None:
        s, g = s[:, idx], g[:, idx]
    return np.linalg.norm(s - g, axis=2)                    # (T, k)


def lip_vertex_error(synth: np.ndarray, truth: np.ndarray, lips: np.ndarray | None = None) -> float:
    """mm: mean over frames of the largest lip-vertex distance (``lips`` vertex indices)."""
    return float(_dist(synth, truth, lips).max(axis=1).mean())


def mean_vertex_error(synth: np.ndarray, truth: np.ndarray, idx: np.ndarray | None = None) -> float:
    """mm: mean distance over the vertices ``idx`` (default all) and all frames."""
    return float(_dist(synth, truth, idx).mean())


def lip_and_face_errors(synth: np.ndarray, truth: np.ndarray, lips: np.ndarray,
                        face: np.ndarray) -> tuple[float, float]:
    """(:func:`lip_vertex_error` on ``lips``, :func:`mean_vertex_error` on ``face``) from one
    distance computation."""
    d = _dist(synth, truth, None)
    return float(d[:, lips].max(axis=1).mean()), float(d[:, face].mean())
