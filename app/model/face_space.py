"""Face Space (SPEC step 3): faces of one template topology as points of a linear space.

This module starts with the projection of a novel face onto the reference persons, which the
personalised visemes (SPEC step 6) use: a face is approximated by the best affine combination
``sum_j w_j * reference_j`` with ``sum_j w_j = 1``. Units: millimetres; shapes are ``(n, 3)``
arrays on the template's skin vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class AffineProjection:
    """The result of :func:`affine_projection`.

    ``weights`` (N,) sum to one; ``approximation`` (n, 3) mm, ``sum_j weights[j] * ref_j``;
    ``residual`` (n,) mm, per-vertex distance from the face to its approximation; ``rank`` the
    dimension of the affine hull of the reference faces (N - 1 when they are in general
    position; smaller when the hull is degenerate, and then the weights are the solution closest
    to uniform, the one of minimum norm).
    """

    weights: np.ndarray
    approximation: np.ndarray
    residual: np.ndarray
    rank: int

    @property
    def rms(self) -> float:
        """Root mean square of the per-vertex residual, mm."""
        return float(np.sqrt(np.mean(self.residual ** 2)))


def affine_projection(references: np.ndarray, shape: np.ndarray, *,
                      vertices: np.ndarray | None = None, rcond: float = 1e-9) -> AffineProjection:
    """Orthogonal projection of ``shape`` onto the affine hull of ``references``.

    ``references`` (N, n, 3) mm, the reference persons' faces on one topology; ``shape`` (n, 3)
    mm, the novel face; ``vertices`` optional (k,) indices: fit on these vertices only (e.g. the
    face without the back of the head), while the approximation and residual cover all ``n``.
    Least squares through the SVD of the centred references: singular values below ``rcond``
    times the largest are treated as zero, which gives the minimum-norm weights on a degenerate
    hull (two identical references share their weight equally).
    """
    refs = np.asarray(references, dtype=np.float64)
    x = np.asarray(shape, dtype=np.float64)
    if refs.ndim != 3 or refs.shape[2] != 3 or refs.shape[0] < 1:
        raise ValueError(f"references must have shape (N, n, 3), got {refs.shape}")
    if x.shape != refs.shape[1:]:
        raise ValueError(f"the face has {x.shape[0] if x.ndim else 0} vertices, the references "
                         f"{refs.shape[1]}: they are not on the same topology")
    if not (np.all(np.isfinite(refs)) and np.all(np.isfinite(x))):
        raise ValueError("the faces contain NaN or infinite coordinates")
    n_ref = refs.shape[0]
    sel = slice(None) if vertices is None else np.asarray(vertices, dtype=np.int64)
    a_mat = refs[:, sel].reshape(n_ref, -1)
    mean = a_mat.mean(axis=0)
    d = (a_mat - mean).T                                          # (3k, N), columns sum to 0
    b = x[sel].reshape(-1) - mean
    u, s, vt = np.linalg.svd(d, full_matrices=False)
    keep = s > rcond * (s[0] if s.size and s[0] > 0 else 1.0)
    rank = int(np.count_nonzero(keep))
    coef = vt[keep].T @ ((u[:, keep].T @ b) / s[keep]) if rank else np.zeros(n_ref)
    # coef is orthogonal to the null space, which holds the all-ones vector, so it sums to zero
    weights = 1.0 / n_ref + coef - coef.mean()
    approx = np.tensordot(weights, refs, axes=1)
    residual = np.linalg.norm(x - approx, axis=1)
    return AffineProjection(weights=weights, approximation=approx, residual=residual, rank=rank)
