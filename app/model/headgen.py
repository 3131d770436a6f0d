"""Procedural generator of the built-in generic head template (SPEC step 1).

The skin is a regular quad grid in cylinder coordinates: columns are angles ``theta`` about the
vertical axis (0 = straight ahead, +x at +pi/2), rows are heights ``y`` (on the cranium the rows
follow an elevation angle so that the top closes at a pole). Every grid vertex sits at radius
``R(theta, y)`` from the axis: a superellipse cross-section whose depth, width and squareness vary
with height, plus smooth feature bumps (brow ridge, eye sockets wrapped around the eyeballs, nose
with alae and nostrils, lips, chin, cheek bones, ears) and a jaw line that overhangs the neck.

Three places break the plain grid, as the template needs them:

* the lip line is two rows of vertices (upper and lower inner lip contour) that touch but are not
  connected between the mouth corners; a closed mouth cavity (rings that run back into the head,
  closed by a fan) hangs off that seam;
* each eye opening is cut: the quads between the upper and lower lid margin rows are removed, so
  the eyeball shows. The grid row between the lid margins stays as unreferenced vertices on the
  eyeball surface (region ``eye_surface``; it holds the pupil FPs 3.5 and 3.6);
* the back column (theta = +-pi) is duplicated so that the cylinder UV map has a seam there
  (regions ``back_seam_right``/``back_seam_left`` hold the two coincident columns).

Distances between features are round numbers after published adult anthropometric norms
(Farkas, *Anthropometry of the Head and Face*, 1994: intercanthal ~33 mm, biocular ~90 mm,
mouth width ~50 mm, nose width ~34 mm, upper lip height sn-sto ~22 mm, nasion-menton ~113 mm,
head width ~150 mm, head length ~190 mm, ear length ~60 mm). Units mm; axes as in
:mod:`app.model.template`. Everything is deterministic; the only random numbers (skin texture
grain) come from a seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator, RegularGridInterpolator
from scipy.spatial import cKDTree

from app.model.progress import ProgressFn, report
from app.model.template import MPEG4_FP_PAIRS, JawModel, Part, Template

GENERATOR_VERSION = "headgen 1.0"


# ----------------------------------------------------------------------------- anthropometry
@dataclass(frozen=True)
class HeadParams:
    """Feature placement (mm, head frame: origin on the vertical axis at ear-canal height)."""

    y_top: float = 130.0          # vertex of the skull
    y_pupil: float = 28.0
    x_pupil: float = 31.5         # interpupillary 63
    x_en: float = 17.5            # inner canthus (endocanthion): intercanthal 35
    x_ex: float = 44.5            # outer canthus (exocanthion): biocular 89
    eye_radius: float = 12.3
    eye_centre_z: float = 74.5
    lid_up: float = 5.0           # fissure height above/below the canthal line
    lid_down: float = 4.0
    y_nasion: float = 31.0
    y_tip: float = -2.0           # pronasale
    tip_protrusion: float = 24.5  # in front of the base face plane
    y_subnasale: float = -18.0
    x_alare: float = 16.5         # nose half-width (alae)
    y_stomion: float = -40.0
    x_cheilion: float = 23.0      # inner lip corner (the outer one is a column further)
    upper_vermilion: float = 8.0  # height of the upper red lip at the midline
    lower_vermilion: float = 10.0
    y_menton: float = -84.0
    x_gonion: float = 52.0
    y_gonion: float = -55.0
    ear_centre: tuple[float, float] = (12.0, -16.0)  # (y, z) of the ear on the side of the head
    ear_length: float = 60.0
    ear_width: float = 32.0
    ear_protrusion: float = 20.0
    condyle: tuple[float, float, float] = (50.0, -6.0, 12.0)  # (x, y, z) of the left pivot
    glide_per_rad: float = 16.0
    n_half_columns: int = 25      # columns from the front to the back on one side


P = HeadParams()


# ----------------------------------------------------------------------------- small helpers
def _smoothstep(e0: float, e1: float, x):
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _gauss(x, s):
    return np.exp(-0.5 * (np.asarray(x) / s) ** 2)


def _smax(a, b, k):
    """Smooth maximum of a and b with blending width k."""
    return 0.5 * (a + b + np.sqrt((a - b) ** 2 + k * k))


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(x))


def _profile(points):
    ys, vs = zip(*sorted(points), strict=True)
    f = PchipInterpolator(np.array(ys, float), np.array(vs, float), extrapolate=True)
    return f


# Base cross-section of the head (without features), as functions of height y.
_FRONT = _profile([(-150, 80), (-102, 86), (-89, 95), (-80, 102), (-71, 105.0), (-61, 101.5),
                   (-52, 101.0), (-40, 101.0), (-30, 103.0), (-18, 105.0), (-8, 101.5), (5, 98.0),
                   (20, 96.0), (31, 95.5), (40, 98.5), (48, 100.0), (55, 99.5)])
_WIDTH = _profile([(-150, 52), (-102, 50), (-89, 50), (-74, 55.5), (-60, 60.5), (-45, 65), (-30, 67),
                   (-10, 69), (10, 70), (30, 71), (48, 74), (60, 75)])
_BACK = _profile([(-150, 64), (-80, 62), (-55, 62), (-40, 65), (-25, 71), (-10, 77), (5, 82),
                  (25, 87.5), (40, 88.5), (45, 88.5)])
_NFRONT = _profile([(-150, 2.0), (-95, 2.0), (-75, 2.0), (-60, 2.2), (-40, 2.4), (0, 2.9),
                    (30, 2.9), (55, 2.5), (90, 2.2), (130, 2.0)])


def _cranial(y, base, y_c, a):
    """Above ``y_c`` the section shrinks like an ellipse that closes at ``y_c + a``."""
    q = np.clip((y - y_c) / a, 0.0, 1.0)
    return np.where(y > y_c, base * np.sqrt(np.maximum(1.0 - q * q, 0.0)), base)


def _sections(y):
    """Front depth F, half-width W, back depth B, front exponent n at heights y (mm)."""
    f = _cranial(y, _FRONT(np.minimum(y, 55.0)), 55.0, P.y_top - 55.0)
    w = _cranial(y, _WIDTH(np.minimum(y, 60.0)), 60.0, P.y_top - 60.0)
    b = _cranial(y, _BACK(np.minimum(y, 45.0)), 45.0, P.y_top - 45.0)
    n = _NFRONT(y)
    return f, w, b, n


def _superellipse(theta, f, w, b, n):
    s, c = np.abs(np.sin(theta)), np.cos(theta)
    depth = np.where(c >= 0, f, b)
    nn = np.where(c >= 0, n, 2.1)
    denom = (s / w) ** nn + (np.abs(c) / depth) ** nn
    return denom ** (-1.0 / nn)


def _ray_sphere_far(theta, y, centre, radius):
    """Distance along the horizontal ray from (0, y, 0) in direction (sin t, 0, cos t) to the far
    (front) intersection with a sphere; -inf where the ray misses."""
    d = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    oc = np.asarray(centre)[None, :] - np.stack([np.zeros_like(y), y, np.zeros_like(y)], axis=-1)
    b = np.sum(d * oc, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - radius * radius)
    return np.where(disc >= 0, b + np.sqrt(np.maximum(disc, 0.0)), -np.inf)


def _eye_centres():
    return [np.array([sx * P.x_pupil, P.y_pupil, P.eye_centre_z]) for sx in (1.0, -1.0)]


def _brow_y(ax):
    """Height of the eyebrow (centre line) at lateral distance ax = |x| (mm)."""
    return P.y_pupil + 19.0 + 6.0 * _gauss(ax - 35.0, 13.0) - 0.06 * np.maximum(ax - 47, 0) ** 1.5


def _jaw_line(theta):
    """Height (mm) of the lower border of the mandible (and of the skull base behind it)."""
    return np.interp(np.abs(theta), [0.0, 0.35, 0.6, 0.9, 1.25, 1.55, 2.2, np.pi],
                     [P.y_menton - 2.0, -81.0, -73.0, -63.0, P.y_gonion, -45.0, -38.0, -40.0])


def radius(theta, y, *, with_eyes: bool = True):
    """Skin distance from the vertical axis, (k,) for (k,) arrays of angle (rad) and height (mm)."""
    theta = np.asarray(theta, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    f, w, b, n = _sections(y)
    r0 = _superellipse(theta, f, w, b, n)
    x = r0 * np.sin(theta)
    z = r0 * np.cos(theta)
    ax = np.abs(x)
    front = _smoothstep(-0.1, 0.35, np.cos(theta))
    d = np.zeros_like(r0)

    # --- forehead / brow ridge / temples
    d += 3.0 * _gauss(y - (_brow_y(ax) - 1.0), 5.5) * _smoothstep(62, 8, ax) * front
    d += 1.5 * _gauss(y - 43.0, 6.0) * _gauss(x, 10.0) * front  # glabella
    d -= 3.0 * _gauss(ax - 60.0, 8.0) * _gauss(y - 42.0, 14.0) * front  # temples

    # --- eye sockets (the eyeballs are added below)
    for sx in (1.0, -1.0):
        d -= 11.0 * _gauss(x - sx * P.x_pupil, 12.0) * _gauss(y - (P.y_pupil - 1.0), 9.0) * front
        # cheek bone (zygoma) below and outside the eye
        d += 4.0 * _gauss(x - sx * 48.0, 11.0) * _gauss(y - 10.0, 10.0) * front
        # the base section is too full over the cheeks (measured against the ICT face):
        # flatten the band between the zygoma and the jaw
        d -= 1.5 * _gauss(x - sx * 34.0, 12.0) * _gauss(y + 8.0, 12.0) * front
        # nasolabial groove from the ala down past the mouth corner
        t = np.clip((P.y_subnasale + 6 - y) / 40.0, 0.0, 1.0)
        gx = sx * (P.x_alare + 3.0 + 12.0 * t)
        d -= 1.8 * _gauss(x - gx, 3.5) * _smoothstep(-58, -46, y) * _smoothstep(-5, -12, y) * front

    # --- nose: dorsum from the nasion to the tip, columella and alae below it
    # (after the ICT face's midline: the root of the nose starts above the nasion and the
    # dorsum stands well forward of the eyes)
    y_root = P.y_nasion + 11.0
    prot = _profile([(y_root, 0.0), (35, 3.0), (30, 5.5), (25, 8.5), (15, 14.0), (6, 19.0),
                     (1, 22.5), (P.y_tip, P.tip_protrusion), (-6, 22.5), (-10, 17.0),
                     (-14, 8.0), (P.y_subnasale, 1.0), (P.y_subnasale - 4, 0.0)])
    yy = np.clip(y, P.y_subnasale - 4, y_root)
    width = _profile([(y_root, 9.0), (30, 8.5), (20, 9.5), (8, 10.5), (0, 11.5), (-8, 11.0),
                      (P.y_subnasale - 4, 9.0)])(yy)
    inside = (y > P.y_subnasale - 4) & (y < y_root)
    d += np.where(inside, prot(yy), 0.0) * np.exp(-np.abs(x / width) ** 2.4) * front
    for sx in (1.0, -1.0):
        # alae (nose wings)
        d += 6.5 * _gauss(x - sx * (P.x_alare - 3.5), 4.5) * _gauss(y + 9.5, 5.0) * front
        # alar groove above the wing
        d -= 1.5 * _gauss(x - sx * (P.x_alare - 2.0), 2.5) * _gauss(y + 2.0, 3.0) * front
        # nostril: a pit in the underside
        d -= 4.0 * _gauss(x - sx * 6.0, 2.6) * _gauss(y + 13.0, 2.4) * front

    # --- lips
    xc = P.x_cheilion
    lat = np.clip(1.0 - (x / (xc + 2.0)) ** 2, 0.0, 1.0) * front
    hu = P.upper_vermilion * lat ** 0.6
    hl = P.lower_vermilion * lat ** 0.7
    yu = P.y_stomion + 0.45 * hu
    yl = P.y_stomion - 0.5 * hl
    d += 4.8 * lat ** 0.8 * _gauss(y - yu, 0.35 * hu + 1.2) * _smoothstep(P.y_stomion - 1.0,
                                                                          P.y_stomion + 0.2, y)
    d += 5.8 * lat ** 0.8 * _gauss(y - yl, 0.38 * hl + 1.2) * _smoothstep(P.y_stomion + 1.0,
                                                                          P.y_stomion - 0.2, y)
    # philtrum hollow and mouth-corner dimples
    d -= 0.8 * _gauss(x, 3.0) * _gauss(y + 26.0, 5.0) * front
    for sx in (1.0, -1.0):
        d -= 0.8 * _gauss(x - sx * (xc + 2.5), 3.5) * _gauss(y - P.y_stomion, 4.0) * front
    # the mouth wraps around the dental arches (a forward "muzzle")
    d += 5.0 * _gauss(x, 17.0) * _gauss(y - P.y_stomion, 17.0) * front
    # chin boss and the mentolabial sulcus
    d += 2.0 * _gauss(x, 14.0) * _gauss(y + 70.0, 7.0) * front

    r = r0 + d

    # --- eyes: the lids wrap around the eyeballs
    if with_eyes:
        for c in _eye_centres():
            shell = _ray_sphere_far(theta, y, c, P.eye_radius + 1.0)
            hit = np.isfinite(shell)
            r = np.where(hit, _smax(r, np.where(hit, shell, 0.0), 2.5), r)

    # --- ears: a flap-like bump on each side, raised along the rim (helix)
    yc_e, zc_e = P.ear_centre
    for sx in (1.0, -1.0):
        side = _smoothstep(0.2, 0.6, sx * np.sin(theta))
        u = (z - zc_e) / (P.ear_width / 2.0)  # + forward
        tilt = 0.25
        v = ((y - yc_e) + tilt * (z - zc_e)) / (P.ear_length / 2.0)
        e = u * u + v * v
        body = _smoothstep(1.1, 0.85, np.sqrt(e))
        rim = 0.55 + 0.45 * _smoothstep(0.6, -0.8, u)  # higher at the back edge
        taper = 0.4 + 0.6 * _smoothstep(-1.0, 0.2, v)  # the lobe lies closer to the head
        concha = 0.55 * _gauss(u - 0.35, 0.33) * _gauss(v + 0.05, 0.33)
        lobe = 0.15 * _gauss(v + 0.85, 0.2)
        r = r + side * P.ear_protrusion * body * (rim * taper - concha - lobe)

    # --- jaw line over the neck
    theta_abs = np.abs(theta)
    y_jaw = _jaw_line(theta)
    soft = np.interp(theta_abs, [0.0, 0.3, 0.6, 1.2, 1.8, np.pi], [4.0, 5.0, 6.5, 6.5, 9.0, 14.0])
    # the throat slopes forward up to the chin (as on the ICT face), so the skin under the
    # chin meets the neck at an open angle instead of a right-angled corner
    neck_front = 46.0 + 11.0 * _smoothstep(-128.0, -92.0, y)
    neck_r = _superellipse(theta, neck_front, 55.0 + 0 * y, 63.0 + 0 * y, 2.0 + 0 * y)
    neck_r = neck_r * (1.0 + 0.06 * _smoothstep(-105, -150, y))
    blend = _sigmoid((y - y_jaw) / soft)
    out = neck_r + (r - neck_r) * blend
    return np.where(y < y_jaw + 3.0 * soft, np.maximum(neck_r, out), out)


# ----------------------------------------------------------------------------- the grid
def _column_angles(n_half: int) -> np.ndarray:
    """(2 n_half + 1,) angles from -pi to pi, symmetric, denser over the face and the ears."""
    t = np.linspace(0.0, np.pi, 4001)
    dens = 5.0 + 18.0 * np.exp(-0.5 * (t / 0.42) ** 2) + 4.5 * np.exp(-0.5 * ((t - 1.55) / 0.3) ** 2)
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

    # lateral position of every column at eye and mouth height
    r_eye = radius(theta_eye, np.full(nc, P.y_pupil), with_eyes=False)
    r_mouth = radius(theta, np.full(nc, P.y_stomion))
    x_eye = r_eye * np.sin(theta_eye)
    x_mouth = r_mouth * np.sin(theta)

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
    c_r = _nearest_column(theta, r_mouth, -P.x_cheilion)
    c_l = _nearest_column(theta, r_mouth, P.x_cheilion)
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


# ----------------------------------------------------------------------------- parts
def _sphere(centre, radii, n_lat=14, n_lon=20, lat_range=(-np.pi / 2, np.pi / 2), axis_z=True):
    """Lat-long quad sphere (or a spherical cap with ``lat_range``) around +z (``axis_z``)."""
    lats = np.linspace(lat_range[0], lat_range[1], n_lat + 1)
    lons = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    verts, faces = [], []
    pole_lo = lat_range[0] <= -np.pi / 2 + 1e-9
    pole_hi = lat_range[1] >= np.pi / 2 - 1e-9
    ring_lats = lats[1:-1] if pole_lo and pole_hi else (lats[1:] if pole_lo else
                                                       (lats[:-1] if pole_hi else lats))
    for la in ring_lats:
        for lo in lons:
            # "latitude" measured from the equator towards +z (the front pole)
            verts.append((np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)))
    nr = len(ring_lats)
    for i in range(nr - 1):
        for k in range(n_lon):
            a, b = i * n_lon + k, i * n_lon + (k + 1) % n_lon
            faces.append((a, b, b + n_lon, a + n_lon))
    if pole_hi:
        top = len(verts)
        verts.append((0.0, 0.0, 1.0))
        base = (nr - 1) * n_lon
        for k in range(n_lon):
            faces.append((base + k, base + (k + 1) % n_lon, top, top))
    if pole_lo:
        bot = len(verts)
        verts.append((0.0, 0.0, -1.0))
        for k in range(n_lon):
            faces.append(((k + 1) % n_lon, k, bot, bot))
    v = np.array(verts) * np.asarray(radii)[None, :]
    if not axis_z:
        v = v[:, [2, 0, 1]]
    return v + np.asarray(centre)[None, :], np.array(faces, dtype=np.int64)


def _rounded_box(centre, half, u, v, w, n_lat=6, n_lon=10, power=0.35):
    """A superellipsoid (rounded box) quad mesh with half sizes ``half`` along the orthonormal
    axes u, v, w; ``power`` < 1 flattens the sides (1 would be an ellipsoid)."""
    sp = lambda a, e: np.sign(a) * np.abs(a) ** e  # noqa: E731
    verts, faces = [], []
    lats = np.linspace(-np.pi / 2, np.pi / 2, n_lat + 1)[1:-1]
    lons = np.linspace(-np.pi, np.pi, n_lon, endpoint=False)
    for la in lats:
        for lo in lons:
            a = sp(np.cos(la), power) * sp(np.cos(lo), power)
            b = sp(np.cos(la), power) * sp(np.sin(lo), power)
            c = sp(np.sin(la), power)
            verts.append(centre + a * half[0] * u + c * half[1] * v + b * half[2] * w)
    nr = len(lats)
    for i in range(nr - 1):
        for k in range(n_lon):
            a0, a1 = i * n_lon + k, i * n_lon + (k + 1) % n_lon
            faces.append((a0, a0 + n_lon, a1 + n_lon, a1))
    bot, top = len(verts), len(verts) + 1
    verts.append(centre - half[1] * v)
    verts.append(centre + half[1] * v)
    for k in range(n_lon):
        faces.append(((k + 1) % n_lon, bot, k, k))
        base = (nr - 1) * n_lon
        faces.append((base + k, top, base + (k + 1) % n_lon, base + (k + 1) % n_lon))
    return np.array(verts), np.array(faces, dtype=np.int64)


def _merge(meshes):
    vs, fs, off = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


# tooth widths from the midline backwards (mm): central, lateral, canine, 2 premolars, 3 molars
_UPPER_TEETH = (8.5, 6.5, 7.5, 7.0, 6.5, 10.0, 9.0, 8.5)
_LOWER_TEETH = (5.3, 5.9, 6.8, 7.0, 7.1, 11.0, 10.5, 10.0)


def _arch(z_front, depth, half_width, s_values):
    """Points on a parabolic dental arch z = z_front - depth (x/half_width)^2 at arc lengths
    ``s_values`` from the midline (x >= 0). Returns (k, 2) of (x, z) and unit tangents."""
    xs = np.linspace(0.0, half_width * 1.2, 2000)
    zs = z_front - depth * (xs / half_width) ** 2
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs), np.diff(zs)))])
    x = np.interp(s_values, s, xs)
    z = z_front - depth * (x / half_width) ** 2
    tang = np.stack([np.ones_like(x), -2 * depth * x / half_width ** 2], axis=1)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    return np.stack([x, z], axis=1), tang


def _teeth(upper: bool):
    widths = _UPPER_TEETH if upper else _LOWER_TEETH
    z_front = 94.5 if upper else 90.5
    depth, half_w = (44.0, 27.0) if upper else (42.0, 25.0)
    y_edge = P.y_stomion - 4.0 if upper else P.y_stomion - 1.5
    meshes = []
    s_c = np.cumsum(widths) - 0.5 * np.array(widths)
    pts, tang = _arch(z_front, depth, half_w, s_c)
    for k, wdt in enumerate(widths):
        height = (10.5 if k < 3 else 7.5) * (1.0 if upper else 0.92)
        thick = 3.2 if k < 2 else (4.5 if k == 2 else 8.0)
        for sx in (1.0, -1.0):
            x, z = pts[k]
            t = np.array([sx * tang[k, 0], 0.0, tang[k, 1]])
            nvec = np.cross(t, [0.0, 1.0, 0.0])
            nvec /= np.linalg.norm(nvec)
            yc = y_edge + (height / 2 if upper else -height / 2)
            # the front teeth set slightly behind the arch line so their labial face is on it
            c = np.array([sx * x, yc, z]) - nvec * (thick / 2) * np.sign(nvec[2] + 1e-9)
            meshes.append(_rounded_box(c, (0.48 * wdt, height / 2, thick / 2), t,
                                       np.array([0, 1.0, 0]), np.cross(t, [0, 1.0, 0]),
                                       power=0.3 if k < 3 else 0.45))
    return _merge(meshes)


def _gum(upper: bool):
    z_front = 94.0 if upper else 91.5
    depth, half_w = (44.0, 27.0) if upper else (42.0, 25.0)
    total = sum(_UPPER_TEETH if upper else _LOWER_TEETH)
    s = np.linspace(0.0, total, 14)
    pts, tang = _arch(z_front, depth, half_w, s)
    pts = np.concatenate([pts[:0:-1] * [-1, 1], pts])
    tang = np.concatenate([tang[:0:-1] * [1, -1], tang])
    ys = P.y_stomion + (np.array([8.5, 14.0]) if upper else -np.array([8.0, 13.5]))
    # a band in front (labial) and behind (lingual) of the tooth roots
    rows = []
    for off, y in ((0.8, ys[0]), (1.5, ys[1]), (-9.5, ys[1]), (-8.5, ys[0])):
        ring = []
        for (x, z), t in zip(pts, tang, strict=True):
            n = np.array([t[1], -t[0]]) if x >= 0 else np.array([-t[1], t[0]])
            n = n / np.linalg.norm(n)
            if n[1] < 0:
                n = -n
            ring.append((x + off * n[0], y, z + off * n[1]))
        rows.append(ring)
    v = np.array(rows).reshape(-1, 3)
    m = len(pts)
    faces = []
    for i in range(len(rows) - 1):
        for k in range(m - 1):
            a, b = i * m + k, i * m + k + 1
            faces.append((a, b, b + m, a + m) if upper else (a, a + m, b + m, b))
    return v, np.array(faces, dtype=np.int64)


def _tongue():
    v, f = _sphere((0.0, P.y_stomion - 7.5, 64.0), (18.5, 6.0, 25.0), n_lat=10, n_lon=16)
    below = v[:, 1] < P.y_stomion - 7.5
    v[below, 1] = P.y_stomion - 7.5 - 0.5 * (P.y_stomion - 7.5 - v[below, 1])
    # tip a little lower and thinner
    tip = np.clip((v[:, 2] - 70.0) / 20.0, 0.0, 1.0)
    v[:, 1] -= 2.0 * tip
    return v, f


def _eyelashes(g: _Grid, lo: int, hi: int, upper: bool):
    j = g.row("lid_upper" if upper else "lid_lower")
    root = g.pos[j, lo:hi + 1]
    c = _eye_centres()[0 if root[:, 0].mean() > 0 else 1]
    out = root - c
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    length = (3.2 if upper else 1.5) * np.sin(np.linspace(0.05, np.pi - 0.05, len(root))) ** 0.8
    tipdir = out + np.array([0.0, 0.9 if upper else -0.7, 0.6])
    tipdir /= np.linalg.norm(tipdir, axis=1, keepdims=True)
    base = root + out * 0.2
    tip = base + tipdir * length[:, None]
    v = np.concatenate([base, tip])
    m = len(root)
    faces = [(k, k + 1, m + k + 1, m + k) for k in range(m - 1)]
    return v, np.array(faces, dtype=np.int64)


def _eye_socket(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quad cap of radius eye_radius + 1.1 around the eyeball centre ``c``: the whole back and,
    towards the front, up to a rim at latitude 28 deg above and below the gaze axis and 34 deg
    at the medial and lateral corners."""
    top = np.radians(34.0)
    v, f = _sphere(np.zeros(3), (1.0, 1.0, 1.0), n_lat=10, n_lon=24,
                   lat_range=(-np.pi / 2, top))
    la = np.arcsin(np.clip(v[:, 2], -1.0, 1.0))
    lo = np.arctan2(v[:, 1], v[:, 0])
    rim = np.radians(28.0) + np.radians(6.0) * np.cos(lo) ** 2
    la2 = -np.pi / 2 + (la + np.pi / 2) * (rim + np.pi / 2) / (top + np.pi / 2)
    v = np.stack([np.cos(la2) * np.cos(lo), np.cos(la2) * np.sin(lo), np.sin(la2)], axis=1)
    return v * (P.eye_radius + 1.1) + np.asarray(c)[None, :], f


def _parts(g: _Grid, info: dict) -> dict[str, Part]:
    parts: dict[str, Part] = {}
    for side, c in zip(("l", "r"), _eye_centres(), strict=True):
        v, f = _sphere(c, (P.eye_radius,) * 3, n_lat=14, n_lon=20)
        parts[f"eyeball_{side}"] = Part(f"eyeball_{side}", v, f, (0.95, 0.94, 0.91), "skull")
        # iris + pupil: a cap on the front of the eyeball, a hair outside it
        la0 = np.arccos(6.0 / (P.eye_radius + 0.15))
        v, f = _sphere(c, (P.eye_radius + 0.15,) * 3, n_lat=4, n_lon=20,
                       lat_range=(la0, np.pi / 2))
        parts[f"iris_{side}"] = Part(f"iris_{side}", v, f, (0.30, 0.20, 0.12), "skull")
        la1 = np.arccos(2.3 / (P.eye_radius + 0.3))
        v, f = _sphere(c, (P.eye_radius + 0.3,) * 3, n_lat=2, n_lon=16,
                       lat_range=(la1, np.pi / 2))
        parts[f"pupil_{side}"] = Part(f"pupil_{side}", v, f, (0.03, 0.03, 0.03), "skull")
        lo, hi = info["eyes"][side][:2]
        v1, f1 = _eyelashes(g, lo, hi, True)
        v2, f2 = _eyelashes(g, lo, hi, False)
        v, f = _merge([(v1, f1), (v2, f2)])
        parts[f"eyelashes_{side}"] = Part(f"eyelashes_{side}", v, f, (0.16, 0.11, 0.08), "skull",
                                          opacity=0.7)
        # the socket lining (conjunctiva) behind the eyeball, seen only at the eye corners; it
        # reaches further forward at the corners (the opening runs a little past the eyeball
        # there) than above and below the iris, so no view looks into the head through a corner
        v, f = _eye_socket(c)
        parts[f"eye_socket_{side}"] = Part(f"eye_socket_{side}", v, f, (0.78, 0.52, 0.50),
                                           "skull")
    v, f = _teeth(True)
    parts["upper_teeth"] = Part("upper_teeth", v, f, (0.93, 0.91, 0.84), "skull")
    v, f = _teeth(False)
    parts["lower_teeth"] = Part("lower_teeth", v, f, (0.93, 0.91, 0.84), "jaw")
    v, f = _gum(True)
    parts["upper_gums"] = Part("upper_gums", v, f, (0.80, 0.45, 0.45), "skull")
    v, f = _gum(False)
    parts["lower_gums"] = Part("lower_gums", v, f, (0.80, 0.45, 0.45), "jaw")
    v, f = _tongue()
    parts["tongue"] = Part("tongue", v, f, (0.78, 0.40, 0.42), "jaw")
    return parts


# ----------------------------------------------------------------------------- jaw weights
def _jaw_weights(verts: np.ndarray, n_grid: int, g: _Grid, info: dict,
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
    out[n_grid + 1:] = 0.5 - 0.5 * bag_sign
    return out


# ----------------------------------------------------------------------------- UVs + texture
_V_GAP = 0.04  # texture space left between the two lip seam rows: the inside of the mouth


def _uv(g: _Grid, info: dict, bag_sign: np.ndarray, n_rings: int
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cylinder map: u from the column angle, v from the nominal row height, with a gap of
    ``_V_GAP`` between the lip seam rows that holds the mouth cavity (its rings map into it)."""
    u_cols = (g.theta + np.pi) / (2 * np.pi)
    yn = g.y_nominal
    v_rows = 0.002 + (1.0 - _V_GAP - 0.004) * (yn - yn[0]) / (P.y_top - yn[0])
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
    return np.concatenate([uv, pole] + rings + [centre]), u_cols, v_rows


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
    # lips: the red part between the vermilion borders, between the mouth corners
    c_r, c_l = info["mouth"]
    jb, jt = g.row("lower_border"), g.row("upper_border")
    lips = (R >= jb) & (R <= jt) & (C >= c_r - 0.6) & (C <= c_l + 0.6)
    soft = np.clip(np.minimum(np.minimum(R - jb, jt - R) * 4.0, 1.0), 0, 1) * \
        np.clip(np.minimum(C - (c_r - 0.6), (c_l + 0.6) - C) * 1.5, 0, 1)
    lipcol = np.array([184.0, 96.0, 96.0])
    a = (lips * np.maximum(soft, 0.35))[..., None]
    img = img * (1 - a) + lipcol * a
    # eyebrows
    by = _brow_y(ax)
    thick = 2.8 + 1.2 * _gauss(ax - 18.0, 7.0) - 1.2 * _smoothstep(40.0, 56.0, ax)
    brow = _smoothstep(1.0, 0.45, np.abs(y - by - 0.8 * _gauss(ax - 14.0, 4.0)) / thick) \
        * _smoothstep(7.0, 16.0, ax) * _smoothstep(58.0, 46.0, ax) * (z > 30)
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
    for sx in (1.0, -1.0):
        n = _gauss(x - sx * 6.0, 2.0) * _gauss(y + 13.5, 1.8) * (z > 80)
        img = img * (1 - 0.6 * n[..., None]) + 0.6 * n[..., None] * np.array([90.0, 50, 45])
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


# ----------------------------------------------------------------------------- feature points
def _nearest(verts, cand, target):
    cand = np.asarray(cand)
    d = np.linalg.norm(verts[cand] - np.asarray(target)[None, :], axis=1)
    return int(cand[np.argmin(d)])


def _feature_points(g: _Grid, info: dict, verts: np.ndarray, faces: np.ndarray,
                    regions: dict) -> dict[str, int]:
    """MPEG-4 FP name -> skin vertex index, by grid position (lips, lids) or as the vertex
    nearest to an anatomical target point."""
    fp: dict[str, int] = {}
    mid = g.nc // 2
    used = np.zeros(len(verts), bool)
    used[np.unique(faces)] = True
    front = np.where((verts[:, 2] > 0) & (np.arange(len(verts)) < g.nr * g.nc) & used)[0]

    def col_at(row: str, x_target: float) -> int:
        j = g.row(row)
        xs = g.pos[j, :, 0]
        cs = np.where(g.pos[j, :, 2] > 0)[0]
        return int(g.idx(j, cs[np.argmin(np.abs(xs[cs] - x_target))]))

    c_r, c_l = info["mouth"]
    # group 2: chin, jaw, inner lips
    # gnathion: the most anterior-inferior point of the chin on the midline
    chin_rows = np.array([g.idx(j, mid) for j in range(g.row("jaw_line") - 2, g.row("chin") + 1)])
    fp["2.1"] = int(chin_rows[np.argmax(verts[chin_rows, 2] - verts[chin_rows, 1])])
    fp["2.10"] = int(g.idx(g.row("chin"), mid))
    fp["2.2"] = int(g.idx(g.row("upper_seam"), mid))
    fp["2.3"] = int(g.idx(g.row("lower_seam"), mid))
    fp["2.4"] = int(g.idx(g.row("upper_seam"), c_l))
    fp["2.5"] = int(g.idx(g.row("upper_seam"), c_r))
    xh = 0.5 * g.pos[g.row("upper_seam"), c_l, 0]
    fp["2.6"] = col_at("upper_seam", xh)
    fp["2.7"] = col_at("upper_seam", -xh)
    fp["2.8"] = col_at("lower_seam", xh)
    fp["2.9"] = col_at("lower_seam", -xh)
    for name, sx in (("2.11", 1), ("2.12", -1)):
        fp[name] = _nearest(verts, front, (sx * 29.0, -74.0, 88.0))
    for name, sx in (("2.13", 1), ("2.14", -1)):
        fp[name] = _nearest(verts, front, (sx * P.x_gonion, P.y_gonion, 18.0))
    # group 3: eyes
    for side, sx, (inner, outer, pupil, up_in, lo_in, up_out, lo_out) in (
            ("l", 1, ("3.11", "3.7", "3.5", "3.1", "3.3", "3.13", "3.9")),
            ("r", -1, ("3.12", "3.8", "3.6", "3.2", "3.4", "3.14", "3.10"))):
        lo, hi, c_in, c_out = info["eyes"][side]
        j_pu = g.row("pupil")
        fp[inner] = int(g.idx(j_pu, c_in))
        fp[outer] = int(g.idx(j_pu, c_out))
        cands = [int(g.idx(j_pu, c)) for c in range(lo + 1, hi)]
        fp[pupil] = _nearest(verts, cands, (sx * P.x_pupil, P.y_pupil, 99.0))
        x_mid = 0.5 * (g.pos[j_pu, c_in, 0] + g.pos[j_pu, c_out, 0])
        cmid = min(range(lo + 1, hi), key=lambda c, xm=x_mid: abs(g.pos[j_pu, c, 0] - xm))
        fp[up_in] = int(g.idx(g.row("lid_upper"), cmid))
        fp[lo_in] = int(g.idx(g.row("lid_lower"), cmid))
        fp[up_out] = int(g.idx(g.row("lid_fold"), cmid))
        fp[lo_out] = int(g.idx(g.row("lid_lower") - 1, cmid))
    # group 4: eyebrows (on the brow line of the texture)
    for names, sx in ((("4.1", "4.3", "4.5"), 1), (("4.2", "4.4", "4.6"), -1)):
        for name, axv in zip(names, (13.0, 35.0, 54.0), strict=True):
            fp[name] = _nearest_xy(verts, front, sx * axv, float(_brow_y(axv)))
    # group 5: cheeks
    fp["5.1"] = _nearest_xy(verts, front, 40.0, -12.0)
    fp["5.2"] = _nearest_xy(verts, front, -40.0, -12.0)
    fp["5.3"] = _nearest_xy(verts, front, 50.0, 10.0)
    fp["5.4"] = _nearest_xy(verts, front, -50.0, 10.0)
    # group 8: outer lips
    xc = g.pos[g.row("upper_seam"), c_l, 0]
    fp["8.1"] = int(g.idx(g.row("upper_border"), mid))
    fp["8.2"] = int(g.idx(g.row("lower_border"), mid))
    fp["8.3"] = int(g.idx(g.row("upper_seam"), c_l + 1))
    fp["8.4"] = int(g.idx(g.row("upper_seam"), c_r - 1))
    fp["8.5"] = col_at("upper_border", 0.62 * xc)
    fp["8.6"] = col_at("upper_border", -0.62 * xc)
    fp["8.7"] = col_at("lower_border", 0.55 * xc)
    fp["8.8"] = col_at("lower_border", -0.55 * xc)
    fp["8.9"] = col_at("upper_border", -6.5)
    fp["8.10"] = col_at("upper_border", 6.5)
    # group 9: nose
    mids = np.array([g.idx(j, mid) for j in range(g.nr)])
    nose_rows = mids[(g.pos[:, mid, 1] > P.y_subnasale) & (g.pos[:, mid, 1] < P.y_nasion)]
    fp["9.3"] = int(nose_rows[np.argmax(verts[nose_rows, 2])])
    fp["9.15"] = int(g.idx(g.row("subnasale"), mid))
    fp["9.1"] = _nearest_xy(verts, front, P.x_alare, -9.0)
    fp["9.2"] = _nearest_xy(verts, front, -P.x_alare, -9.0)
    tip_z = verts[fp["9.3"], 2]
    fp["9.4"] = _nearest(verts, front, (-12.0, -16.0, tip_z - 20.0))  # subalare
    fp["9.5"] = _nearest(verts, front, (12.0, -16.0, tip_z - 20.0))
    fp["9.6"] = _nearest_xy(verts, front, -7.0, 27.0)
    fp["9.7"] = _nearest_xy(verts, front, 7.0, 27.0)
    fp["9.12"] = _nearest_xy(verts, front, 0.0, 12.0)
    fp["9.13"] = _nearest_xy(verts, front, 8.5, 8.0)
    fp["9.14"] = _nearest_xy(verts, front, -8.5, 8.0)
    # group 10: ears (extremes of the ear region)
    ears = regions["ears"]
    yc_e, zc_e = P.ear_centre
    for sx, (top, back, lobe, low_c, up_c) in ((1, ("10.1", "10.3", "10.5", "10.7", "10.9")),
                                              (-1, ("10.2", "10.4", "10.6", "10.8", "10.10"))):
        e = ears[np.sign(verts[ears, 0]) == sx]
        fp[top] = int(e[np.argmax(verts[e, 1])])
        fp[lobe] = int(e[np.argmin(verts[e, 1])])
        fp[back] = int(e[np.argmin(verts[e, 2] - 0.3 * verts[e, 1])])
        fp[low_c] = _nearest(verts, e, (sx * 70.0, yc_e - 22.0, zc_e + 8.0))
        fp[up_c] = _nearest(verts, e, (sx * 70.0, yc_e + 22.0, zc_e + 10.0))
    # group 11: head
    fp["11.4"] = g.nr * g.nc  # the pole
    fp["11.1"] = _nearest_xy(verts, front, 0.0, 92.0)
    fp["11.2"] = _nearest_xy(verts, front, -40.0, 86.0)
    fp["11.3"] = _nearest_xy(verts, front, 40.0, 86.0)
    j_back = int(np.argmin(np.abs(g.y_nominal - 40.0)))
    fp["11.6"] = int(g.idx(j_back, g.nc - 1))
    # exact mirror images: each right FP is the mirror vertex of its left partner
    mirror = cKDTree(verts).query(verts * np.array([-1.0, 1.0, 1.0]))[1]
    for left, right in MPEG4_FP_PAIRS:
        if left in fp:
            fp[right] = int(mirror[fp[left]])
    return fp


def _nearest_xy(verts, cand, x, y):
    """Front-most candidate vertex near (x, y) in the frontal projection."""
    d = np.hypot(verts[cand, 0] - x, verts[cand, 1] - y) - 1e-3 * verts[cand, 2]
    return int(cand[np.argmin(d)])


# ----------------------------------------------------------------------------- regions
def _regions(g: _Grid, info: dict, verts: np.ndarray, faces: np.ndarray, bag_rings,
             weights: np.ndarray) -> dict[str, np.ndarray]:
    nr, nc = g.nr, g.nc
    n_grid = nr * nc
    c_r, c_l = info["mouth"]
    cols = np.arange(c_r, c_l + 1)
    rows = {k: g.row(k) for k in ("lower_border", "lower_front", "lower_seam", "upper_seam",
                                  "upper_front", "upper_border")}
    upper = np.concatenate([g.idx(rows[k], cols) for k in ("upper_seam", "upper_front",
                                                          "upper_border")])
    lower = np.concatenate([g.idx(rows[k], cols) for k in ("lower_seam", "lower_front",
                                                          "lower_border")])
    upper = np.concatenate([upper, bag_rings[1][:len(cols)]])
    lower = np.concatenate([lower, bag_rings[1][len(cols):]])
    reg: dict[str, np.ndarray] = {}
    reg["upper_lip"] = np.sort(upper)
    reg["lower_lip"] = np.sort(lower)
    reg["lips"] = np.sort(np.concatenate([upper, lower]))
    reg["inner_lip_upper"] = g.idx(rows["upper_seam"], cols)          # ordered right -> left
    reg["inner_lip_lower"] = g.idx(rows["lower_seam"], cols)
    reg["outer_lip_upper"] = g.idx(rows["upper_border"], cols)
    reg["outer_lip_lower"] = g.idx(rows["lower_border"], cols)
    reg["inner_mouth"] = np.arange(n_grid + 1, len(verts))
    # nostrils: the pits under the nose
    nostril = np.zeros(n_grid, bool)
    for sx in (1.0, -1.0):
        dd = np.hypot(verts[:n_grid, 0] - sx * 6.0, verts[:n_grid, 1] + 13.0)
        nostril |= (dd < 4.5) & (verts[:n_grid, 2] > 80)
    reg["nostrils"] = np.where(nostril)[0]
    # eyes
    j_lo, j_pu, j_up = g.row("lid_lower"), g.row("pupil"), g.row("lid_upper")
    surf, corners, up_l, lo_l = [], [], [], []
    for side in ("r", "l"):
        lo, hi, c_in, c_out = info["eyes"][side]
        surf.append(g.idx(j_pu, np.arange(lo + 1, hi)))
        up_l.append(g.idx(j_up, np.arange(lo, hi + 1)))
        lo_l.append(g.idx(j_lo, np.arange(lo, hi + 1)))
        for cc in (c_in, c_out):
            corners.append(g.idx(np.array([j_lo, j_pu, j_up]), cc))
            step = 1 if cc == lo else -1
            corners.append(g.idx(np.array([j_lo, j_pu, j_up]), cc - step))
    reg["eye_surface"] = np.sort(np.concatenate(surf))
    reg["eye_corners"] = np.unique(np.concatenate(corners))
    reg["eyelid_upper"] = np.sort(np.concatenate(up_l))
    reg["eyelid_lower"] = np.sort(np.concatenate(lo_l))
    reg["cavities"] = np.unique(np.concatenate([reg["nostrils"], reg["inner_mouth"],
                                                reg["eye_corners"], reg["eye_surface"]]))
    reg["jaw"] = np.where(weights > 0.5)[0]
    x, y, z = verts[:n_grid, 0], verts[:n_grid, 1], verts[:n_grid, 2]
    theta = np.arctan2(x, z)
    yc_e, zc_e = P.ear_centre
    ear = np.zeros(n_grid, bool)
    for sx in (1.0, -1.0):
        base = radius(theta, y, with_eyes=False)
        e = (sx * x > 40) & (np.hypot((y - yc_e) / (P.ear_length / 2 + 3),
                                      (z - zc_e) / (P.ear_width / 2 + 3)) < 1.0)
        ear |= e & (base > 0)
    reg["ears"] = np.where(ear)[0]
    face = (np.abs(theta) < 1.25) & (y > P.y_menton - 6) & (y < 95) & (z > 20)
    face[g.idx(np.arange(nr), 0)] = False
    reg["face"] = np.sort(np.concatenate([np.where(face)[0], reg["inner_mouth"]]))
    j_jaw = g.row("jaw_line")
    neck = np.zeros(n_grid, bool)
    neck[: (j_jaw - 1) * nc] = True
    neck &= ~((np.abs(theta) < 0.8) & (y > P.y_menton - 12))
    reg["neck"] = np.where(neck)[0]
    reg["back_seam_right"] = g.idx(np.arange(nr), 0)
    reg["back_seam_left"] = g.idx(np.arange(nr), nc - 1)
    reg["midline"] = g.idx(np.arange(nr), nc // 2)
    return {k: np.asarray(v, dtype=np.int64) for k, v in reg.items()}


# ----------------------------------------------------------------------------- entry point
def build_generic_head(texture_size: int = 512, seed: int = 0,
                       progress: ProgressFn | None = None) -> Template:
    """Generate the built-in generic head template (deterministic for a given seed)."""
    report(progress, 0.0, "skin grid")
    g, info = _build_grid()
    faces = _grid_faces(g, info)
    n_grid = g.nr * g.nc
    top = g.pos[-1]
    pole = np.array([[0.0, P.y_top, float(np.mean(top[:, 2]))]])
    report(progress, 0.3, "mouth cavity")
    bag_v, bag_f, bag_sign, rings = _mouth_bag(g, info, n_grid + 1)
    verts = np.concatenate([g.pos.reshape(-1, 3), pole, bag_v])
    faces = np.concatenate([faces, bag_f])
    report(progress, 0.45, "parts")
    parts = _parts(g, info)
    weights = _jaw_weights(verts, n_grid, g, info, bag_sign)
    regions = _regions(g, info, verts, faces, rings, weights)
    fps = _feature_points(g, info, verts, faces, regions)
    report(progress, 0.6, "texture")
    uv, u_cols, v_rows = _uv(g, info, bag_sign, len(_BAG_RINGS))
    tex = _texture(g, info, u_cols, v_rows, texture_size, seed)
    lx, ly, lz = P.condyle
    jaw = JawModel(pivot_left=np.array([lx, ly, lz]), pivot_right=np.array([-lx, ly, lz]),
                   glide_per_rad=P.glide_per_rad, weights=weights)
    t = Template(name="generic head", vertices=verts, faces=faces, uv=uv, texture=tex,
                 feature_points=fps, regions=regions, parts=parts, jaw=jaw,
                 source=f"{GENERATOR_VERSION} (app.model.headgen, seed {seed}, "
                        f"texture {texture_size}px)")
    t.validate()
    report(progress, 1.0, "done")
    return t
