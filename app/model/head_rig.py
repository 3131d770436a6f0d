"""Jaw weights of the generic head's skin: which share of the mandible's motion each vertex
follows."""

from __future__ import annotations

import numpy as np

from app.model.head_grid import _Grid
from app.model.head_shape import P, _jaw_line, _sigmoid, _smoothstep


# ----------------------------------------------------------------------------- jaw weights
def _jaw_weights(verts: np.ndarray, n_grid: int, g: _Grid, info: dict, bag: np.ndarray,
                 bag_sign: np.ndarray) -> np.ndarray:
    """(n,) smooth weights: lower lip, chin, jaw line and the floor of the mouth follow the jaw."""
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
    return out
