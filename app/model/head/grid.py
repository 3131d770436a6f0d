"""The skin grid of the generic head: rows and columns, the eye and lip rows bent into the
openings, the quads, the mouth cavity behind the lip seam (see :mod:`app.model.head.generate`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.model.head.shape import (
    P,
    _eye_centres,
    _gauss,
    _smoothstep,
    radius,
)


# ----------------------------------------------------------------------------- the grid
def _column_angles(n_half: int) -> np.ndarray:
    """(2 n_half + 1,) angles from -pi to pi, symmetric, denser over the face and the ears."""
    t = np.linspace(0.0, np.pi, 4001)
    # the nose (|x| < 17 mm, about 0.16 rad) gets columns 3-4 mm apart for its wings and nostrils
    dens = 4.0 + 18.0 * np.exp(-0.5 * (t / 0.42) ** 2) + 4.5 * np.exp(-0.5 * ((t - 1.55) / 0.3) ** 2) \
        + 16.0 * np.exp(-0.5 * (t / 0.13) ** 2)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(t))])
    half = np.interp(np.linspace(0.0, cum[-1], n_half + 1), cum, t)
    half[0], half[-1] = 0.0, np.pi
    return np.concatenate([-half[:0:-1], half])


# Row heights (mm) from the neck up to the top of the forehead; "eye" and "lip" rows are named.
_ROWS: list[tuple[float, str]] = [
    (-150, ""), (-134, ""), (-119, ""), (-106, ""), (-96, ""), (-89, ""), (-84, "jaw_line"),
    (-77, ""), (-70, "chin"), (-63, ""), (-57, ""), (-51, "lower_border"), (-45.5, "lower_front"),
    (-41.8, "lower_seam"), (-38.2, "upper_seam"), (-35.5, "upper_front"), (-32, "upper_border"),
    (-27, ""), (-22.5, ""), (-18, "subnasale"), (-14.5, ""), (-11.5, "nostril"), (-8, "ala"),
    (-4.5, ""), (-1.5, "tip"), (3, ""), (8.5, ""), (14, ""), (18.5, ""), (22.0, ""),
    (25.0, "lid_lower"), (28.0, "pupil"), (31.0, "lid_upper"), (36.0, "lid_fold"), (40.5, ""),
    (44.5, "brow_low"), (49.5, "brow_high"), (55.0, ""),
]
_CAP_ELEVATIONS_DEG = (14.0, 26.0, 38.0, 50.0, 61.0, 71.0, 80.5)


def _row_heights():
    ys = [y for y, _ in _ROWS]
    names = [n for _, n in _ROWS]
    yc, a = 55.0, P.y_top - 55.0
    for el in _CAP_ELEVATIONS_DEG:
        ys.append(yc + a * np.sin(np.radians(el)))
        names.append("")
    return np.array(ys), names


@dataclass
class _Grid:
    theta: np.ndarray        # (nc,)
    y_nominal: np.ndarray    # (nr,)
    row_names: list[str]
    pos: np.ndarray          # (nr, nc, 3)

    def row(self, name: str) -> int:
        return self.row_names.index(name)

    @property
    def nr(self) -> int:
        return len(self.y_nominal)

    @property
    def nc(self) -> int:
        return len(self.theta)

    def idx(self, r, c):
        return np.asarray(r) * self.nc + np.asarray(c)


def _nearest_column(theta: np.ndarray, r_at, x_target: float) -> int:
    x = r_at * np.sin(theta)
    front = np.cos(theta) > 0
    cand = np.where(front)[0]
    return int(cand[np.argmin(np.abs(x[cand] - x_target))])


def _eye_row_weight(y):
    """(k,) share of the eye column shift at heights y: 1 from the cheek to the brow."""
    return _smoothstep(6.0, 21.0, y) * _smoothstep(50.0, 37.0, y)


def _eye_column_shift(theta: np.ndarray) -> np.ndarray:
    """(nc,) angle offsets (rad) that move the columns nearest to the inner and outer canthus
    onto them at pupil height, spreading the columns between evenly and fading out over three
    columns on either side; antisymmetric in theta (the head stays mirror-symmetric)."""
    nc = len(theta)
    mid = nc // 2
    t_fine = np.linspace(0.0, np.pi / 2, 4001)
    x_fine = radius(t_fine, np.full_like(t_fine, P.y_pupil), with_eyes=False) * np.sin(t_fine)
    x_fine = np.maximum.accumulate(x_fine)
    r_col = radius(theta, np.full(nc, P.y_pupil), with_eyes=False)
    c_in = _nearest_column(theta, r_col, P.x_en)
    c_out = _nearest_column(theta, r_col, P.x_ex)
    d_in = float(np.interp(P.x_en, x_fine, t_fine)) - theta[c_in]
    d_out = float(np.interp(P.x_ex, x_fine, t_fine)) - theta[c_out]
    knots_c = [mid, c_in - 3, c_in, c_out, c_out + 3, nc - 1]
    knots_d = [0.0, 0.0, d_in, d_out, 0.0, 0.0]
    half = np.interp(np.arange(nc), knots_c, knots_d)
    return np.where(np.arange(nc) >= mid, half, -half[::-1])


def _mouth_row_weight(y):
    """(k,) share of the mouth column shift at heights y: 1 over the lips, 0 at the nose and
    the chin."""
    return _smoothstep(-66.0, -54.0, y) * _smoothstep(-18.0, -30.0, y)


def _mouth_column_shift(theta: np.ndarray) -> np.ndarray:
    """(nc,) angle offsets (rad) that move the column nearest to each inner lip corner onto it at
    mouth height (``P.x_corner``), spreading the columns between evenly and fading out over two
    columns outside; antisymmetric in theta."""
    nc = len(theta)
    mid = nc // 2
    t_fine = np.linspace(0.0, np.pi / 2, 4001)
    x_fine = np.maximum.accumulate(
        radius(t_fine, np.full_like(t_fine, P.y_stomion)) * np.sin(t_fine))
    r_col = radius(theta, np.full(nc, P.y_stomion))
    c = _nearest_column(theta, r_col, P.x_corner)
    dc = float(np.interp(P.x_corner, x_fine, t_fine)) - theta[c]
    half = np.interp(np.arange(nc), [mid, c, c + 2, nc - 1], [0.0, dc, 0.0, 0.0])
    return np.where(np.arange(nc) >= mid, half, -half[::-1])


def _build_grid() -> tuple[_Grid, dict]:
    theta = _column_angles(P.n_half_columns)
    y_nom, names = _row_heights()
    nc, nr = len(theta), len(y_nom)
    th = np.broadcast_to(theta[None, :], (nr, nc)).copy()
    yy = np.broadcast_to(y_nom[:, None], (nr, nc)).copy()
    info: dict = {}

    # --- eye columns: near eye height the columns around each eye are shifted sideways so that
    # one column lands on each canthus (otherwise the corners snap to columns ~5 mm apart)
    shift = _eye_column_shift(theta)
    th += shift[None, :] * _eye_row_weight(y_nom)[:, None]
    theta_eye = theta + shift
    # --- mouth columns: likewise one column on each inner lip corner
    mshift = _mouth_column_shift(theta)
    th += mshift[None, :] * _mouth_row_weight(y_nom)[:, None]

    # lateral position of every column at eye and mouth height
    r_eye = radius(theta_eye, np.full(nc, P.y_pupil), with_eyes=False)
    theta_m = theta + mshift
    r_mouth = radius(theta_m, np.full(nc, P.y_stomion))
    x_eye = r_eye * np.sin(theta_eye)
    x_mouth = r_mouth * np.sin(theta_m)

    # --- eyes: bend the three lid rows into the almond-shaped opening
    j_lo, j_pu, j_up = names.index("lid_lower"), names.index("pupil"), names.index("lid_upper")
    eyes = {}
    for side, sx in (("l", 1.0), ("r", -1.0)):
        c_in = _nearest_column(theta, r_eye, sx * P.x_en)
        c_out = _nearest_column(theta, r_eye, sx * P.x_ex)
        xi, xo = x_eye[c_in], x_eye[c_out]
        y_in, y_out = P.y_pupil - 1.0, P.y_pupil + 1.0  # canthal tilt
        lo, hi = sorted((c_in, c_out))
        for c in range(nc):
            x = x_eye[c]
            t = np.clip((x - xi) / (xo - xi), 0.0, 1.0)
            y_line = y_in + (y_out - y_in) * t
            if lo <= c <= hi:
                up = P.lid_up * np.sin(np.pi * t ** 0.85) ** 0.9
                dn = P.lid_down * np.sin(np.pi * t ** 1.1) ** 1.1
                spread_u, spread_d = max(up, 0.35), max(dn, 0.35)
            else:
                dist = min(abs(x - xi), abs(x - xo))
                spread_u = spread_d = 0.35 + 1.05 * _smoothstep(0.0, 10.0, dist)
                y_line = y_in if abs(x - xi) < abs(x - xo) else y_out
            wgt = 1.0 if lo <= c <= hi else 1.0 - _smoothstep(4.0, 22.0, min(abs(x - xi), abs(x - xo)))
            for j, yv in ((j_lo, y_line - spread_d), (j_pu, y_line), (j_up, y_line + spread_u)):
                yy[j, c] = (1 - wgt) * yy[j, c] + wgt * yv
            # the fold above the lid follows the opening a little
            yy[j_up + 1, c] += wgt * 0.5 * (y_line - P.y_pupil)
            yy[j_lo - 1, c] += wgt * 0.5 * (y_line - P.y_pupil)
        eyes[side] = (lo, hi, c_in, c_out)
    info["eyes"] = eyes

    # --- mouth: the two seam rows meet at the corners and spread apart outside them
    c_r = _nearest_column(theta_m, r_mouth, -P.x_corner)
    c_l = _nearest_column(theta_m, r_mouth, P.x_corner)
    xc_r, xc_l = x_mouth[c_r], x_mouth[c_l]
    lip_rows = {name: names.index(name) for name in
                ("lower_border", "lower_front", "lower_seam", "upper_seam", "upper_front",
                 "upper_border")}
    for c in range(nc):
        x = x_mouth[c]
        inside = c_r <= c <= c_l
        xn = x / (xc_l if x >= 0 else -xc_r)
        lat = np.clip(1.0 - xn ** 2, 0.0, 1.0)
        dist = 0.0 if inside else min(abs(x - xc_l), abs(x - xc_r))
        w = 1.0 if inside else 1.0 - _smoothstep(0.0, 14.0, dist)
        bow = 1.2 * _gauss(abs(x) - 6.5, 3.5) - 0.6 * _gauss(x, 2.5)
        y0 = P.y_stomion + 0.6 * (1 - lat)  # corners sit a little higher
        hu = P.upper_vermilion * lat ** 0.6 + bow * lat
        hl = P.lower_vermilion * lat ** 0.7
        tgt = {
            "upper_border": y0 + max(hu, 1.2), "upper_front": y0 + max(0.45 * hu, 0.8),
            "upper_seam": y0 + 0.2, "lower_seam": y0 - 0.2,
            "lower_front": y0 - max(0.5 * hl, 0.8), "lower_border": y0 - max(hl, 1.2),
        }
        # outside the corners the six rows keep their order (border > front > seam on each
        # side) and fan out into the plain grid rows through the blend weight ``w``: crossing
        # rows there would fold the skin into a light crease running out from each corner
        for name, j in lip_rows.items():
            yy[j, c] = (1 - w) * yy[j, c] + w * tgt[name]
    info["mouth"] = (c_r, c_l)

    # --- positions
    r = radius(th.ravel(), yy.ravel()).reshape(nr, nc)
    pos = np.stack([r * np.sin(th), yy, r * np.cos(th)], axis=-1)
    # exact symmetry (x = 0 on the midline column, mirrored sides)
    mid = nc // 2
    pos[:, mid, 0] = 0.0
    pos[:, :mid] = pos[:, :mid:-1] * np.array([-1.0, 1.0, 1.0])
    pos[:, -1] = pos[:, 0]  # duplicated back seam
    # the closed lips meet: between the corners both seam rows take their mean depth
    j_us, j_ls = lip_rows["upper_seam"], lip_rows["lower_seam"]
    both = 0.5 * (pos[j_us, c_r:c_l + 1][:, [0, 2]] + pos[j_ls, c_r:c_l + 1][:, [0, 2]])
    pos[j_us, c_r:c_l + 1, 0], pos[j_us, c_r:c_l + 1, 2] = both[:, 0], both[:, 1]
    pos[j_ls, c_r:c_l + 1, 0], pos[j_ls, c_r:c_l + 1, 2] = both[:, 0], both[:, 1]
    _nostrils(pos, names)
    grid = _Grid(theta=theta, y_nominal=y_nom, row_names=names, pos=pos)

    # vertices of the pupil row inside the eye openings sit on the eyeball surface
    for side, (lo, hi, _, _) in eyes.items():
        c_eye = _eye_centres()[0 if side == "l" else 1]
        for c in range(lo + 1, hi):
            p = pos[j_pu, c].copy()
            corner = {lo + 1: lo, hi - 1: hi}.get(c)
            if corner is not None:  # the tip of a corner pocket: 3 mm in from the canthus
                xc = pos[j_pu, corner, 0]
                p[0] = xc + np.sign(c_eye[0] - xc) * 3.0
                h = P.eye_radius ** 2 - (p[0] - c_eye[0]) ** 2 - (p[1] - c_eye[1]) ** 2
                p[2] = c_eye[2] + np.sqrt(max(h, 0.0))
            dvec = p - c_eye
            pos[j_pu, c] = c_eye + dvec / np.linalg.norm(dvec) * P.eye_radius
    return grid, info


def nostril_depth(x, z, z_front) -> np.ndarray:
    """(k,) how far (mm) the nostril cavity lifts the underside of the nose at lateral position
    ``x`` and depth ``z`` (mm); ``z_front`` is the depth of the nose tip. An oval opening on
    each side of the columella, longer front to back than wide, deepest at its middle."""
    u = (np.abs(x) - P.x_nostril) / 3.4
    zc = z_front - 10.5
    v = (z - zc) / 5.0
    q = np.clip(1.0 - u * u - v * v, 0.0, 1.0)
    return P.nostril_depth * q ** 0.7


def _nostrils(pos: np.ndarray, names: list[str]) -> None:
    """Lift the underside of the nose into two shallow cavities (in place on ``pos``): the rows
    between the subnasale and the wings move up and a little back inside each oval opening."""
    j_sub, j_ala = names.index("subnasale"), names.index("ala")
    mid = pos.shape[1] // 2
    z_tip = float(pos[:, mid, 2].max())
    for j in range(j_sub + 1, j_ala):
        p = pos[j]
        lift = nostril_depth(p[:, 0], p[:, 2], z_tip) * (p[:, 2] > 60.0)
        p[:, 1] += 0.85 * lift
        p[:, 2] -= 0.5 * lift


def _grid_faces(g: _Grid, info: dict) -> np.ndarray:
    faces = []
    j_lo, j_up = g.row("lid_lower"), g.row("lid_upper")
    j_ls = g.row("lower_seam")
    c_r, c_l = info["mouth"]
    holes = set()
    for lo, hi, _, _ in info["eyes"].values():
        # the quads next to each canthus stay: they run from the corner back to the eyeball
        # surface (a small pink pocket, the caruncle), so no view looks into the head there
        for c in range(lo + 1, hi - 1):
            for j in range(j_lo, j_up):
                holes.add((j, c))
    for c in range(c_r, c_l):
        holes.add((j_ls, c))
    for j in range(g.nr - 1):
        for c in range(g.nc - 1):
            if (j, c) in holes:
                continue
            faces.append((g.idx(j, c), g.idx(j, c + 1), g.idx(j + 1, c + 1), g.idx(j + 1, c)))
    pole = g.nr * g.nc
    for c in range(g.nc - 1):
        a, b = g.idx(g.nr - 1, c), g.idx(g.nr - 1, c + 1)
        faces.append((a, b, pole, pole))
    return np.array(faces, dtype=np.int64)


# ----------------------------------------------------------------------------- mouth cavity
_BAG_RINGS = (  # (back mm, vertical opening mm, lateral scale)
    (5.0, 4.5, 0.98), (12.0, 11.0, 1.05), (24.0, 16.0, 1.12), (42.0, 17.0, 1.1),
    (60.0, 13.0, 0.9), (72.0, 6.0, 0.55),
)


def _mouth_bag(g: _Grid, info: dict, start_index: int):
    """Rings of the closed mouth cavity behind the lip seam. Returns (vertices (k, 3), faces,
    loop sign (+1 upper half, -1 lower half) per ring vertex, ring vertex indices)."""
    c_r, c_l = info["mouth"]
    j_ls, j_us = g.row("lower_seam"), g.row("upper_seam")
    loop = [g.idx(j_us, c) for c in range(c_r, c_l + 1)] + \
           [g.idx(j_ls, c) for c in range(c_l, c_r - 1, -1)]
    flat = g.pos.reshape(-1, 3)
    lp = flat[loop]
    sign = np.array([1.0] * (c_l - c_r + 1) + [-1.0] * (c_l - c_r + 1))
    xmax = np.abs(lp[:, 0]).max()
    # a smooth lens shape for the cavity cross-section: tall at the middle, closed at the sides
    lens = np.sqrt(np.clip(1.0 - (lp[:, 0] / (xmax * 1.02)) ** 2, 0.0, 1.0))
    verts, rings = [], [np.array(loop)]
    nxt = start_index
    y0 = P.y_stomion
    for k, (back, open_, sc) in enumerate(_BAG_RINGS):
        ring = np.empty_like(lp)
        ring[:, 0] = lp[:, 0] * sc
        ring[:, 1] = y0 + sign * (0.3 + open_ * lens) + (lp[:, 1] - y0) * 0.3
        if k == 0:  # the lower lip's inner side rises behind the upper one: no see-through slit
            ring[sign < 0, 1] = y0 + 1.2 * lens[sign < 0]
        ring[:, 2] = lp[:, 2] - back - 4.0 * (1 - lens)
        verts.append(ring)
        rings.append(np.arange(nxt, nxt + len(lp)))
        nxt += len(lp)
    centre = np.array([[0.0, y0, lp[:, 2].max() - _BAG_RINGS[-1][0] - 8.0]])
    verts.append(centre)
    centre_idx = nxt
    faces = []
    n = len(lp)
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        for i in range(n):
            k = (i + 1) % n
            faces.append((a[i], b[i], b[k], a[k]))
    last = rings[-1]
    for i in range(n):
        faces.append((last[i], centre_idx, last[(i + 1) % n], last[(i + 1) % n]))
    bag_vertices = np.concatenate(verts, axis=0)
    # signed share of the floor (-1) or roof (+1), fading to 0 at the mouth corners
    ring_sign = np.concatenate([np.tile(sign * np.sqrt(lens), len(_BAG_RINGS)), [0.0]])
    return bag_vertices, np.array(faces, dtype=np.int64), ring_sign, rings


# ----------------------------------------------------------------------------- neck base
#: rings of the base that closes the neck cut: (inset from the neck surface mm, drop below the
#: lowest row mm); a rounded edge, then a flat disc closed by a fan at the centre
_CAP_RINGS = ((1.2, 2.0), (4.0, 3.4), (12.0, 3.8))
_CAP_DROP = 3.8


def _neck_cap(g: _Grid, start_index: int) -> tuple[np.ndarray, np.ndarray]:
    """The skin-coloured base of the neck under the lowest grid row. Returns (vertices (k, 3),
    quads (m, 4)); vertex ``start_index + i * nc + c`` is ring ``i`` at column ``c`` (the back
    column is duplicated like the grid's, so the UV seam runs on to the centre), the last vertex
    is the centre. Quads face down (outward), wound like the grid's."""
    nc = g.nc
    rim = g.pos[0]                                    # (nc, 3) the lowest row
    centre = np.array([0.0, rim[0, 1] - _CAP_DROP, float(np.mean(rim[:-1, 2]))])
    out = rim[:, [0, 2]] - centre[[0, 2]]
    dist = np.linalg.norm(out, axis=1, keepdims=True)
    rings = []
    for inset, drop in _CAP_RINGS:
        p = np.empty_like(rim)
        p[:, [0, 2]] = centre[[0, 2]] + out * np.maximum(dist - inset, 0.0) / dist
        p[:, 1] = rim[:, 1] - drop
        rings.append(p)
    verts = np.concatenate(rings + [centre[None, :]])
    ring_idx = [g.idx(0, np.arange(nc))] + [start_index + i * nc + np.arange(nc)
                                           for i in range(len(_CAP_RINGS))]
    ctr = start_index + len(_CAP_RINGS) * nc
    faces = []
    for outer, inner in zip(ring_idx[:-1], ring_idx[1:], strict=True):
        for c in range(nc - 1):       # the inner ring plays the grid's lower row
            faces.append((inner[c], inner[c + 1], outer[c + 1], outer[c]))
    last = ring_idx[-1]
    for c in range(nc - 1):
        faces.append((last[c + 1], last[c], ctr, ctr))
    return verts, np.array(faces, dtype=np.int64)
