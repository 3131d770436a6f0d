"""Shape of the built-in generic head: anthropometric parameters and the skin radius field.

The skin of the generic head (:mod:`app.model.head.generate`) is a grid in cylinder coordinates; every
vertex sits at the distance :func:`radius` from the vertical axis: a superellipse cross-section
whose depth, width and squareness vary with height, plus smooth feature bumps (brow ridge, eye
sockets wrapped around the eyeballs, nose, lips, chin, cheek bones, ears) and a jaw line that
overhangs the neck. Units mm, axes as in :mod:`app.model.head.template`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator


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
    y_ala: float = -10.0          # height of the middle of the nose wings
    x_nostril: float = 6.6        # centre of each nostril opening (mm from the midline)
    nostril_depth: float = 4.0    # how far the nostrils reach up into the nose
    y_stomion: float = -40.0
    x_cheilion: float = 23.0      # half-width of the lips' shape (the radius field)
    x_corner: float = 21.3        # the inner lip corners are on the columns nearest to this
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
    n_half_columns: int = 26      # columns from the front to the back on one side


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
    # (the tip lobule narrower than the wings beside it: a rounded tip, not a wedge)
    width = _profile([(y_root, 9.0), (30, 8.5), (20, 9.5), (8, 10.5), (0, 11.0), (-8, 10.0),
                      (P.y_subnasale - 4, 8.0)])(yy)
    inside = (y > P.y_subnasale - 4) & (y < y_root)
    d += np.where(inside, prot(yy), 0.0) * np.exp(-np.abs(x / width) ** 2.4) * front
    for sx in (1.0, -1.0):
        # alae (nose wings): a rounded lobe on each side of the tip, its top edge a crease
        # (the supra-alar groove) and its outer edge the deep alar-facial groove to the cheek
        wing = _gauss(x - sx * (P.x_alare - 4.0), 3.6) * _gauss(y - P.y_ala, 4.2)
        d += 9.0 * wing * front
        d -= 1.8 * _gauss(x - sx * (P.x_alare - 3.0), 2.6) * _gauss(y - (P.y_ala + 6.5), 2.2) * front
        d -= 2.6 * _gauss(np.abs(x) - (P.x_alare + 0.8), 1.5) * _gauss(y - P.y_ala, 4.5) * front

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
    # the skin between the nose and the upper lip stands forward, the cheeks beside the nose
    # lie back (both measured against the ICT face)
    d += 3.4 * _gauss(x, 11.0) * _gauss(y + 26.0, 5.5) * front
    d -= 2.4 * _gauss(np.abs(x) - 26.0, 5.0) * _gauss(y + 16.0, 5.0) * front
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
