"""UV map and default texture of the generic head (cylinder map with a gap for the mouth)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from app.model.head.grid import _Grid, nostril_depth
from app.model.head.shape import P, _brow_y, _gauss, _smoothstep

# ----------------------------------------------------------------------------- UVs + texture
_V_GAP = 0.04  # texture space left between the two lip seam rows: the inside of the mouth
_V_CAP = 0.012  # texture strip under the lowest row: the base of the neck
_CORNER_TIP_MM = 0.5  # the red lip ends this far beyond the inner mouth corner (FP 2.4/2.5)


def _uv(g: _Grid, info: dict, bag_sign: np.ndarray, n_rings: int, n_cap_rings: int
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cylinder map: u from the column angle, v from the nominal row height, with a gap of
    ``_V_GAP`` between the lip seam rows that holds the mouth cavity (its rings map into it) and
    a strip ``_V_CAP`` under the lowest row for the base of the neck (rings, then the centre).
    Order: grid, pole, cavity rings, cavity centre, neck base rings, neck base centre."""
    u_cols = (g.theta + np.pi) / (2 * np.pi)
    yn = g.y_nominal
    v_rows = _V_CAP + (1.0 - _V_GAP - _V_CAP - 0.002) * (yn - yn[0]) / (P.y_top - yn[0])
    j_us = g.row("upper_seam")
    v_rows[j_us:] += _V_GAP
    uv = np.stack(np.meshgrid(u_cols, v_rows), axis=-1).reshape(-1, 2)
    pole = np.array([[0.5, 1.0 - 0.002]])
    c_r, c_l = info["mouth"]
    u_loop = np.concatenate([u_cols[c_r:c_l + 1], u_cols[c_l:c_r - 1:-1]])
    v_lo, v_up = v_rows[j_us - 1], v_rows[j_us]
    mid = 0.5 * (v_lo + v_up)
    rings = []
    sign = np.sign(bag_sign[: len(u_loop)] + 1e-12 * np.concatenate(
        [np.ones(c_l - c_r + 1), -np.ones(c_l - c_r + 1)]))
    for k in range(1, n_rings + 1):
        depth = 0.5 * _V_GAP * k / (n_rings + 1)
        rings.append(np.column_stack([u_loop, np.where(sign > 0, v_up - depth, v_lo + depth)]))
    centre = np.array([[0.5 * (u_cols[c_r] + u_cols[c_l]), mid]])
    # (kept a few texels off v = 0: a repeating texture would blend in the top row there)
    v_in = 0.004
    cap = [np.column_stack([u_cols, np.full(g.nc, v_in + (_V_CAP - v_in) * (1.0 - (i + 1)
                                                                            / (n_cap_rings + 1)))])
           for i in range(n_cap_rings)]
    cap_centre = np.array([[0.5, v_in]])
    return np.concatenate([uv, pole] + rings + [centre] + cap + [cap_centre]), u_cols, v_rows


def vermilion_outline(g: _Grid, info: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]:
    """The red lip's outline at rest from the grid: (xs, y_upper, y_lower, y_mid) (k,) mm,
    sampled at the lip columns from the right mouth corner to the left one and at
    ``_CORNER_TIP_MM`` beyond each corner, where upper and lower border meet the mid line."""
    c_r, c_l = info["mouth"]
    cols = np.arange(c_r, c_l + 1)
    jb, jt = g.row("lower_border"), g.row("upper_border")
    j_us, j_ls = g.row("upper_seam"), g.row("lower_seam")
    xs = g.pos[j_us, cols, 0]
    mid = 0.5 * (g.pos[j_us, cols, 1] + g.pos[j_ls, cols, 1])
    yu, yl = g.pos[jt, cols, 1], g.pos[jb, cols, 1]
    tip = np.array([xs[0] - _CORNER_TIP_MM, xs[-1] + _CORNER_TIP_MM])
    return (np.concatenate([tip[:1], xs, tip[1:]]), np.concatenate([mid[:1], yu, mid[-1:]]),
            np.concatenate([mid[:1], yl, mid[-1:]]), np.concatenate([mid[:1], mid, mid[-1:]]))


def _vermilion_alpha(g: _Grid, info: dict, x, y, z) -> np.ndarray:
    """Opacity of the lip colour at rest positions (x, y, z) mm: 1 inside the vermilion outline,
    0 more than 0.5 mm outside it, only on the front of the face."""
    xs, yu, yl, mid = vermilion_outline(g, info)
    x_out = xs[-1]
    ym = np.interp(x, xs, mid)
    top = np.interp(x, xs, yu)
    bot = np.interp(x, xs, yl)
    inside = np.minimum(top - y, y - bot)              # mm, > 0 inside the outline
    inside = np.where(np.abs(x) < x_out, inside, -(np.abs(x) - x_out) - np.abs(y - ym))
    return _smoothstep(-0.5, 0.4, inside) * (z > 60.0)


def _texture(g: _Grid, info: dict, u_cols, v_rows, size: int, seed: int) -> np.ndarray:
    """(size, size, 3) uint8 default skin texture; image row 0 is v = 1 (top of the head)."""
    h = w = size
    v = 1.0 - (np.arange(h) + 0.5) / h
    u = (np.arange(w) + 0.5) / w
    cf = np.interp(u, u_cols, np.arange(g.nc))
    rf = np.interp(v, v_rows, np.arange(g.nr))
    interp = RegularGridInterpolator((np.arange(g.nr), np.arange(g.nc)), g.pos)
    R, C = np.meshgrid(rf, cf, indexing="ij")
    p = interp(np.stack([R, C], axis=-1).reshape(-1, 2)).reshape(h, w, 3)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    ax = np.abs(x)
    theta = np.arctan2(x, z)
    skin = np.array([222.0, 176.0, 152.0])
    img = np.broadcast_to(skin, (h, w, 3)).copy()
    # gentle colour variation: warmer cheeks, nose and ears, paler forehead
    for sx in (1.0, -1.0):
        blush = _gauss(x - sx * 40.0, 13.0) * _gauss(y + 5.0, 14.0) * (z > 20)
        img += blush[..., None] * np.array([8.0, -12.0, -10.0])
    img += (_gauss(x, 10.0) * _gauss(y + 2.0, 10.0) * (z > 60))[..., None] * [6, -8, -8]
    img += (_smoothstep(0.9, 1.3, np.abs(theta)) * _gauss(y - 4.0, 30.0)
            * _smoothstep(1.9, 1.5, np.abs(theta)))[..., None] * [4, -8, -6]
    # lips: the red part between the vermilion borders, tapering to a point at each mouth
    # corner; a mask in 3D (mm) that follows the border rows, so no colour reaches the
    # skin past the corners or above and below the borders
    a = _vermilion_alpha(g, info, x, y, z)[..., None]
    lipcol = np.array([184.0, 96.0, 96.0])
    c_r, c_l = info["mouth"]
    img = img * (1 - a) + lipcol * a
    # eyebrows
    by = _brow_y(ax)
    thick = 2.8 + 1.2 * _gauss(ax - 18.0, 7.0) - 1.2 * _smoothstep(40.0, 56.0, ax)
    brow = _smoothstep(1.0, 0.45, np.abs(y - by - 0.8 * _gauss(ax - 14.0, 4.0)) / thick) \
        * _smoothstep(6.0, 13.5, ax) * _smoothstep(58.0, 46.0, ax) * (z > 30)
    brow = brow * (0.75 + 0.25 * _smoothstep(30.0, 16.0, ax))
    img = img * (1 - 0.9 * brow[..., None]) + 0.9 * brow[..., None] * np.array([66.0, 47, 36])
    # lid margins a little darker, nostrils dark
    j_lo, j_up = g.row("lid_lower"), g.row("lid_upper")
    for lo, hi, _, _ in info["eyes"].values():
        for jname in ("lid_upper", "lid_lower"):
            j = g.row(jname)
            m = (np.abs(R - j) < 0.25) & (C >= lo + 0.5) & (C <= hi - 0.5)
            img[m] = img[m] * 0.8
        # the corner pockets between the lid margins: moist pink
        m = (R > j_lo) & (R < j_up) & (((C >= lo) & (C <= lo + 1)) | ((C >= hi - 1) & (C <= hi)))
        img[m] = np.array([196.0, 120.0, 118.0])
    # the nostril cavities darken with depth (the vertices lifted into the nose)
    z_tip = float(g.pos[:, g.nc // 2, 2].max())
    j_sub, j_ala = g.row("subnasale"), g.row("ala")
    band = (R > j_sub) & (R < j_ala)
    # the rest position before the lift: the lift moved the underside up and back
    deep = np.where(band, nostril_depth(x, z + 0.3 * P.nostril_depth, z_tip), 0.0) / P.nostril_depth
    n = _smoothstep(0.25, 0.9, deep)
    img = img * (1 - 0.7 * n[..., None]) + 0.7 * n[..., None] * np.array([118.0, 64.0, 58.0])
    # short hair on the scalp
    ath = np.abs(theta)
    hairline = np.interp(ath, [0.0, 0.5, 0.9, 1.2, 1.45, 1.75, 2.1, 2.5, np.pi],
                         [92.0, 88.0, 72.0, 58.0, 52.0, 50.0, 10.0, -30.0, -38.0])
    hair = _smoothstep(-3.0, 3.0, y - hairline)
    # keep the ears bare
    yc_e, zc_e = P.ear_centre
    eu = (z - zc_e) / (P.ear_width / 2.0)
    ev = ((y - yc_e) + 0.25 * (z - zc_e)) / (P.ear_length / 2.0)
    er = np.where(ax > 45, np.sqrt(eu * eu + ev * ev), 10.0)
    ear = _smoothstep(1.35, 1.1, er)
    hair = hair * (1 - ear)
    # shade the ear: the helix (a lighter rim) and the groove inside it (scapha) run as a C over
    # the top and down the back, open to the front where the helix roots above the concha; a
    # lighter antihelix inside, the dark concha and ear canal in front, a pinker lobe below
    c_open = 1.0 - _smoothstep(0.15, 0.55, eu) * _smoothstep(0.45, -0.1, ev)
    helix = _smoothstep(0.78, 0.88, er) * _smoothstep(1.06, 0.96, er) * c_open
    scapha = _gauss(er - 0.7, 0.06) * c_open
    antihelix = _gauss(er - 0.52, 0.07) * _smoothstep(0.45, 0.0, eu) * (ev > -0.55)
    concha = _gauss(eu - 0.3, 0.2) * _gauss(ev + 0.02, 0.26) * (er < 1)
    canal = _gauss(eu - 0.55, 0.1) * _gauss(ev + 0.1, 0.12)
    lobe_tint = _gauss(ev + 0.82, 0.14) * _gauss(eu - 0.1, 0.4) * (er < 1.05)
    img += (20.0 * helix + 12.0 * antihelix)[..., None] * np.array([1.0, 0.6, 0.45])
    img -= (0.7 * scapha + 0.8 * concha + 0.7 * canal)[..., None] * np.array([70.0, 75, 70])
    img += (lobe_tint * 10.0)[..., None] * np.array([1.0, -0.6, -0.4])
    rng = np.random.default_rng(seed)
    grain = rng.normal(0.0, 1.0, (h, w))
    haircol = np.array([72.0, 52.0, 38.0])
    img = img * (1 - hair[..., None]) + hair[..., None] * (haircol + 10.0 * grain[..., None])
    img += (2.0 * grain)[..., None] * (1 - hair[..., None])
    # the inside of the mouth, in the texture gap between the two seam rows
    j_us = g.row("upper_seam")
    v_lo, v_up = v_rows[j_us - 1], v_rows[j_us]
    vv = np.broadcast_to(v[:, None], (h, w))
    in_gap = (vv > v_lo) & (vv < v_up)
    cols = (C >= c_r) & (C <= c_l)
    depth = np.clip(np.minimum(vv - v_lo, v_up - vv) / (0.5 * (v_up - v_lo)), 0.0, 1.0)
    inner = np.array([165.0, 80.0, 82.0]) * (1 - depth[..., None]) + \
        np.array([88.0, 34.0, 38.0]) * depth[..., None]
    m = in_gap & cols
    img[m] = inner[m]
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
