"""Jaw weights of the generic head's skin: which share of the mandible's motion each vertex
follows."""

from __future__ import annotations

import numpy as np

from app.model.head.grid import _Grid
from app.model.head.shape import P, _jaw_line, _sigmoid, _smoothstep

# ----------------------------------------------------------------------------- jaw weights
_CORNER_RELAX_MM = 16.0   # radius around each mouth corner over which the weights relax


def _harmonic(w: np.ndarray, verts: np.ndarray, faces: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``w`` with its ``free`` entries replaced by the harmonic interpolation of the others over
    the mesh's edges (conductance 1/length): each free value the weighted mean of its neighbours."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 3]], f[:, [3, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    e = np.unique(np.sort(e, axis=1), axis=0)
    length = np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)
    c = 1.0 / np.maximum(length, 1e-3)
    n = len(verts)
    a = sp.coo_matrix((np.concatenate([c, c]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                np.concatenate([e[:, 1], e[:, 0]]))),
                      shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
    fi = np.where(free)[0]
    ki = np.where(~free)[0]
    rhs = -(lap[fi][:, ki] @ w[ki])
    out = w.copy()
    out[fi] = spsolve(lap[fi][:, fi].tocsc(), rhs)
    return np.clip(out, 0.0, 1.0)
def _jaw_weights(verts: np.ndarray, faces: np.ndarray, n_grid: int, g: _Grid, info: dict,
                 bag: np.ndarray, bag_sign: np.ndarray) -> np.ndarray:
    """(n,) smooth weights: lower lip, chin, jaw line and the floor of the mouth follow the jaw.

    A closed-form field (a sigmoid across a split line through the lip seam that runs on down
    and back to the ear, faded under the jaw line) is kept on the lips away from the corners,
    on the chin and far from the mouth; around the mouth corners and under the chin the weights
    are relaxed to a harmonic field (a resistor network with conductance 1/length on the mesh
    edges), so they fall off smoothly between the fixed parts: no step across the compressed
    lip rows at a corner (a pinch when the jaw opens) and no fold under the chin."""
    x, y, z = verts[:n_grid, 0], verts[:n_grid, 1], verts[:n_grid, 2]
    ax = np.abs(x)
    theta = np.arctan2(x, z)
    c_r, c_l = info["mouth"]
    xc = P.x_cheilion
    # split line: through the lip seam between the corners, then down and back to the ear
    split = np.where(ax <= xc, P.y_stomion, P.y_stomion - 0.9 * (ax - xc))
    split = np.maximum(split, P.y_stomion - 22.0)
    lateral = 1.0 - _smoothstep(0.9, 1.9, np.abs(theta))          # not behind the ramus
    soft = 2.5 + 0.5 * np.maximum(ax - xc, 0.0)   # wider blend on the cheeks
    w = _sigmoid((split - y) / soft) * lateral
    # under the jaw line the skin stays with the neck: the weight fades from the chin back to
    # the throat, so that opening stretches the submental skin instead of folding it
    below = _sigmoid((_jaw_line(theta) - y) / 3.0)
    w *= 1.0 - below * (1.0 - _smoothstep(52.0, 92.0, z))
    w *= 1.0 - _smoothstep(-105.0, -125.0, y)
    # exact split at the seam: lower lip rows 1, upper rows 0, corners shared
    j_ls, j_us = g.row("lower_seam"), g.row("upper_seam")
    cols = np.arange(g.nc)
    xm = g.pos[j_ls, :, 0]
    for j, val in ((j_ls, 1.0), (j_us, 0.0)):
        sel = (cols >= c_r) & (cols <= c_l)
        ii = g.idx(j, cols[sel])
        edge = _smoothstep(xc - 6.0, xc + 0.5, np.abs(xm[sel]))
        w[ii] = val * (1 - edge) + 0.5 * edge
    for j in range(g.row("upper_front"), g.nr):
        ii = g.idx(j, cols)
        w[ii] = np.minimum(w[ii], 0.5 * _smoothstep(xc + 14.0, xc, np.abs(g.pos[j, :, 0]))
                           * (j == g.row("upper_front")))
    out = np.zeros(len(verts))
    out[:n_grid] = np.clip(w, 0.0, 1.0)
    out[n_grid] = 0.0  # pole
    # mouth cavity: the floor follows the jaw, the roof the skull, blending towards the corners
    out[bag] = 0.5 - 0.5 * bag_sign       # the base of the neck (after the cavity) stays at 0
    free = np.zeros(len(verts), bool)
    xc = abs(float(g.pos[j_us, c_l, 0]))            # the corner as built (on a grid column)
    free[:n_grid] = (np.hypot(ax - xc, y - P.y_stomion) < _CORNER_RELAX_MM) & (z > 40.0)
    # under the chin, from the chin's front down to the throat (in front of the ramus)
    free[:n_grid] |= (y < _jaw_line(theta) + 6.0) & (y > -126.0) & (np.abs(theta) < 1.3) & (z > 0)
    # the lips between the corners keep their exact split (upper 0, lower 1)
    band = (ax < xc - 5.0) & (np.abs(y - P.y_stomion) < 12.0) & (z > 60.0)
    free[:n_grid] &= ~band
    rows = np.repeat(np.arange(g.nr), g.nc)
    out[:n_grid][band & (rows >= j_us)] = 0.0
    out[:n_grid][band & (rows <= j_ls) & (rows >= g.row("lower_border"))] = 1.0
    out = _harmonic(out, verts, faces, free)
    return out
