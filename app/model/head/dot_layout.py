"""The 116 painted dots of a capture session, anchored on the template skin.

As in the paper (Fig. 9) the dots are fixed once on the neutral face: each dot is a barycentric
anchor ``(triangle, bary)`` on ``template.triangles()``, so it follows the skin through every
deformation. The layout is denser around the lips, where speech moves the skin most, sparser on
forehead, cheeks and jaw; it is symmetric about x = 0 (a make-up artist paints both sides alike).

:func:`make_dot_layout` places them deterministically by weighted farthest-point sampling: the
next dot goes where the distance to the nearest dot, divided by the wanted local spacing, is
largest; the spacing grows from ``lip_spacing_mm`` on the lips to ``far_spacing_mm`` a few
centimetres away. Points in cavities (nostrils, the inside of the mouth), around the eye openings,
on the ears or facing away from the front are never used; on the lips, dots go right up to the lip
line (their disc stays on its own lip), where pressing and rolling the lips hides them.

Dots go on bare skin only, as a technician paints them: a dark dot on an eyebrow or in the hair
is invisible. Where the person's texture (in UV space) is dark -- darker than
``DARK_SHARE`` of the face's median brightness -- is no place for a dot: no dot's centre lies
within its radius plus ``dark_margin_mm`` (a dot radius by default) of a dark texel, on either
side of the face. Near the midline a candidate is either one dot *on* the midline (``|x| <=
MID_TOL_MM``, snapped to x = 0) or a mirror pair at least ``min_spacing_mm`` apart; in between
it is not used, and no two dots are ever closer than ``min_spacing_mm``.

:func:`paint_dots` paints them into a texture in UV space (so they stretch and hide with the skin
when rendered); :func:`dot_samples` gives points on each dot's disc for visibility tests.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from app.errors import InputFileError, read_json_file

N_DOTS = 116
INK_RGB = (28, 24, 30)
MIN_SPACING_MM = 4.0     # no two dots closer (centre to centre), mirror pairs included
MID_TOL_MM = 1.5         # candidates this close to x = 0 become one dot on the midline
DARK_SHARE = 0.6         # texels darker than this share of the face's median are brow / hair


def texture_brightness(texture: np.ndarray, uv: np.ndarray, uv_origin: str = "bottom"
                       ) -> np.ndarray:
    """(q,) brightness (max of R, G, B; nearest texel) of an (h, w, 3) texture at (q, 2) UVs.

    The maximum channel keeps the red lips bright and the brown brows and hair dark.
    """
    tex = np.asarray(texture)
    h, w = tex.shape[:2]
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    col = np.clip(np.floor(uv[:, 0] * w).astype(np.int64), 0, w - 1)
    vv = 1.0 - uv[:, 1] if uv_origin == "bottom" else uv[:, 1]
    row = np.clip(np.floor(vv * h).astype(np.int64), 0, h - 1)
    return tex[row, col].max(axis=-1).astype(np.float64) if tex.ndim == 3 else \
        tex[row, col].astype(np.float64)


def dark_skin_points(template, texture: np.ndarray | None = None, step_mm: float = 0.5,
                     dark_share: float = DARK_SHARE) -> np.ndarray:
    """(d, 3) rest-skin points (about ``step_mm`` apart) of the face where the texture is dark
    (brows, hair): brightness under ``dark_share`` of the face's median.

    Cavities, nostrils and the eyes are left out (dots keep off them anyway). Empty when there
    is no texture.
    """
    tex = template.texture if texture is None else texture
    if tex is None or getattr(template, "uv", None) is None:
        return np.zeros((0, 3))
    v = np.asarray(template.vertices, dtype=np.float64)
    uv = np.asarray(template.uv, dtype=np.float64)
    tris = template.triangles()
    n = len(v)
    face = np.zeros(n, dtype=bool)
    face_idx = _region(template, "face")
    face[face_idx if len(face_idx) else np.arange(n)] = True
    bad = np.zeros(n, dtype=bool)
    for nm in ("cavities", "nostrils", "inner_mouth", "eye_surface", "eye_corners"):
        bad[_region(template, nm)] = True
    use = np.nonzero(face[tris].all(1) & ~bad[tris].any(1))[0]
    if not len(use):
        return np.zeros((0, 3))
    longest = np.linalg.norm(v[tris[use]] - np.roll(v[tris[use]], 1, axis=1), axis=2).max(axis=1)
    m = int(np.clip(np.ceil(float(np.percentile(longest, 90)) / step_mm), 2, 48))
    g = np.array([(i, j, m - i - j) for i in range(m + 1) for j in range(m + 1 - i)],
                 dtype=np.float64) / m                                    # (s, 3)
    out = []
    bright_all = []
    for s0 in range(0, len(use), 256):
        tt = tris[use[s0:s0 + 256]]
        b = texture_brightness(tex, np.einsum("sj,tjc->tsc", g, uv[tt]).reshape(-1, 2))
        bright_all.append(b)
        out.append(np.einsum("sj,tjc->tsc", g, v[tt]).reshape(-1, 3))
    bright = np.concatenate(bright_all)
    pts = np.concatenate(out)
    return pts[bright < dark_share * float(np.median(bright))]


# --------------------------------------------------------------------------------------- geometry
def triangle_normals(vertices: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(k, 3) unit normals of (k, 3) triangles (counter-clockwise = outward)."""
    v = np.asarray(vertices, dtype=np.float64)
    n = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def closest_points_on_triangles(points: np.ndarray, vertices: np.ndarray, tris: np.ndarray,
                                candidates: np.ndarray | None = None
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point on a triangle mesh for each query point (brute force, vectorised).

    Args:
        points: (q, 3); vertices: (n, 3); tris: (k, 3).
        candidates: optional (c,) triangle indices to search among (default: all).
    Returns:
        (tri (q,) int64, bary (q, 3), dist (q,)).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(vertices, dtype=np.float64)
    cand = np.arange(len(tris)) if candidates is None else np.asarray(candidates, dtype=np.int64)
    a, b, c = (v[tris[cand, i]] for i in range(3))
    best_t = np.zeros(len(p), dtype=np.int64)
    best_b = np.zeros((len(p), 3))
    best_d = np.full(len(p), np.inf)
    step = max(1, 400_000 // max(len(cand), 1))
    for s in range(0, len(p), step):
        q = p[s:s + step, None, :]                      # (m, 1, 3)
        bary, d2 = _closest_on_tris(q, a[None], b[None], c[None])
        j = np.argmin(d2, axis=1)
        r = np.arange(len(j))
        best_t[s:s + step] = cand[j]
        best_b[s:s + step] = bary[r, j]
        best_d[s:s + step] = np.sqrt(d2[r, j])
    return best_t, best_b, best_d


def _closest_on_tris(p, a, b, c):
    """Closest point on triangles (a, b, c) to p (broadcast shapes (..., 3)); Ericson's regions.

    Returns (bary (..., 3), squared distance (...)).
    """
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("...i,...i", ab, ap), np.einsum("...i,...i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("...i,...i", ab, bp), np.einsum("...i,...i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("...i,...i", ab, cp), np.einsum("...i,...i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    shape = np.broadcast_shapes(d1.shape, va.shape)
    u = np.zeros(shape)
    w = np.zeros(shape)   # bary = (1 - u - w, u, w) for (a, b, c)
    done = np.zeros(shape, dtype=bool)

    def put(mask, uu, ww):
        nonlocal done
        m = mask & ~done
        u[m] = np.broadcast_to(uu, shape)[m]
        w[m] = np.broadcast_to(ww, shape)[m]
        done |= m

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), 0.0, 0.0)                                  # vertex a
        put((d3 >= 0) & (d4 <= d3), 1.0, 0.0)                                 # vertex b
        put((d6 >= 0) & (d5 <= d6), 0.0, 1.0)                                 # vertex c
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), d1 / (d1 - d3), 0.0)           # edge ab
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 0.0, d2 / (d2 - d6))           # edge ac
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), 1.0 - t, t)      # edge bc
        den = va + vb + vc
        put(np.ones(shape, dtype=bool), vb / den, vc / den)                   # inside
    u = np.nan_to_num(u)
    w = np.nan_to_num(w)
    bary = np.stack([1.0 - u - w, u, w], axis=-1)
    q = bary[..., 0:1] * a + bary[..., 1:2] * b + bary[..., 2:3] * c
    return bary, np.einsum("...i,...i", p - q, p - q)


def front_visible(vertices: np.ndarray, tris: np.ndarray, points: np.ndarray,
                  rotation: np.ndarray | None = None, cell_mm: float = 1.0,
                  tol_mm: float = 1.0) -> np.ndarray:
    """(q,) bool: which points on the mesh are seen by an orthographic camera looking along -z
    (after ``rotation`` (3, 3) of the mesh), i.e. no surface lies in front of them.

    A z-buffer of the triangles on a ``cell_mm`` grid, vectorised over triangles.
    """
    r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    v = np.asarray(vertices, dtype=np.float64) @ r.T
    q = np.asarray(points, dtype=np.float64).reshape(-1, 3) @ r.T
    lo = v[:, :2].min(axis=0) - cell_mm
    nx, ny = (np.ceil((v[:, :2].max(axis=0) - lo) / cell_mm).astype(int) + 2)
    zbuf = np.full(nx * ny, -np.inf)
    # only triangles facing the camera can be the front-most surface of a closed head
    nz = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])[:, 2]
    tris = tris[nz > 0]
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    g = (v[:, :2] - lo) / cell_mm
    ga, gb, gc = g[tris[:, 0]], g[tris[:, 1]], g[tris[:, 2]]
    gmin = np.floor(np.minimum(np.minimum(ga, gb), gc)).astype(int)
    gmax = np.ceil(np.maximum(np.maximum(ga, gb), gc)).astype(int)
    cnt = np.prod(gmax - gmin + 1, axis=1)
    owner = np.repeat(np.arange(len(tris)), cnt)
    local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    wx = (gmax - gmin + 1)[owner, 0]
    ix = gmin[owner, 0] + local % wx
    iy = gmin[owner, 1] + local // wx
    px, py = ix.astype(float), iy.astype(float)
    A, B, C = ga[owner], gb[owner], gc[owner]
    det = (B[:, 1] - C[:, 1]) * (A[:, 0] - C[:, 0]) + (C[:, 0] - B[:, 0]) * (A[:, 1] - C[:, 1])
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    l0 = ((B[:, 1] - C[:, 1]) * (px - C[:, 0]) + (C[:, 0] - B[:, 0]) * (py - C[:, 1])) / det
    l1 = ((C[:, 1] - A[:, 1]) * (px - C[:, 0]) + (A[:, 0] - C[:, 0]) * (py - C[:, 1])) / det
    l2 = 1.0 - l0 - l1
    inside = ok & (l0 >= -1e-6) & (l1 >= -1e-6) & (l2 >= -1e-6)
    z = l0 * a[owner, 2] + l1 * b[owner, 2] + l2 * c[owner, 2]
    cell = (ix * ny + iy)[inside]
    np.maximum.at(zbuf, cell, z[inside])
    gq = (q[:, :2] - lo) / cell_mm
    # a point is seen if it is (nearly) the front-most surface at the grid nodes around it
    seen = np.zeros(len(q), dtype=bool)
    for dx in (0, 1):
        for dy in (0, 1):
            jx = np.clip(np.floor(gq[:, 0]).astype(int) + dx, 0, nx - 1)
            jy = np.clip(np.floor(gq[:, 1]).astype(int) + dy, 0, ny - 1)
            seen |= q[:, 2] >= zbuf[jx * ny + jy] - tol_mm
    return seen


def _rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


# --------------------------------------------------------------------------------------- layout
@dataclass(eq=False)
class DotLayout:
    """K dots anchored on ``template.triangles()``.

    names (K,) str; triangles (K,) int64; bary (K, 3) float64; groups (K,) str ("lips",
    "perioral", "nose", "cheek", "forehead", "chin", "jaw"); radius_mm (K,) float64.
    """

    names: np.ndarray
    triangles: np.ndarray
    bary: np.ndarray
    groups: np.ndarray
    radius_mm: np.ndarray
    template_name: str = ""

    def __post_init__(self) -> None:
        self.names = np.asarray(self.names).astype(str)
        self.triangles = np.asarray(self.triangles, dtype=np.int64)
        self.bary = np.asarray(self.bary, dtype=np.float64)
        self.groups = np.asarray(self.groups).astype(str)
        self.radius_mm = np.asarray(self.radius_mm, dtype=np.float64)

    @property
    def n_dots(self) -> int:
        return int(self.names.shape[0])

    def positions(self, skin: np.ndarray, tris: np.ndarray) -> np.ndarray:
        """Dot centres on a skin: (n, 3) -> (K, 3), or (T, n, 3) -> (T, K, 3)."""
        s = np.asarray(skin, dtype=np.float64)
        corners = s[..., tris[self.triangles], :]                 # (..., K, 3, 3)
        return np.einsum("kj,...kjc->...kc", self.bary, corners)

    def normals(self, skin: np.ndarray, tris: np.ndarray) -> np.ndarray:
        """(K, 3) unit normals of the dots' triangles on an (n, 3) skin."""
        return triangle_normals(skin, tris[self.triangles])

    def to_json(self) -> dict:
        return {"format": "viseme-studio-dot-layout", "version": 1,
                "template": self.template_name,
                "dots": [{"name": str(n), "triangle": int(t), "bary": [float(x) for x in b],
                          "group": str(g), "radius_mm": float(r)}
                         for n, t, b, g, r in zip(self.names, self.triangles, self.bary,
                                                  self.groups, self.radius_mm)]}

    @staticmethod
    def from_json(d: dict, path: str | Path = "dots.json", n_triangles: int | None = None
                  ) -> DotLayout:
        if not isinstance(d, dict) or d.get("format") != "viseme-studio-dot-layout":
            raise InputFileError(path, "not a dot layout", field="format")
        dots = d.get("dots")
        if not isinstance(dots, list) or not dots:
            raise InputFileError(path, "expected a non-empty list", field="dots")
        from app.guarded import integer, number, numbers, string

        rows = []
        seen: set[str] = set()
        for i, e in enumerate(dots):
            f = f"dots[{i}]"
            if not isinstance(e, dict):
                raise InputFileError(path, "expected an object with name, triangle, bary",
                                     field=f)
            name = string(e, "name", path, prefix=f, max_len=200)
            if not name or name in seen:
                raise InputFileError(path, f"dot names must be unique and not empty "
                                           f"({name!r:.40})", field=f + ".name")
            seen.add(name)
            t = integer(e, "triangle", path, prefix=f, lo=0,
                        hi=(n_triangles - 1) if n_triangles is not None else 2**31 - 1)
            if "bary" not in e:
                raise InputFileError(path, "missing", field=f + ".bary")
            b = numbers(e["bary"], path, f + ".bary", lo=-1e-6, hi=1.0 + 1e-6, length=3)
            if abs(sum(b) - 1) > 1e-6:
                raise InputFileError(path, "bary must be 3 numbers >= 0 summing to 1",
                                     field=f + ".bary")
            rows.append((name, t, b, string(e, "group", path, prefix=f, default="", max_len=200),
                         number(e, "radius_mm", path, prefix=f, default=1.5, lo=0.0, hi=50.0,
                                lo_open=True, unit="mm")))
        n, t, b, g, r = zip(*rows)
        return DotLayout(np.array(n), np.array(t), np.array(b), np.array(g), np.array(r),
                         str(d.get("template", "")))


def save_dot_layout(layout: DotLayout, path: str | Path) -> None:
    Path(path).write_text(json.dumps(layout.to_json(), indent=1) + "\n", encoding="utf-8")


def load_dot_layout(path: str | Path, n_triangles: int | None = None) -> DotLayout:
    path = Path(path)
    return DotLayout.from_json(read_json_file(path), path, n_triangles)


def _fp(template, name: str) -> np.ndarray | None:
    i = template.feature_points.get(name)
    return None if i is None else np.asarray(template.vertices[i], dtype=np.float64)


def _region(template, name: str) -> np.ndarray:
    return np.asarray(template.regions.get(name, np.zeros(0, dtype=np.int64)), dtype=np.int64)


def make_dot_layout(template, n_dots: int = N_DOTS, *, lip_spacing_mm: float = 5.5,
                    far_spacing_mm: float = 17.0, falloff_mm: float = 30.0,
                    dot_radius_mm: float = 1.6, lip_dot_radius_mm: float = 1.25,
                    lip_line_dots: bool = True, texture: np.ndarray | None = None,
                    dark_margin_mm: float | None = None,
                    min_spacing_mm: float = MIN_SPACING_MM) -> DotLayout:
    """Place ``n_dots`` dots on the neutral template (deterministic; see the module docstring).

    ``texture`` (h, w, 3) uint8 is the person's texture in the template's UV layout (default
    ``template.texture``): its dark parts (brows, hair) get no dots, with ``dark_margin_mm``
    (default ``dot_radius_mm``) between a dot's disc and the dark texels.
    """
    v = np.asarray(template.vertices, dtype=np.float64)
    tris = template.triangles()
    n = len(v)

    def mask(names) -> np.ndarray:
        m = np.zeros(n, dtype=bool)
        for nm in names:
            m[_region(template, nm)] = True
        return m

    face = mask(["face"]) if len(_region(template, "face")) else np.ones(n, dtype=bool)
    lips = mask(["lips", "upper_lip", "lower_lip"])
    forbidden = mask(["cavities", "nostrils", "inner_mouth", "eye_corners", "ears", "eye_surface"])
    tri_ok = face[tris].all(1) & ~forbidden[tris].any(1)
    # the vermilion next to the lip line is usable (make-up artists paint dots right up to it:
    # these are the dots that pressing, rolling and tucking the lips hide), but not a triangle
    # that bridges the mouth slit (touching both inner lip contours)
    iu, il = _region(template, "inner_lip_upper"), _region(template, "inner_lip_lower")
    if len(iu) and len(il):
        tri_ok &= ~(np.isin(tris, iu).any(1) & np.isin(tris, il).any(1))
    # mirror images may land on any usable face triangle: the quads' diagonals are not
    # mirror-symmetric, so the stricter per-triangle filters below differ slightly by side
    mirror_t = np.nonzero(tri_ok)[0]
    nrm = triangle_normals(v, tris)
    cen = v[tris].mean(axis=1)
    tri_ok &= nrm[:, 2] > 0.45                     # faces the front camera at rest
    # keep clear of the eye openings and lids: an ellipse around each eye (from the pupil, or
    # from the eye corners when the template names no pupils), and the eye sockets
    for pupil_fp, corners in (("3.5", ("3.7", "3.11")), ("3.6", ("3.8", "3.12"))):
        pupil = _fp(template, pupil_fp)
        cpts = [c for c in (_fp(template, k) for k in corners) if c is not None]
        half_w = 19.0
        if len(cpts) == 2:
            half_w = max(half_w, 0.5 * float(np.linalg.norm(cpts[0] - cpts[1])) + 5.0)
            if pupil is None:
                pupil = 0.5 * (cpts[0] + cpts[1])
        if pupil is None:
            continue
        d = (cen - pupil) / np.array([half_w, 10.0, 1e9])
        tri_ok &= np.sum(d ** 2, axis=1) > 1.0
    sockets = _region(template, "eye_sockets")
    if len(sockets):
        sp = v[sockets]
        for s0 in range(0, len(cen), 2000):
            dd = np.linalg.norm(cen[s0:s0 + 2000, None] - sp[None], axis=2).min(axis=1)
            tri_ok[s0:s0 + 2000] &= dd >= 4.0
    # no higher than the hairline / below the jaw line
    hair = _fp(template, "11.1")
    if hair is not None:
        tri_ok &= cen[:, 1] < hair[1] - 6.0
    chin = _fp(template, "2.1")
    if chin is not None:
        tri_ok &= cen[:, 1] > chin[1] + 3.0
    cand_t = np.nonzero(tri_ok)[0]
    if len(cand_t) < n_dots:
        raise ValueError(f"template {getattr(template, 'name', '')!r}: only {len(cand_t)} usable "
                         f"face triangles for {n_dots} dots")
    # candidate points: 4 per triangle
    bs = np.array([[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6],
                   [1 / 6, 1 / 6, 2 / 3]])
    ct = np.repeat(cand_t, len(bs))
    cb = np.tile(bs, (len(cand_t), 1))
    cp = np.einsum("kj,kjc->kc", cb, v[tris[ct]])
    # a dot's disc stays on its own lip: keep its centre a radius (and a margin) off the lip line
    if len(iu) and len(il):
        keep = np.ones(len(cp), dtype=bool)
        for contour in (iu, il):
            c = v[contour[np.argsort(v[contour, 0], kind="stable")]]
            f = np.linspace(0.0, 1.0, 9)[:-1]
            line = np.concatenate([c[:-1] + fk * (c[1:] - c[:-1]) for fk in f] + [c])
            keep &= cKDTree(line).query(cp)[0] >= lip_dot_radius_mm + 0.4
        ct, cb, cp = ct[keep], cb[keep], cp[keep]
    # bare skin only: not on or next to the brows and the hair (dark in the texture), on this
    # side nor at the mirror image
    dark = dark_skin_points(template, texture)
    if len(dark):
        clear = dot_radius_mm + (dot_radius_mm if dark_margin_mm is None else dark_margin_mm)
        tree = cKDTree(dark)
        keep = (tree.query(cp)[0] >= clear) & (tree.query(cp * [-1.0, 1.0, 1.0])[0] >= clear)
        ct, cb, cp = ct[keep], cb[keep], cp[keep]
    # near the midline: one dot on it, or a mirror pair at least the minimum spacing apart
    keep = (np.abs(cp[:, 0]) <= MID_TOL_MM) | (2.0 * np.abs(cp[:, 0]) >= min_spacing_mm)
    ct, cb, cp = ct[keep], cb[keep], cp[keep]
    # seen by a front camera, also from a little above, below and to the sides (the head moves,
    # the jaw opens): nothing of the face may lie in front of a dot
    seen = np.ones(len(cp), dtype=bool)
    for rot in (np.eye(3), _rot_x(12.0), _rot_x(-12.0), _rot_y(12.0), _rot_y(-12.0)):
        seen &= front_visible(v, tris, cp, rot)
    ct, cb, cp = ct[seen], cb[seen], cp[seen]
    # wanted spacing from the distance to the lips
    lip_pts = v[lips] if lips.any() else v[[template.feature_points.get("8.1", 0)]]
    d_lip = np.full(len(cp), np.inf)
    for s in range(0, len(cp), 4000):
        dd = np.linalg.norm(cp[s:s + 4000, None, :] - lip_pts[None, :, :], axis=2)
        d_lip[s:s + 4000] = dd.min(axis=1)
    ramp = np.clip(d_lip / falloff_mm, 0.0, 1.0)
    ramp = ramp * ramp * (3 - 2 * ramp)
    spacing = lip_spacing_mm + (far_spacing_mm - lip_spacing_mm) * ramp
    # symmetric farthest-point sampling on the x >= 0 half
    half = cp[:, 0] > -MID_TOL_MM
    on_mid = np.abs(cp[:, 0]) <= MID_TOL_MM
    idx_half = np.nonzero(half)[0]
    mirror = cp * np.array([-1.0, 1.0, 1.0])
    chosen: list[int] = []
    dmin = np.full(len(cp), np.inf)       # distance (over spacing) of each candidate to the dots
    dabs = np.full(len(cp), np.inf)       # the same in mm (never under min_spacing_mm)
    mid_pos = cp * np.array([0.0, 1.0, 1.0])   # where a midline candidate's dot goes
    nose = template.feature_points.get("9.3")
    start = int(idx_half[np.argmin(np.linalg.norm(cp[idx_half] - v[nose], axis=1))]) \
        if nose is not None else int(idx_half[np.argmax(cp[idx_half, 2])])
    count = 0

    mirror_anchor: dict[int, tuple[int, np.ndarray]] = {}
    banned = np.zeros(len(cp), dtype=bool)

    def add(i: int) -> int:
        """Take candidate i (and its mirror image); 0 if its mirror image is off the usable
        triangles (the candidate is then banned)."""
        nonlocal dmin, dabs
        if not on_mid[i]:
            t, b, dist = closest_points_on_triangles(mirror[i], v, tris, mirror_t)
            if dist[0] > 0.6:
                banned[i] = True
                return 0
            mirror_anchor[i] = (int(t[0]), b[0])
        chosen.append(i)
        for q in ((cp[i], mirror[i]) if not on_mid[i] else (mid_pos[i],)):
            dq = np.linalg.norm(cp - q, axis=1)
            dmin = np.minimum(dmin, dq / spacing)
            dabs = np.minimum(dabs, dq)
        return 1 if on_mid[i] else 2

    count += add(start)
    # dots along the lip line, as make-up artists paint them: on the vermilion close to where
    # the lips meet and at the mouth corners (these are the dots that lip pressing, rolling
    # and the corners hide); snapped to the nearest usable candidate
    if lip_line_dots:
        for outer, inner, frac in (("8.1", "2.2", 0.75), ("8.2", "2.3", 0.75), ("8.5", "2.6", 0.75),
                                   ("8.7", "2.8", 0.75), ("8.3", "2.4", 0.5)):
            a, b = _fp(template, outer), _fp(template, inner)
            if a is None or b is None or count + 2 > n_dots:
                continue
            target = a + frac * (b - a)
            j = idx_half[np.argmin(np.linalg.norm(cp[idx_half] - target, axis=1))]
            if np.linalg.norm(cp[j] - target) < 4.0 and dmin[j] > 0.4 \
                    and dabs[j] >= min_spacing_mm:
                count += add(int(j))
    while count < n_dots:
        score = np.where(half & ~banned & (dabs >= min_spacing_mm), dmin, -np.inf)
        if n_dots - count == 1:
            score = np.where(on_mid, score, -np.inf)
        i = int(np.argmax(score))
        if not np.isfinite(score[i]) or score[i] <= 0:
            raise ValueError("ran out of candidate positions for dots")
        count += add(i)
    # anchors: the picked ones, and their mirror images on the mesh
    anchors_t, anchors_b, pos = [], [], []
    for i in chosen:
        if on_mid[i]:       # put midline dots exactly on the midline
            t, b, _ = closest_points_on_triangles(cp[i] * [0.0, 1.0, 1.0], v, tris, mirror_t)
            anchors_t.append(int(t[0]))
            anchors_b.append(b[0])
            pos.append(np.einsum("j,jc->c", b[0], v[tris[t[0]]]))
            continue
        anchors_t.append(ct[i])
        anchors_b.append(cb[i])
        pos.append(cp[i])
        t, b = mirror_anchor[i]
        anchors_t.append(t)
        anchors_b.append(b)
        pos.append(np.einsum("j,jc->c", b, v[tris[t]]))
    anchors_t = np.array(anchors_t)
    anchors_b = np.clip(np.array(anchors_b), 0.0, 1.0)
    anchors_b /= anchors_b.sum(axis=1, keepdims=True)
    pos = np.array(pos)
    groups = _groups(template, pos, anchors_t, tris, lips)
    on_lip = groups == "lips"
    radius = np.where(on_lip, lip_dot_radius_mm, dot_radius_mm)
    # stable order: by group, then top to bottom, then right to left of the image
    gorder = {g: k for k, g in enumerate(["lips", "perioral", "nose", "chin", "cheek",
                                          "forehead", "jaw"])}
    order = np.lexsort((pos[:, 0].round(3), -pos[:, 1].round(3),
                        np.array([gorder[g] for g in groups])))
    names, counters = [], {}
    for k in order:
        g = groups[k]
        counters[g] = counters.get(g, 0) + 1
        names.append(f"{g}_{counters[g]:02d}")
    return DotLayout(np.array(names), anchors_t[order], anchors_b[order], groups[order],
                     radius[order], getattr(template, "name", ""))


def _groups(template, pos: np.ndarray, tri: np.ndarray, tris: np.ndarray,
            lips: np.ndarray) -> np.ndarray:
    """A coarse anatomical label per dot, for names and statistics."""
    v = template.vertices
    lip_pts = v[lips] if lips.any() else pos[:1]
    d_lip = np.linalg.norm(pos[:, None] - lip_pts[None], axis=2).min(axis=1)
    fp = {k: _fp(template, k) for k in ("9.3", "9.15", "4.3", "4.4", "2.10", "2.1", "8.3", "8.4")}
    brow_y = np.mean([fp[k][1] for k in ("4.3", "4.4") if fp[k] is not None]) \
        if fp["4.3"] is not None or fp["4.4"] is not None else pos[:, 1].max() - 30
    nose_tip = fp["9.3"] if fp["9.3"] is not None else pos[np.argmax(pos[:, 2])]
    corner_x = abs(fp["8.3"][0]) if fp["8.3"] is not None else 25.0
    mouth_y = np.mean(v[lips][:, 1]) if lips.any() else nose_tip[1] - 35
    out = []
    for p, t, d in zip(pos, tri, d_lip):
        on_lips = lips[tris[t]].sum() >= 2
        if on_lips:
            out.append("lips")
        elif d < 14.0:
            out.append("perioral")
        elif p[1] > brow_y + 4:
            out.append("forehead")
        elif abs(p[0]) < 20 and p[1] > mouth_y + 8 and np.linalg.norm(p - nose_tip) < 40:
            out.append("nose")
        elif p[1] < mouth_y - 8 and abs(p[0]) < corner_x + 12:
            out.append("chin")
        elif p[1] < mouth_y - 8:
            out.append("jaw")
        else:
            out.append("cheek")
    return np.array(out)


# --------------------------------------------------------------------------------------- painting
def _tangent_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def dot_samples(layout: DotLayout, template, n_ring: int = 8, ring: float = 0.7
                ) -> tuple[np.ndarray, np.ndarray]:
    """Points on each dot's disc for visibility tests, as anchors on ``template.triangles()``.

    Returns (triangles (K, 1 + n_ring) int64, bary (K, 1 + n_ring, 3)): the centre, then
    ``n_ring`` points at ``ring * radius`` around it, projected onto the rest skin.
    """
    v = np.asarray(template.vertices, dtype=np.float64)
    tris = template.triangles()
    centres = layout.positions(v, tris)
    normals = layout.normals(v, tris)
    K = layout.n_dots
    out_t = np.zeros((K, 1 + n_ring), dtype=np.int64)
    out_b = np.zeros((K, 1 + n_ring, 3))
    out_t[:, 0] = layout.triangles
    out_b[:, 0] = layout.bary
    ang = 2 * np.pi * np.arange(n_ring) / n_ring
    tc = v[tris].mean(axis=1)
    for k in range(K):
        t1, t2 = _tangent_frame(normals[k])
        r = ring * layout.radius_mm[k]
        q = centres[k] + r * (np.cos(ang)[:, None] * t1 + np.sin(ang)[:, None] * t2)
        near = np.nonzero(np.linalg.norm(tc - centres[k], axis=1) < r + 25.0)[0]
        t, b, _ = closest_points_on_triangles(q, v, tris, near)
        out_t[k, 1:] = t
        out_b[k, 1:] = b
    return out_t, out_b


def texture_scale_for_dots(template, texture_shape: tuple[int, int], layout: DotLayout,
                           texel_mm: float = 0.3, max_size: int = 4096) -> float:
    """Factor by which to enlarge a texture so dots get texels of about ``texel_mm`` mm."""
    v = np.asarray(template.vertices, dtype=np.float64)
    uv = np.asarray(template.uv, dtype=np.float64)
    tris = template.triangles()[layout.triangles]
    h, w = texture_shape
    a3 = 0.5 * np.linalg.norm(np.cross(v[tris[:, 1]] - v[tris[:, 0]],
                                       v[tris[:, 2]] - v[tris[:, 0]]), axis=1)
    e1 = (uv[tris[:, 1]] - uv[tris[:, 0]]) * [w, h]
    e2 = (uv[tris[:, 2]] - uv[tris[:, 0]]) * [w, h]
    a2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    ok = a2 > 1e-9
    mm_per_texel = float(np.median(np.sqrt(a3[ok] / a2[ok]))) if ok.any() else 1.0
    scale = max(1.0, mm_per_texel / texel_mm)
    return float(min(scale, max_size / max(h, w)))


def paint_dots(texture: np.ndarray, template, layout: DotLayout, *, ink=INK_RGB,
               opacity: float = 0.93, uv_origin: str = "bottom") -> np.ndarray:
    """Paint the dots into a copy of ``texture`` (h, w, 3) uint8 through the template's UVs.

    Each texel whose rest 3D position lies within a dot's radius of its centre is inked (with a
    soft, anti-aliased edge one texel wide). Texels are found by rasterising, in UV space, the
    triangles near each dot, so dots that straddle a UV seam are painted on both sides.
    """
    tex = np.asarray(texture, dtype=np.float64).copy()
    h, w = tex.shape[:2]
    v = np.asarray(template.vertices, dtype=np.float64)
    uv = np.asarray(template.uv, dtype=np.float64)
    tris = template.triangles()
    centres = layout.positions(v, tris)
    normals = layout.normals(v, tris)
    tc = v[tris].mean(axis=1)
    reach = np.linalg.norm(v[tris] - tc[:, None], axis=2).max(axis=1)   # (k,) circumradius bound
    # texture density of every triangle (mm per texel); a dot is only painted on triangles of
    # similar density that are not in a cavity (the mouth bag's UVs are elsewhere)
    puv_all = uv[tris] * [w, h]
    e1, e2 = puv_all[:, 1] - puv_all[:, 0], puv_all[:, 2] - puv_all[:, 0]
    a_uv = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    a_3d = np.linalg.norm(np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]]),
                          axis=1)
    density = np.sqrt(a_3d / np.maximum(a_uv, 1e-12))
    bad = np.zeros(len(v), dtype=bool)
    for nm in ("cavities", "inner_mouth", "nostrils", "eye_surface"):
        bad[_region(template, nm)] = True
    paintable = ~bad[tris].any(axis=1) & (a_uv > 1e-9)
    alpha = np.zeros((h, w))
    ink_arr = np.asarray(ink, dtype=np.float64)
    for k in range(layout.n_dots):
        r = layout.radius_mm[k]
        own = density[layout.triangles[k]]
        near = np.nonzero((np.linalg.norm(tc - centres[k], axis=1) < r + reach + 0.5) & paintable
                          & (density < 3.0 * own) & (density > own / 3.0))[0]
        for t in near:
            tri = tris[t]
            puv = uv[tri] * [w, h]
            if uv_origin == "bottom":
                puv[:, 1] = h - puv[:, 1]
            x0, y0 = np.floor(puv.min(0) - 0.5).astype(int)
            x1, y1 = np.ceil(puv.max(0) - 0.5).astype(int)
            x0, y0 = max(x0, 0), max(y0, 0)
            x1, y1 = min(x1, w - 1), min(y1, h - 1)
            if x1 < x0 or y1 < y0:
                continue
            yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
            px, py = xx.ravel() + 0.5, yy.ravel() + 0.5
            (ax, ay), (bx, by), (cx_, cy_) = puv
            det = (by - cy_) * (ax - cx_) + (cx_ - bx) * (ay - cy_)
            if abs(det) < 1e-12:
                continue
            l0 = ((by - cy_) * (px - cx_) + (cx_ - bx) * (py - cy_)) / det
            l1 = ((cy_ - ay) * (px - cx_) + (ax - cx_) * (py - cy_)) / det
            l2 = 1 - l0 - l1
            tol = -0.02
            inside = (l0 >= tol) & (l1 >= tol) & (l2 >= tol)
            if not inside.any():
                continue
            p3 = (l0[inside, None] * v[tri[0]] + l1[inside, None] * v[tri[1]]
                  + l2[inside, None] * v[tri[2]])
            rel = p3 - centres[k]
            d = np.linalg.norm(rel - (rel @ normals[k])[:, None] * normals[k], axis=1)
            far = np.abs(rel @ normals[k]) > r   # the other side of a thin fold (lips)
            mm_per_texel = np.sqrt(max(np.linalg.norm(np.cross(v[tri[1]] - v[tri[0]],
                                                               v[tri[2]] - v[tri[0]])), 1e-12)
                                   / max(abs(det), 1e-12))
            cov = np.clip((r - d) / max(mm_per_texel, 1e-6) + 0.5, 0.0, 1.0)
            cov[far] = 0.0
            yi, xi = yy.ravel()[inside], xx.ravel()[inside]
            alpha[yi, xi] = np.maximum(alpha[yi, xi], cov)
    a = (opacity * alpha)[..., None]
    tex = tex * (1.0 - a) + ink_arr * a
    return np.clip(np.rint(tex), 0, 255).astype(np.uint8)
