"""Radial basis function morphs with mixed kernels (SPEC step 2c).

A morph is a displacement field ``f(x) = sum_k w_k phi_k(|x - c_k|)`` (optionally plus an affine
part) that takes each centre ``c_k`` to ``c_k + d_k``. Each centre has its own kernel:

- ``"exp"``: ``exp(-r / s)``, a sharp, local kernel for anchors at high-curvature places (nose
  tip, mouth and eye corners): the influence falls off quickly (``s`` a few mm to ~15 mm);
- ``"hermite"``: the compact polynomial ``(1 - t)^4 (4 t + 1)`` with ``t = r / s`` (Wendland's
  C2 function, a Hermite-type smooth falloff with zero value and slope at ``r = s``), for anchors
  on smooth parts, with a large support (``s`` 40-100 mm).

Units: positions and supports in mm. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def kernel(r: np.ndarray, support: np.ndarray, sharp: np.ndarray) -> np.ndarray:
    """Kernel values for distances ``r`` (..., k) mm against per-centre ``support`` (k,) mm and
    ``sharp`` (k,) bool (True: exponential, False: Hermite-type compact)."""
    t = r / support
    e = np.exp(-t)
    tc = np.clip(t, 0.0, 1.0)
    w = (1.0 - tc) ** 4 * (4.0 * tc + 1.0)
    return np.where(sharp, e, w)


@dataclass
class RBFMorph:
    """A solved morph: ``centres`` (k, 3) mm, ``weights`` (k, 3), per-centre ``support`` (k,)
    mm and ``sharp`` (k,) bool, optional ``affine`` (4, 3) (rows: x, y, z, 1)."""

    centres: np.ndarray
    weights: np.ndarray
    support: np.ndarray
    sharp: np.ndarray
    affine: np.ndarray | None = None

    def __call__(self, points: np.ndarray, chunk: int = 20000) -> np.ndarray:
        """(n, 3) displacement in mm at (n, 3) points."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty_like(p)
        for a in range(0, len(p), chunk):
            q = p[a:a + chunk]
            if len(self.centres):
                d = np.sqrt(((q[:, None, :] - self.centres[None]) ** 2).sum(-1))
                out[a:a + chunk] = kernel(d, self.support, self.sharp) @ self.weights
            else:
                out[a:a + chunk] = 0.0
            if self.affine is not None:
                out[a:a + chunk] += np.column_stack([q, np.ones(len(q))]) @ self.affine
        return out

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) points moved by the morph."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p + self(p)


def solve_morph(centres: np.ndarray, displacements: np.ndarray, support, sharp, *,
                smoothing=0.0, affine: bool = False) -> RBFMorph:
    """The morph taking (k, 3) ``centres`` by (k, 3) ``displacements`` (mm).

    ``support`` and ``sharp`` are scalars or (k,) arrays (see :func:`kernel`); ``smoothing`` a
    scalar or (k,) ridge added to the diagonal (0 = interpolate exactly; larger values let
    uncertain anchors be approximated: for a confidence c use ``(1 - c) / c`` scale). With
    ``affine`` an affine part is fitted too (needs four or more centres not in a plane).
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(displacements, dtype=np.float64).reshape(-1, 3)
    k = len(c)
    s = np.broadcast_to(np.asarray(support, dtype=np.float64), (k,)).copy()
    sh = np.broadcast_to(np.asarray(sharp, dtype=bool), (k,)).copy()
    lam = np.broadcast_to(np.asarray(smoothing, dtype=np.float64), (k,))
    if k == 0:
        return RBFMorph(c, np.zeros((0, 3)), s, sh, None)
    r = np.sqrt(((c[:, None, :] - c[None]) ** 2).sum(-1))
    a = kernel(r, s[None, :], sh[None, :]) + np.diag(lam)
    if affine and k >= 4:
        p = np.column_stack([c, np.ones(k)])
        m = np.block([[a, p], [p.T, np.zeros((4, 4))]])
        rhs = np.vstack([d, np.zeros((4, 3))])
        sol = np.linalg.lstsq(m, rhs, rcond=None)[0]
        return RBFMorph(c, sol[:k], s, sh, sol[k:])
    try:
        w = np.linalg.solve(a, d)
    except np.linalg.LinAlgError:
        w = np.linalg.lstsq(a, d, rcond=None)[0]
    return RBFMorph(c, w, s, sh, None)
