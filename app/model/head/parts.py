"""The rigid parts of the generic head: eyeballs, irises, pupils, eye sockets, eyelashes,
teeth, gums and tongue (head frame, mm)."""

from __future__ import annotations

import numpy as np

from app.model.head.grid import _Grid
from app.model.head.shape import P, _eye_centres
from app.model.head.template import Part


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
