"""Cylindrical scans: a range image and a colour texture on a regular (angle x height) grid.

This is the form a cylindrical laser scanner delivers (the paper's input to the Remeshing tool),
and the form any textured mesh is resampled into (:func:`mesh_to_cylindrical_scan`).

Geometry (head frame, millimetres): the scanner's axis is vertical (parallel to y) through
``(axis_x, axis_z)``. A sample at column j and row i is the point

    angle  = angle0 + j * angle_step          (rad, 0 = straight ahead (+z), +pi/2 = person's left, +x)
    y      = height0 - i * height_step        (row 0 is the top of the image)
    x      = axis_x + radius[i, j] * sin(angle)
    z      = axis_z + radius[i, j] * cos(angle)

``radius`` is NaN where the scanner got no data (dropouts). ``texture[i, j]`` is the colour seen at
that sample. A scan covering the full circle has ``n_angles * angle_step == 2 pi`` and wraps.

:func:`simulate_scanner` adds what a real scanner does to a clean resampled mesh: range noise,
laser-stripe jitter, dropouts at grazing incidence, on dark surfaces and in cavities (nostrils,
inner mouth, eye corners, where the data is unreliable), and rare spikes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass
class CylindricalScan:
    """A range image with aligned colour on a regular angle x height grid (see module docstring).

    Attributes:
        radius: (H, W) float32 distance from the axis in mm, NaN = no data.
        texture: (H, W, 3) uint8 colour of each sample.
        angle0, angle_step: rad; column j lies at ``angle0 + j * angle_step``.
        height0, height_step: mm; row i lies at ``y = height0 - i * height_step``.
        axis_x, axis_z: mm, where the vertical scanner axis crosses the y = 0 plane.
        meta: JSON-able dict (source, scanner pose, noise settings, ...).
        cavity: optional (H, W) bool, samples that hit a cavity of the source mesh (only known
            for simulated scans; not stored in scan files).
        incidence: optional (H, W) float32, |cos| of the angle between the surface normal and the
            scanner ray (simulated scans only; not stored).
    """

    radius: np.ndarray
    texture: np.ndarray
    angle0: float
    angle_step: float
    height0: float
    height_step: float
    axis_x: float = 0.0
    axis_z: float = 0.0
    meta: dict = field(default_factory=dict)
    cavity: np.ndarray | None = None
    incidence: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.radius = np.asarray(self.radius, dtype=np.float32)
        self.texture = np.asarray(self.texture, dtype=np.uint8)
        if self.radius.ndim != 2:
            raise ValueError(f"radius must be (H, W), got {self.radius.shape}")
        if self.texture.shape != self.radius.shape + (3,):
            raise ValueError(f"texture must be {self.radius.shape + (3,)}, got {self.texture.shape}")
        if not (self.angle_step > 0 and self.height_step > 0):
            raise ValueError("angle_step and height_step must be positive")

    # ------------------------------------------------------------------ grid
    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) = (number of heights, number of angles)."""
        return self.radius.shape  # type: ignore[return-value]

    @property
    def angles(self) -> np.ndarray:
        """(W,) rad."""
        return self.angle0 + self.angle_step * np.arange(self.shape[1])

    @property
    def heights(self) -> np.ndarray:
        """(H,) mm, decreasing (row 0 at the top)."""
        return self.height0 - self.height_step * np.arange(self.shape[0])

    @property
    def full_circle(self) -> bool:
        """True when the columns cover 360 degrees (the grid wraps around)."""
        return abs(self.shape[1] * self.angle_step - TWO_PI) < 1e-6

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, samples with range data."""
        return np.isfinite(self.radius)

    def coverage(self) -> float:
        """Share of grid samples with range data."""
        return float(self.valid.mean())

    # ------------------------------------------------------------------ geometry
    def points(self) -> np.ndarray:
        """(H, W, 3) float64 head-frame points, NaN where there is no data."""
        a = self.angles[None, :]
        r = self.radius.astype(np.float64)
        x = self.axis_x + r * np.sin(a)
        z = self.axis_z + r * np.cos(a)
        y = np.broadcast_to(self.heights[:, None], r.shape)
        return np.stack([x, np.where(np.isfinite(r), y, np.nan), z], axis=-1)

    def cylindrical_coords(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) head-frame points -> (n, 3) (angle rad in (-pi, pi], y mm, radius mm)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        dx, dz = p[:, 0] - self.axis_x, p[:, 2] - self.axis_z
        return np.column_stack([np.arctan2(dx, dz), p[:, 1], np.hypot(dx, dz)])

    def radius_at(self, angles: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """Bilinear range lookup at (n,) angles (rad) and (n,) heights (mm) -> (n,) radius in mm.

        NaN where any of the four neighbouring samples is missing or the point is off the grid.
        """
        a = np.asarray(angles, dtype=np.float64).ravel()
        h = np.asarray(heights, dtype=np.float64).ravel()
        H, W = self.shape
        fj = (a - self.angle0) / self.angle_step
        if self.full_circle:
            fj = np.mod(fj, W)
        fi = (self.height0 - h) / self.height_step
        j0 = np.floor(fj).astype(np.int64)
        i0 = np.floor(fi).astype(np.int64)
        # a query exactly on the last row (or column) uses the cell before it
        last_i = (i0 == H - 1) & (np.abs(fi - i0) < 1e-9)
        i0 = np.where(last_i, H - 2, i0)
        if not self.full_circle:
            last_j = (j0 == W - 1) & (np.abs(fj - j0) < 1e-9)
            j0 = np.where(last_j, W - 2, j0)
        tj, ti = fj - j0, fi - i0
        j1 = j0 + 1
        if self.full_circle:
            j1 = np.mod(j1, W)
        ok = (i0 >= 0) & (i0 + 1 < H) & (j0 >= 0) & (j1 < W) & (j0 < W)
        i0c, j0c, j1c = np.clip(i0, 0, H - 2), np.clip(j0, 0, W - 1), np.clip(j1, 0, W - 1)
        r = self.radius.astype(np.float64)
        val = ((1 - ti) * ((1 - tj) * r[i0c, j0c] + tj * r[i0c, j1c])
               + ti * ((1 - tj) * r[i0c + 1, j0c] + tj * r[i0c + 1, j1c]))
        return np.where(ok, val, np.nan)

    def to_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A quad mesh of the valid samples: (vertices (v, 3), faces (f, 4) int64, uv (v, 2)).

        A quad is made wherever all four samples of a grid cell have data; uv indexes ``texture``
        with v = 0 at the bottom row (OpenGL convention).
        """
        H, W = self.shape
        valid = self.valid
        idx = -np.ones((H, W), dtype=np.int64)
        idx[valid] = np.arange(int(valid.sum()))
        verts = self.points()[valid]
        ii, jj = np.nonzero(valid)
        uv = np.column_stack([(jj + 0.5) / W, 1.0 - (ii + 0.5) / H])
        cols = np.arange(W)
        nxt = np.mod(cols + 1, W) if self.full_circle else cols + 1
        jmax = W if self.full_circle else W - 1
        a = idx[:-1, :jmax]
        b = idx[:-1, nxt[:jmax]]
        c = idx[1:, nxt[:jmax]]
        d = idx[1:, :jmax]
        quads = np.stack([a, d, c, b], axis=-1).reshape(-1, 4)
        quads = quads[np.all(quads >= 0, axis=1)]
        return verts, quads, uv


# --------------------------------------------------------------------------------------- sampling
def _triangulate_with_corners(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`_triangulate` but also returns (k, 2) (face index, first corner slot) pairs
    so per-corner attributes (e.g. face-indexed uv) can follow: corners are (0,1,2) or (0,2,3)."""
    f = np.asarray(faces, dtype=np.int64)
    m = f.shape[0]
    if f.shape[1] == 3:
        return f, np.column_stack([np.arange(m), np.zeros(m, dtype=np.int64)])
    # a triangle repeats its last index, or (OBJ-derived arrays such as ICT) marks it with -1
    quad = np.nonzero((f[:, 3] != f[:, 2]) & (f[:, 3] >= 0))[0]
    tris = np.concatenate([f[:, [0, 1, 2]], f[quad][:, [0, 2, 3]]])
    src = np.concatenate([np.column_stack([np.arange(m), np.zeros(m, dtype=np.int64)]),
                          np.column_stack([quad, np.ones(len(quad), dtype=np.int64)])])
    return tris, src


@dataclass
class ScanGrid:
    """Where the scanner samples: ``n_angles`` columns from ``angle0`` (full circle by default),
    rows every ``height_step`` mm from ``top`` down to ``bottom`` (None: the mesh's extent)."""

    n_angles: int = 512
    angle0: float = -np.pi
    angle_span: float = TWO_PI
    height_step: float = 1.0
    top: float | None = None
    bottom: float | None = None

    @property
    def angle_step(self) -> float:
        return self.angle_span / self.n_angles


def _sample_bilinear(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(h, w, c) image sampled at float (n,) rows / cols (clamped) -> (n, c) float64."""
    h, w = img.shape[:2]
    r = np.clip(rows, 0, h - 1)
    c = np.clip(cols, 0, w - 1)
    r0 = np.minimum(np.floor(r).astype(np.int64), h - 2 if h > 1 else 0)
    c0 = np.minimum(np.floor(c).astype(np.int64), w - 2 if w > 1 else 0)
    r1 = np.minimum(r0 + 1, h - 1)
    c1 = np.minimum(c0 + 1, w - 1)
    tr = (r - r0)[:, None]
    tc = (c - c0)[:, None]
    im = img.astype(np.float64)
    return ((1 - tr) * ((1 - tc) * im[r0, c0] + tc * im[r0, c1])
            + tr * ((1 - tc) * im[r1, c0] + tc * im[r1, c1]))


@dataclass
class _Hits:
    radius: np.ndarray      # (H, W) float64, -inf where no hit
    tri: np.ndarray         # (H, W) int64 triangle index, -1 where no hit
    bary: np.ndarray        # (H, W, 3) float64
    incidence: np.ndarray   # (H, W) float64 |cos| between triangle normal and ray


def _rasterize_cylindrical(vertices: np.ndarray, tris: np.ndarray, grid: ScanGrid, H: int,
                           height0: float, axis_x: float, axis_z: float,
                           chunk: int = 2_000_000) -> _Hits:
    """Cast one horizontal ray outwards from the axis per grid sample; keep the outermost hit."""
    v = np.asarray(vertices, dtype=np.float64)
    W = grid.n_angles
    da, dh = grid.angle_step, grid.height_step
    full = abs(grid.angle_span - TWO_PI) < 1e-9
    dx, dz = v[:, 0] - axis_x, v[:, 2] - axis_z
    theta = np.arctan2(dx, dz)
    # no point of a triangle is farther from the axis than its farthest corner (the distance is
    # convex): this bounds the ray-plane hit of a nearly edge-on triangle, which lies far
    # outside the triangle (metres away) when the ray grazes its plane
    r_max = np.hypot(dx, dz)[tris].max(axis=1)
    th = theta[tris]                                     # (k, 3)
    hy = v[tris, 1]                                      # (k, 3)
    span = th.max(1) - th.min(1)
    wrap = span > np.pi
    th = np.where(wrap[:, None] & (th < 0), th + TWO_PI, th)
    span = th.max(1) - th.min(1)
    keep = span < np.pi / 2                              # triangles around the axis are unseen
    p0, p1, p2 = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    nlen = np.linalg.norm(normal, axis=1)
    keep &= nlen > 1e-12
    tid = np.nonzero(keep)[0]
    # candidate cells per triangle (bounding box in grid index space)
    rel = th[tid] - grid.angle0
    j_lo = np.ceil(rel.min(1) / da - 1e-9).astype(np.int64)
    j_hi = np.floor(rel.max(1) / da + 1e-9).astype(np.int64)
    i_lo = np.ceil((height0 - hy[tid].max(1)) / dh - 1e-9).astype(np.int64)
    i_hi = np.floor((height0 - hy[tid].min(1)) / dh + 1e-9).astype(np.int64)
    i_lo, i_hi = np.maximum(i_lo, 0), np.minimum(i_hi, H - 1)
    nj = np.maximum(j_hi - j_lo + 1, 0)
    ni = np.maximum(i_hi - i_lo + 1, 0)
    counts = nj * ni
    best_r = np.full(H * W, -np.inf)
    best_t = np.full(H * W, -1, dtype=np.int64)
    best_b = np.zeros((H * W, 3))
    best_c = np.zeros(H * W)
    # process triangles in groups so the candidate arrays stay bounded
    csum = np.cumsum(counts)
    start = 0
    while start < len(tid):
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + chunk, side="right"))
        stop = max(stop, start + 1)
        sel = np.arange(start, min(stop, len(tid)))
        cnt = counts[sel]
        tot = int(cnt.sum())
        start = sel[-1] + 1
        if tot == 0:
            continue
        owner = np.repeat(sel, cnt)
        local = np.arange(tot) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        jj = j_lo[owner] + local % nj[owner]
        ii = i_lo[owner] + local // nj[owner]
        t = tid[owner]
        a = grid.angle0 + jj * da
        y = height0 - ii * dh
        # inside test with barycentrics in (angle, height) space
        ta, tb, tc = th[t, 0], th[t, 1], th[t, 2]
        ya, yb, yc = hy[t, 0], hy[t, 1], hy[t, 2]
        det = (yb - yc) * (ta - tc) + (tc - tb) * (ya - yc)
        okd = np.abs(det) > 1e-14
        det = np.where(okd, det, 1.0)
        w0 = ((yb - yc) * (a - tc) + (tc - tb) * (y - yc)) / det
        w1 = ((yc - ya) * (a - tc) + (ta - tc) * (y - yc)) / det
        w2 = 1.0 - w0 - w1
        eps = -1e-9
        inside = okd & (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
        if full:
            jj = np.mod(jj, W)
        else:
            inside &= (jj >= 0) & (jj < W)
        if not np.any(inside):
            continue
        jj, ii, t, a, y = jj[inside], ii[inside], t[inside], a[inside], y[inside]
        bw = np.column_stack([w0[inside], w1[inside], w2[inside]])
        # exact intersection of the horizontal ray with the triangle's plane
        d = np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
        o = np.column_stack([np.full_like(a, axis_x), y, np.full_like(a, axis_z)])
        n = normal[t] / nlen[t][:, None]
        nd = np.einsum("ij,ij->i", n, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.einsum("ij,ij->i", n, p0[t] - o) / nd
        good = np.isfinite(r) & (r > 0) & (np.abs(nd) > 1e-6)
        r = np.minimum(r, r_max[t])
        if not np.any(good):
            continue
        cell = (ii * W + jj)[good]
        r, t, bw, nd = r[good], t[good], bw[good], np.abs(nd[good])
        order = np.lexsort((r, cell))
        cell, r, t, bw, nd = cell[order], r[order], t[order], bw[order], nd[order]
        last = np.r_[cell[1:] != cell[:-1], True]
        cell, r, t, bw, nd = cell[last], r[last], t[last], bw[last], nd[last]
        better = r > best_r[cell]
        cell = cell[better]
        best_r[cell] = r[better]
        best_t[cell] = t[better]
        best_b[cell] = bw[better]
        best_c[cell] = nd[better]
    return _Hits(best_r.reshape(H, W), best_t.reshape(H, W), best_b.reshape(H, W, 3),
                 best_c.reshape(H, W))


def mesh_to_cylindrical_scan(
    vertices: np.ndarray,
    faces: np.ndarray,
    uv: np.ndarray | None = None,
    texture: np.ndarray | None = None,
    *,
    face_uv: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
    extra: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]] = (),
    grid: ScanGrid | None = None,
    axis_xz: tuple[float, float] | None = None,
    cavity_vertices: np.ndarray | None = None,
    uv_origin: str = "bottom",
    source: str = "",
) -> CylindricalScan:
    """Resample a textured mesh into a cylindrical scan (the outermost surface along each ray).

    Args:
        vertices: (n, 3) mm, head frame (y up).
        faces: (m, 3) triangles or (m, 4) quads (a triangle may repeat its last index).
        uv: (n, 2) per-vertex texture coordinates, or (q, 2) indexed by ``face_uv``.
        texture: (h, w, 3) uint8 image that ``uv`` points into.
        face_uv: optional (m, 3|4) indices into ``uv`` per face corner (OBJ-style, e.g. ICT).
        vertex_colors: (n, 3) uint8/float 0..255 colours, used when there is no texture.
        extra: more surfaces seen by the scanner, each ``(vertices, faces, vertex_colors)``
            (eyeballs, eyelashes, teeth ...).
        grid: sampling grid; default 512 angles over 360 degrees, 1 mm rows over the mesh height.
        axis_xz: where the vertical scanner axis lies; default the centre of the mesh's x/z extent.
        cavity_vertices: optional indices of vertices in cavities; samples on triangles touching
            them are flagged in ``scan.cavity`` (for :func:`simulate_scanner`).
        uv_origin: "bottom" (OBJ/OpenGL: v = 0 is the last image row) or "top".
        source: text recorded in ``scan.meta["source"]``.

    Returns:
        A :class:`CylindricalScan` without noise (radius NaN only where no surface was hit).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"vertices must be (n, 3), got {v.shape}")
    grid = grid or ScanGrid()
    surfaces = [(v, np.asarray(faces))] + [(np.asarray(e[0], dtype=np.float64), np.asarray(e[1]))
                                           for e in extra]
    allv = np.concatenate([s[0] for s in surfaces])
    if axis_xz is None:
        axis_xz = (float((allv[:, 0].min() + allv[:, 0].max()) / 2),
                   float((allv[:, 2].min() + allv[:, 2].max()) / 2))
    top = grid.top if grid.top is not None else float(np.floor(allv[:, 1].max()))
    bottom = grid.bottom if grid.bottom is not None else float(np.ceil(allv[:, 1].min()))
    H = int(np.floor((top - bottom) / grid.height_step)) + 1
    W = grid.n_angles
    radius = np.full((H, W), -np.inf)
    color = np.zeros((H, W, 3))
    cavity = np.zeros((H, W), dtype=bool)
    incidence = np.zeros((H, W))
    for k, (sv, sf) in enumerate(surfaces):
        tris, src = _triangulate_with_corners(sf)
        if len(tris) and (tris.min() < 0 or tris.max() >= len(sv)):
            raise ValueError(f"surface {k}: face indices out of range 0..{len(sv) - 1}")
        hits = _rasterize_cylindrical(sv, tris, grid, H, top, *axis_xz)
        win = hits.radius > radius
        if not np.any(win):
            continue
        t = hits.tri[win]
        b = hits.bary[win]
        if k == 0 and texture is not None and uv is not None:
            uvs = np.asarray(uv, dtype=np.float64)
            if face_uv is not None:
                fu = np.asarray(face_uv, dtype=np.int64)
                corner = np.where(src[:, 1:2] == 0, np.array([[0, 1, 2]]), np.array([[0, 2, 3]]))
                tri_uv = uvs[fu[src[:, 0][:, None], corner]]           # (k, 3, 2)
            else:
                tri_uv = uvs[tris]
            uvp = np.einsum("ij,ijk->ik", b, tri_uv[t])
            th, tw = texture.shape[:2]
            vrow = (1.0 - uvp[:, 1]) if uv_origin == "bottom" else uvp[:, 1]
            col = _sample_bilinear(np.asarray(texture), vrow * th - 0.5, uvp[:, 0] * tw - 0.5)
        else:
            vc = vertex_colors if k == 0 else extra[k - 1][2]
            if vc is None:
                vc = np.full((len(sv), 3), 180.0)
            vc = np.asarray(vc, dtype=np.float64).reshape(len(sv), -1)[:, :3]
            col = np.einsum("ij,ijk->ik", b, vc[tris[t]])
        radius[win] = hits.radius[win]
        color[win] = col
        incidence[win] = hits.incidence[win]
        if k == 0 and cavity_vertices is not None:
            flag = np.zeros(len(sv), dtype=bool)
            flag[np.asarray(cavity_vertices, dtype=np.int64)] = True
            cavity[win] = flag[tris[t]].any(axis=1)
        else:
            cavity[win] = False
    hit = np.isfinite(radius)
    r32 = np.where(hit, radius, np.nan).astype(np.float32)
    meta = {"source": source, "units": "mm",
            "axes": "x: person's left, y: up, z: forward; scanner axis vertical"}
    return CylindricalScan(
        radius=r32, texture=np.clip(np.rint(color), 0, 255).astype(np.uint8),
        angle0=float(grid.angle0), angle_step=float(grid.angle_step), height0=float(top),
        height_step=float(grid.height_step), axis_x=float(axis_xz[0]), axis_z=float(axis_xz[1]),
        meta=meta, cavity=cavity, incidence=incidence.astype(np.float32))


# --------------------------------------------------------------------------------------- defects
@dataclass
class ScannerDefects:
    """How a (laser, cylindrical) scanner spoils the ideal range image.

    noise_mm: Gaussian range noise per sample; stripe_mm: per-column offset (one laser stripe per
    angle); grazing_cos: samples seen at |cos(incidence)| below this are lost; cavity_dropout:
    probability of losing a cavity sample (the rest get ``cavity_noise_mm`` of noise); dark_luma:
    samples darker than this (0..255 luminance) are lost with probability ``dark_dropout``;
    random_dropout and spike_rate: share of isolated lost samples and of outliers of
    +-``spike_mm``; color_noise: Gaussian noise on the texture (0..255).
    """

    noise_mm: float = 0.2
    stripe_mm: float = 0.08
    grazing_cos: float = 0.22
    cavity_dropout: float = 0.85
    cavity_noise_mm: float = 2.0
    dark_luma: float = 45.0
    dark_dropout: float = 0.6
    random_dropout: float = 0.002
    spike_rate: float = 0.0005
    spike_mm: float = 6.0
    color_noise: float = 2.0


def simulate_scanner(scan: CylindricalScan, defects: ScannerDefects | None = None, *,
                     seed: int = 0) -> CylindricalScan:
    """Apply :class:`ScannerDefects` to a clean scan (from :func:`mesh_to_cylindrical_scan`).

    Deterministic for a given seed. The input is not modified. Needs ``scan.incidence`` for the
    grazing-angle dropouts and ``scan.cavity`` for the cavity dropouts (skipped if absent).
    """
    d = defects or ScannerDefects()
    rng = np.random.default_rng(seed)
    H, W = scan.shape
    r = scan.radius.astype(np.float64).copy()
    hit = np.isfinite(r)
    r += rng.normal(0.0, d.noise_mm, size=r.shape)
    r += rng.normal(0.0, d.stripe_mm, size=(1, W))
    lost = np.zeros((H, W), dtype=bool)
    if scan.incidence is not None:
        lost |= hit & (scan.incidence < d.grazing_cos)
    if scan.cavity is not None and np.any(scan.cavity):
        cav = scan.cavity.copy()
        # grow the cavity mask by one sample: the scanner's shadow reaches the rim
        grown = cav.copy()
        grown[1:] |= cav[:-1]
        grown[:-1] |= cav[1:]
        grown[:, 1:] |= cav[:, :-1]
        grown[:, :-1] |= cav[:, 1:]
        grown &= hit
        drop = grown & (rng.random((H, W)) < d.cavity_dropout)
        lost |= drop
        r += np.where(grown & ~drop, rng.normal(0.0, d.cavity_noise_mm, size=r.shape), 0.0)
    luma = scan.texture.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    lost |= hit & (luma < d.dark_luma) & (rng.random((H, W)) < d.dark_dropout)
    lost |= rng.random((H, W)) < d.random_dropout
    spikes = hit & ~lost & (rng.random((H, W)) < d.spike_rate)
    r += np.where(spikes, rng.choice([-1.0, 1.0], size=r.shape) * d.spike_mm, 0.0)
    r[lost | ~hit] = np.nan
    tex = scan.texture.astype(np.float64) + rng.normal(0.0, d.color_noise, size=scan.texture.shape)
    tex[~hit] = 0.0
    meta = dict(scan.meta)
    meta["defects"] = {k: float(v) for k, v in vars(d).items()}
    meta["defects_seed"] = int(seed)
    return replace(scan, radius=r.astype(np.float32),
                   texture=np.clip(np.rint(tex), 0, 255).astype(np.uint8), meta=meta)


# --------------------------------------------------------------------------------------- a person
def eyeball_colors(verts: np.ndarray, iris_rgb=(92, 64, 40)) -> np.ndarray:
    """(n, 3) colours for an eyeball mesh: dark pupil and iris at the front pole, white sclera."""
    c = verts.mean(axis=0)
    rad = np.linalg.norm(verts - c, axis=1).mean()
    front = np.array([0.0, 0.0, 1.0])
    cosang = ((verts - c) @ front) / np.maximum(np.linalg.norm(verts - c, axis=1), 1e-9)
    ang = np.arccos(np.clip(cosang, -1, 1))
    arc = ang * rad                      # distance along the eyeball surface from the front pole
    col = np.empty((len(verts), 3))
    col[:] = (232, 226, 220)
    col[arc < 6.0] = iris_rgb
    col[arc < 2.2] = (18, 14, 12)
    return col


def rigid_jitter(seed: int, yaw_deg: float = 4.0, pitch_deg: float = 3.0, roll_deg: float = 2.0,
                 shift_mm: tuple[float, float, float] = (4.0, 6.0, 4.0)) -> np.ndarray:
    """(4, 4) a small random head pose (uniform within +-the given bounds), deterministic."""
    rng = np.random.default_rng(seed)
    y, p, r = np.radians(rng.uniform(-1, 1, 3) * [yaw_deg, pitch_deg, roll_deg])
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = ry @ rx @ rz
    m[:3, 3] = rng.uniform(-1, 1, 3) * np.asarray(shift_mm)
    return m


def simulate_neutral_scan(template, shape: np.ndarray | None = None,
                          texture: np.ndarray | None = None, *, seed: int = 0,
                          grid: ScanGrid | None = None, defects: ScannerDefects | None = None,
                          pose_jitter: bool = True, uv_origin: str = "bottom",
                          source: str = "") -> CylindricalScan:
    """A cylindrical scan of a person with the template's topology, as a scanner would take it.

    Args:
        template: an ``app.model.head.template.Template`` (its faces, uv, parts, regions).
        shape: (n, 3) the person's neutral skin (default: the template's own vertices).
        texture: (h, w, 3) uint8 the person's texture on the template uv (default: the template's).
        seed: drives the sitting pose and the scanner noise.
        pose_jitter: the person sits slightly off-axis and turned (a few degrees, a few mm);
            the transform is kept in ``meta["head_to_scanner"]`` (4x4, maps head frame to scan frame).

    The eyeballs, eyelashes and the other parts are scanned with plain colours (eyeballs get a
    pupil and iris) so the Remesh stage can find the pupils in the texture.
    """
    skin = np.asarray(template.vertices if shape is None else shape, dtype=np.float64)
    tex = template.texture if texture is None else texture
    pose = rigid_jitter(seed) if pose_jitter else np.eye(4)
    # parts follow the person's skin: take them from the template posed with this skin
    posed = template.posed(0.0, skin=skin) if hasattr(template, "posed") else {"skin": skin}
    skin_p = posed.get("skin", skin)

    def tf(p: np.ndarray) -> np.ndarray:
        return p @ pose[:3, :3].T + pose[:3, 3]

    extra = []
    for name, part in getattr(template, "parts", {}).items():
        pv = np.asarray(posed.get(name, part.vertices), dtype=np.float64)
        if name.startswith("eyeball"):
            # pupil and iris painted at the front pole too: they show through where a
            # separate iris part lies behind the (opaque here) cornea, as in the ICT model
            colors = eyeball_colors(pv)
        else:
            colors = np.tile(np.asarray(part.color, dtype=np.float64) * 255.0, (len(pv), 1))
        extra.append((tf(pv), part.faces, colors))
    cav = template.regions.get("cavities") if hasattr(template, "regions") else None
    centre = skin_p.mean(axis=0)
    clean = mesh_to_cylindrical_scan(
        tf(skin_p), template.faces, template.uv, tex, extra=extra, grid=grid,
        axis_xz=(float(centre[0]), float(centre[2])), cavity_vertices=cav, uv_origin=uv_origin,
        vertex_colors=None if tex is not None else np.full((len(skin_p), 3), 200.0),
        source=source or f"simulated cylindrical scan of {getattr(template, 'name', 'template')}")
    scan = simulate_scanner(clean, defects, seed=seed + 7919)
    scan.meta["head_to_scanner"] = pose.round(12).tolist()
    scan.meta["seed"] = int(seed)
    return scan
