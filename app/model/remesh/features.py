"""Facial features found on a cylindrical scan, each with a confidence (SPEC step 2a).

Everything works on the scan's (height x angle) grid, the form a cylindrical scanner delivers:

- the **nose tip** (FP 9.3) is the region of highest Gaussian curvature among the samples that
  stand out of the head (radius above a heavily smoothed radius) and face the scanner;
- the **pupils** (FP 3.5 / 3.6) are the darkest compact blobs of the texture in windows above the
  nose, with a geometric fall-back (the cornea is the most protruding point of the eye socket);
- the **mouth corners** (FP 8.3 / 8.4) are the ends of the red lip region of the texture below
  the nose, with a geometric fall-back (the ends of the mouth crease, a line of negative mean
  curvature);
- the **subnasale** (9.15), **chin boss** (2.10) and **gnathion** (2.1) come from the midline
  profile; the **eyebrows** (4.3 / 4.4) from the dark band above the pupils (fall-back: the brow
  ridge).

Confidences are in [0, 1]: how clearly the winning candidate stands out (contrast against its
surroundings, margin over the runner-up, left/right agreement). A feature that cannot be found at
all is left out; a feature found on a weak cue gets a low confidence so the tab can flag it.

Units: millimetres and radians; positions are in the scan's frame (x to the person's left, y up,
z forward, the scanner axis vertical).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from app.model.remesh.scan import CylindricalScan

#: What each detected feature is, for people (tab, CLI).
FEATURE_NAMES: dict[str, str] = {
    "9.3": "nose tip", "9.15": "subnasale", "3.5": "left pupil", "3.6": "right pupil",
    "8.3": "left mouth corner", "8.4": "right mouth corner", "2.10": "chin boss",
    "2.1": "gnathion (bottom of the chin)", "4.3": "left eyebrow top", "4.4": "right eyebrow top",
}


@dataclass
class Feature:
    """One detected feature: ``position`` (3,) mm in the scan frame, ``confidence`` in [0, 1],
    ``cue`` what found it ("curvature", "texture", "geometry", "user")."""

    name: str
    position: np.ndarray
    confidence: float
    cue: str

    def to_json(self) -> dict:
        return {"position": [round(float(c), 3) for c in self.position],
                "confidence": round(float(self.confidence), 3), "cue": self.cue}


class ScanSurface:
    """Derived grids of a :class:`CylindricalScan`: hole-filled smoothed radius, 3D points,
    normals, curvatures, luminance and lip redness (all (H, W)), computed once.

    ``mm_per_col`` is the arc length of one column at the face's radius (mm).
    """

    def __init__(self, scan: CylindricalScan, smooth_mm: float = 1.5):
        self.scan = scan
        r = scan.radius.astype(np.float64)
        if not np.any(np.isfinite(r)):
            raise ValueError("the scan has no range data")
        self.wrap = scan.full_circle
        r = remove_spikes(r, self.wrap)
        self.clean_radius = r
        self.valid = np.isfinite(r)
        self.r_face = float(np.nanpercentile(r, 90))
        self.mm_per_col = self.r_face * scan.angle_step
        self.mm_per_row = scan.height_step
        self.radius = self.smoothed(r, smooth_mm)
        pts = self._points(self.radius)
        self.points = pts
        self.normals, self.gauss, self.mean_curv = _curvatures(pts, self.wrap)
        tex = scan.texture.astype(np.float64)
        lum = tex @ np.array([0.299, 0.587, 0.114])
        # colour stays meaningful where the range dropped out (dark pupils lose their range
        # first); only samples that saw nothing at all (black, no range) are unknown
        seen = self.valid | (tex.sum(axis=-1) > 0)
        self.luma = np.where(seen, lum, np.nan)
        s = tex.sum(axis=-1) + 1.0
        self.redness = np.where(seen, (tex[..., 0] - 0.5 * (tex[..., 1] + tex[..., 2])) / s,
                                np.nan)
        self.has_texture = bool(np.nanstd(lum[self.valid]) > 3.0)

    # ---------------------------------------------------------------- helpers
    def sigma_px(self, mm: float) -> tuple[float, float]:
        return (mm / self.mm_per_row, mm / self.mm_per_col)

    def smoothed(self, grid: np.ndarray, mm: float) -> np.ndarray:
        """Normalised-convolution Gaussian smoothing (fills NaN holes) of an (H, W) grid."""
        g = np.asarray(grid, dtype=np.float64)
        ok = np.isfinite(g)
        mode = ("nearest", "wrap" if self.wrap else "nearest")
        num = ndimage.gaussian_filter(np.where(ok, g, 0.0), self.sigma_px(mm), mode=mode)
        den = ndimage.gaussian_filter(ok.astype(np.float64), self.sigma_px(mm), mode=mode)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / den
        return np.where(den > 1e-3, out, np.nan)

    def _points(self, radius: np.ndarray) -> np.ndarray:
        s = self.scan
        a = s.angles[None, :]
        x = s.axis_x + radius * np.sin(a)
        z = s.axis_z + radius * np.cos(a)
        y = np.broadcast_to(s.heights[:, None], radius.shape)
        return np.stack([x, y, z], axis=-1)

    def point(self, i: float, j: float) -> np.ndarray:
        """(3,) mm point at fractional grid position (row i, column j) on the smoothed surface."""
        s = self.scan
        a = s.angle0 + j * s.angle_step
        y = s.height0 - i * s.height_step
        r = _bilinear(self.clean_radius, i, j, self.wrap)
        if not np.isfinite(r):
            ii = int(np.clip(round(i), 0, s.shape[0] - 1))
            jj = int(np.clip(round(j), 0, s.shape[1] - 1))
            r = self.radius[ii, jj]
        return np.array([s.axis_x + r * np.sin(a), y, s.axis_z + r * np.cos(a)])

    def index_of(self, p: np.ndarray) -> tuple[float, float]:
        """Fractional (row, column) of a 3D point's cylindrical projection."""
        s = self.scan
        a, y, _ = s.cylindrical_coords(np.asarray(p).reshape(1, 3))[0]
        j = (a - s.angle0) / s.angle_step
        if self.wrap:
            j = np.mod(j, s.shape[1])
        return (s.height0 - y) / s.height_step, float(j)

    def window(self, i: float, j: float, up_mm: float, down_mm: float, left_mm: float,
               right_mm: float) -> tuple[slice, slice]:
        """Row and column slices around (i, j): ``up_mm`` above ... ``right_mm`` towards +angle."""
        H, W = self.scan.shape
        i0 = int(np.clip(np.floor(i - up_mm / self.mm_per_row), 0, H - 1))
        i1 = int(np.clip(np.ceil(i + down_mm / self.mm_per_row) + 1, 1, H))
        j0 = int(np.clip(np.floor(j - left_mm / self.mm_per_col), 0, W - 1))
        j1 = int(np.clip(np.ceil(j + right_mm / self.mm_per_col) + 1, 1, W))
        return slice(i0, i1), slice(j0, j1)


def remove_spikes(radius: np.ndarray, wrap: bool, tol_mm: float = 2.0) -> np.ndarray:
    """(H, W) range image with isolated outliers (more than ``tol_mm`` from the 3x3 median of
    their neighbourhood, holes filled first) set to NaN."""
    ok = np.isfinite(radius)
    fill = np.where(ok, radius, np.nanmedian(radius))
    med = ndimage.median_filter(fill, size=3, mode="wrap" if wrap else "nearest")
    return np.where(ok & (np.abs(radius - med) > tol_mm), np.nan, radius)


def _bilinear(grid: np.ndarray, i: float, j: float, wrap: bool) -> float:
    """Bilinear value of an (H, W) grid at fractional (i, j); NaN if a neighbour is NaN
    (neighbours with zero weight are ignored)."""
    H, W = grid.shape
    i0, j0 = int(np.floor(i)), int(np.floor(j))
    ti, tj = i - i0, j - j0
    val, wsum = 0.0, 0.0
    for di, wi in ((0, 1 - ti), (1, ti)):
        for dj, wj in ((0, 1 - tj), (1, tj)):
            w = wi * wj
            if w < 1e-9:
                continue
            ii, jj = i0 + di, j0 + dj
            jj = jj % W if wrap else jj
            if not (0 <= ii < H and 0 <= jj < W) or not np.isfinite(grid[ii, jj]):
                return float("nan")
            val += w * grid[ii, jj]
            wsum += w
    return val / wsum if wsum > 0 else float("nan")


def _curvatures(p: np.ndarray, wrap: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outward normals, Gaussian and mean curvature (1/mm, 1/mm; positive mean = convex) of an
    (H, W, 3) parametric surface."""
    if wrap:
        pu = (np.roll(p, -1, axis=1) - np.roll(p, 1, axis=1)) / 2.0
        puu = np.roll(p, -1, axis=1) - 2 * p + np.roll(p, 1, axis=1)
    else:
        pu = np.gradient(p, axis=1)
        puu = np.gradient(pu, axis=1)
    pv = np.gradient(p, axis=0)
    pvv = np.gradient(pv, axis=0)
    puv = np.gradient(pu, axis=0)
    n = np.cross(pv, pu)          # rows go down, columns go towards +x at the front: outward
    nl = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / nl
        E, F, G = (pu * pu).sum(-1), (pu * pv).sum(-1), (pv * pv).sum(-1)
        L, M, N = (puu * n).sum(-1), (puv * n).sum(-1), (pvv * n).sum(-1)
        den = E * G - F * F
        K = (L * N - M * M) / den
        Hc = -(E * N - 2 * F * M + G * L) / (2 * den)
    return n, K, Hc


# --------------------------------------------------------------------------------------- detect
@dataclass
class Detection:
    """All features found on a scan plus what the tab needs to explain them."""

    features: dict[str, Feature] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def positions(self) -> dict[str, np.ndarray]:
        return {k: f.position for k, f in self.features.items()}

    def confidences(self) -> dict[str, float]:
        return {k: f.confidence for k, f in self.features.items()}


def _peak_margin(score: np.ndarray, idx: tuple[int, int], exclude_px: tuple[float, float]) -> float:
    """Ratio runner-up / best of ``score`` outside an ellipse around the best (0 = unrivalled)."""
    H, W = score.shape
    ii, jj = np.mgrid[0:H, 0:W]
    far = ((ii - idx[0]) / exclude_px[0]) ** 2 + ((jj - idx[1]) / exclude_px[1]) ** 2 > 1.0
    best = score[idx]
    if best <= 0 or not np.any(far):
        return 0.0
    other = np.nanmax(np.where(far, score, -np.inf))
    return float(np.clip(other / best, 0.0, 1.0))


def _nose_tip(surf: ScanSurface) -> tuple[tuple[int, int], float]:
    """Grid index of the nose tip and its confidence."""
    r = surf.radius
    protrude = r - surf.smoothed(surf.scan.radius, 25.0)
    K = surf.smoothed(np.where(np.isfinite(surf.gauss), surf.gauss, np.nan), 3.0)
    # the ray and the normal agree at the tip: it faces the scanner
    s = surf.scan
    a = s.angles[None, :]
    ray = np.stack([np.sin(a) * np.ones_like(r), np.zeros_like(r), np.cos(a) * np.ones_like(r)], -1)
    facing = np.clip((surf.normals * ray).sum(-1), 0.0, 1.0)
    score = np.clip(K, 0.0, None) * np.clip(protrude, 0.0, None) * facing ** 2
    score = np.where(surf.valid & np.isfinite(score), score, 0.0)
    # the nose is on the head, not at the top or bottom rim of the scan
    H = r.shape[0]
    rim = max(2, int(15.0 / surf.mm_per_row))
    score[:rim] = 0.0
    score[H - rim:] = 0.0
    # candidates: local maxima; the nose (unlike an ear) has a mirror-symmetric neighbourhood
    size = tuple(max(3, int(round(2 * v))) for v in surf.sigma_px(10.0))
    peaks = (score == ndimage.maximum_filter(score, size=size, mode="nearest")) & (score > 0)
    pi, pj = np.nonzero(peaks)
    if len(pi) == 0:
        return (0, 0), 0.0
    order = np.argsort(score[pi, pj])[::-1][:8]
    cands = []
    for k in order:
        # about the best mirror axis nearby: a peak a column or two off the midline (a nose
        # with pronounced wings peaks beside it) must not count as asymmetric
        asym = _asymmetry(surf, int(pi[k]), symmetry_column(surf, int(pi[k]), float(pj[k]), 4.0))
        pr = float(protrude[pi[k], pj[k]])
        # a nose stands 8..35 mm out of the face, not more (a chin seen from below, a limb)
        plausible = float(np.clip((45.0 - pr) / 10.0, 0.0, 1.0))
        s2 = float(score[pi[k], pj[k]]) * float(np.exp(-asym / 3.0)) * plausible
        cands.append((int(pi[k]), int(pj[k]), s2))

    def chin_of(nose, c) -> bool:
        """Candidate ``c`` lies 40-110 mm below ``nose`` on the same midline (the chin)."""
        return (40.0 <= (c[0] - nose[0]) * surf.mm_per_row <= 110.0
                and abs(c[1] - nose[1]) * surf.mm_per_col <= 20.0)

    top = max(cands, key=lambda c: c[2])
    # a pointed chin can out-score the nose; the nose is the symmetric peak 40-110 mm above it
    # on the same midline (what lies that far above a nose is the brow ridge, not symmetric)
    above = [c for c in cands if c[2] >= 0.25 * top[2] and chin_of(c, top)]
    if above:
        top = max(above, key=lambda c: c[2])
    best, best_s = (top[0], top[1]), top[2]
    # the chin's peaks do not make the nose ambiguous
    others = sorted((c[2] for c in cands if c is not top and not chin_of(top, c)), reverse=True)
    margin = others[0] / best_s if others and best_s > 0 else 0.0
    margin = min(margin, 1.0)
    idx = best
    prom = float(protrude[idx]) if np.isfinite(protrude[idx]) else 0.0
    conf = (1.0 - margin) * float(np.clip(prom / 12.0, 0.0, 1.0)) * float(
        np.clip((45.0 - prom) / 10.0, 0.0, 1.0))
    return (int(idx[0]), int(idx[1])), conf


def _asymmetry(surf: ScanSurface, i: int, j: float, half_mm: float = 30.0) -> float:
    """Mean |r(left) - r(right)| (mm) of the radius mirrored about column ``j`` over a window
    of +-``half_mm`` around row ``i`` (NaN-free samples only; inf when there are too few)."""
    H, W = surf.scan.shape
    rows = np.arange(max(0, int(i - half_mm / surf.mm_per_row)),
                     min(H, int(i + half_mm / surf.mm_per_row) + 1))
    d = np.arange(1, int(half_mm / surf.mm_per_col) + 1)
    jl, jr = j + d, j - d
    if surf.wrap:
        jl, jr = np.mod(jl, W), np.mod(jr, W)
    elif jl.max() > W - 1 or jr.min() < 0:
        return float("inf")
    rl = _interp_cols(surf.radius[rows], jl)
    rr = _interp_cols(surf.radius[rows], jr)
    diff = np.abs(rl - rr)
    ok = np.isfinite(diff)
    if ok.sum() < 10:
        return float("inf")
    return float(np.mean(diff[ok]))


def _interp_cols(grid: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(h, W) grid sampled at fractional (k,) columns (linear, wrapping) -> (h, k)."""
    W = grid.shape[1]
    c0 = np.floor(cols).astype(np.int64)
    t = cols - c0
    return (1 - t) * grid[:, np.mod(c0, W)] + t * grid[:, np.mod(c0 + 1, W)]


def symmetry_column(surf: ScanSurface, i: int, j: float, search_mm: float = 6.0) -> float:
    """The column (fractional) about which the face around (i, j) is most mirror-symmetric."""
    steps = np.linspace(-search_mm, search_mm, 25) / surf.mm_per_col
    vals = [_asymmetry(surf, i, j + s, 35.0) for s in steps]
    k = int(np.argmin(vals))
    return float(j + steps[k])


def _midline_profile(surf: ScanSurface, i0: int, j_mid: float, top_mm: float, bottom_mm: float):
    """Rows, heights (mm) and radii (mm) along the midline column from ``top_mm`` above row i0
    to ``bottom_mm`` below it (the column averaged over +-1.5 mm)."""
    H, W = surf.scan.shape
    rows = np.arange(max(0, int(i0 - top_mm / surf.mm_per_row)),
                     min(H, int(i0 + bottom_mm / surf.mm_per_row) + 1))
    half = max(1, int(round(1.5 / surf.mm_per_col)))
    cols = np.arange(int(round(j_mid)) - half, int(round(j_mid)) + half + 1)
    cols = np.mod(cols, W) if surf.wrap else np.clip(cols, 0, W - 1)
    block = surf.radius[np.ix_(rows, cols)]
    cnt = np.isfinite(block).sum(axis=1)
    rr = np.where(cnt > 0, np.nansum(block, axis=1) / np.maximum(cnt, 1), np.nan)
    return rows, surf.scan.heights[rows], rr


def detect_features(scan: CylindricalScan, surf: ScanSurface | None = None) -> Detection:
    """Find the features of :data:`FEATURE_NAMES` on ``scan`` (see the module docstring).

    Raises ``ValueError`` when the scan has no range data or no face region (no nose found).
    """
    surf = surf or ScanSurface(scan)
    det = Detection()
    (ni, nj), nconf = _nose_tip(surf)
    if nconf < 0.05:
        raise ValueError("no face found on the scan (no protruding, curved nose region)")
    # the tip itself: the most protruding sample within 5 mm of the curvature peak
    rs, cs = surf.window(ni, nj, 5.0, 5.0, 5.0, 5.0)
    loc = surf.radius[rs, cs]
    if np.isfinite(loc).any():
        k = np.unravel_index(int(np.nanargmax(loc)), loc.shape)
        ni, nj = rs.start + int(k[0]), cs.start + int(k[1])
    nose = surf.point(ni, nj)
    det.features["9.3"] = Feature("9.3", nose, nconf, "curvature")
    mmr = surf.mm_per_row
    # a finer midline: the nose's column, refined by the symmetric centre of the nose ridge
    j_mid = symmetry_column(surf, ni + int(20.0 / mmr), float(nj))
    rows, ys, rr = _midline_profile(surf, ni, j_mid, 10.0, 110.0)
    below = ys <= nose[1]

    def prof_point(k: int) -> np.ndarray:
        """The profile's k-th sample as a 3D point (its radius averaged over the midline)."""
        a = scan.angle0 + j_mid * scan.angle_step
        r = rr[k] if np.isfinite(rr[k]) else surf.point(float(rows[k]), j_mid)[2]
        return np.array([scan.axis_x + r * np.sin(a), ys[k], scan.axis_z + r * np.cos(a)])

    # subnasale: where the columella meets the upper lip, the sharpest concave bend of the
    # profile (largest d2r/dy2) 5..28 mm below the tip. The underside of the nose is often
    # missing (grazing rays), so it is a weaker cue than the tip.
    sel = np.nonzero(below & (nose[1] - ys > 5) & (nose[1] - ys < 28) & np.isfinite(rr))[0]
    if len(sel) > 4:
        sm = ndimage.gaussian_filter1d(np.where(np.isfinite(rr), rr, np.nanmedian(rr)),
                                       0.8 / mmr)
        bend = np.gradient(np.gradient(sm, ys), ys)
        k = sel[np.argmax(bend[sel])]
        depth = float(np.nanmax(rr[sel]) - np.nanmin(rr[sel]))
        gap = float(np.mean(~np.isfinite(rr[(ys < nose[1]) & (ys > ys[k])])))
        conf = float(np.clip(depth / 8.0, 0, 1)) * 0.6 * (1.0 - 0.5 * gap)
        det.features["9.15"] = Feature("9.15", prof_point(k), conf, "geometry")
    sub_y = det.features["9.15"].position[1] if "9.15" in det.features else nose[1] - 15

    # ---- mouth corners
    _mouth(surf, det, ni, nj, sub_y)
    mouth_y = (0.5 * (det.features["8.3"].position[1] + det.features["8.4"].position[1])
               if "8.3" in det.features and "8.4" in det.features else sub_y - 22.0)

    # ---- chin: below the lip-chin groove (the deepest point 6..30 mm below the mouth line),
    # the most protruding point of the profile
    groove_sel = np.nonzero((ys < mouth_y - 6) & (ys > mouth_y - 30) & np.isfinite(rr))[0]
    if len(groove_sel) > 3:
        kg = groove_sel[np.argmin(rr[groove_sel])]
        sel = np.nonzero((ys < ys[kg]) & (ys > ys[kg] - 30) & np.isfinite(rr))[0]
    else:
        sel = np.zeros(0, dtype=np.int64)
    if len(sel) > 3:
        k = sel[np.argmax(rr[sel])]
        groove = float(rr[k] - rr[kg])
        edge = k == sel[-1]               # still rising at the bottom: no chin boss in view
        conf = 0.1 if edge else float(np.clip(0.3 + groove / 5.0, 0, 1))
        det.features["2.10"] = Feature("2.10", prof_point(k), conf, "geometry")
        # gnathion: below the boss, where the profile has turned 45 degrees under
        lower = np.nonzero((ys < ys[k]) & (ys > ys[k] - 30) & np.isfinite(rr))[0]
        if len(lower) > 2 and not edge:
            slope = np.gradient(rr[lower], ys[lower])  # dr/dy: positive once the chin turns under
            turned = np.nonzero(slope > 1.0)[0]
            if len(turned):
                k2 = lower[turned[0]]
                det.features["2.1"] = Feature("2.1", prof_point(k2), 0.7 * conf, "geometry")
        if "2.1" not in det.features:
            det.warnings.append("bottom of the chin not found (the scan may be cut off there)")
    else:
        det.warnings.append("chin not found (the scan may be cut off below the mouth)")

    # ---- pupils and eyebrows
    _eyes(surf, det, ni, nj, nose)
    return det


def _mouth(surf: ScanSurface, det: Detection, ni: int, nj: int, sub_y: float) -> None:
    mmr, mmc = surf.mm_per_row, surf.mm_per_col
    i_sub = (surf.scan.height0 - sub_y) / mmr
    rs, cs = surf.window(i_sub, nj, -3.0, 40.0, 45.0, 45.0)
    red = surf.redness[rs, cs]
    found = False
    if surf.has_texture and np.isfinite(red).mean() > 0.5:
        rv = np.where(np.isfinite(red), red, np.nanmedian(red))
        rv = ndimage.gaussian_filter(rv, (0.7 / mmr, 0.7 / mmc))
        skin = float(np.median(rv))
        top = float(np.percentile(rv, 99.5))
        if top - skin > 0.03:
            mask = rv > skin + 0.3 * (top - skin)
            lab, n = ndimage.label(mask)
            if n:
                # the component nearest the midline, weighted by size
                jc = nj - cs.start
                best, best_s = 0, -1.0
                for k in range(1, n + 1):
                    ii, jj = np.nonzero(lab == k)
                    if len(ii) < 4:
                        continue
                    s = len(ii) / (1.0 + abs(jj.mean() - jc) * mmc / 10.0)
                    if s > best_s:
                        best, best_s = k, s
                if best:
                    ii, jj = np.nonzero(lab == best)
                    width = (jj.max() - jj.min()) * mmc
                    contrast = float(np.clip((top - skin) / 0.12, 0, 1))
                    sym = abs((jj.max() + jj.min()) / 2 - jc) * mmc
                    conf = contrast * float(np.clip(1.0 - sym / 10.0, 0, 1)) * float(
                        np.clip((width - 20.0) / 15.0, 0, 1))
                    if conf > 0.1:
                        hc = surf.smoothed(surf.mean_curv, 1.0)
                        for name, jx, sgn in (("8.3", jj.max(), 1), ("8.4", jj.min(), -1)):
                            i0 = rs.start + float(ii[jj == jx].mean())
                            j0 = cs.start + float(jx)
                            # the corner itself is the pit at the end of the lip seam: the most
                            # concave point just beyond where the lip colour fades
                            pi, pj = _corner_pit(surf, hc, i0, j0, sgn)
                            det.features[name] = Feature(name, surf.point(pi, pj), conf,
                                                         "texture")
                        found = True
    if found:
        return
    # geometric fall-back: the lips stand out of the midline profile; the seam between them is
    # the deepest point between the two lip maxima. Corners from the usual mouth width.
    rows, ys, rr = _midline_profile(surf, int(i_sub), float(nj), -4.0, 40.0)
    ok = np.isfinite(rr)
    if ok.sum() < 8:
        det.warnings.append("mouth not found")
        return
    sm = ndimage.gaussian_filter1d(np.where(ok, rr, np.nanmedian(rr)), 1.0 / mmr)
    mx = np.nonzero((sm[1:-1] >= sm[:-2]) & (sm[1:-1] >= sm[2:]))[0] + 1
    if len(mx) >= 2:
        k = mx[0] + int(np.argmin(sm[mx[0]:mx[1] + 1]))
        conf = 0.2
    else:
        k = int(np.argmin(np.abs(ys - (sub_y - 20.0))))
        conf = 0.05
    half = 25.0 / mmc                    # the usual mouth: about 25 mm to each side
    for name, sgn in (("8.3", 1), ("8.4", -1)):
        det.features[name] = Feature(name, surf.point(float(rows[k]), nj + sgn * half), conf,
                                     "geometry")
    det.warnings.append("mouth corners guessed from the shape only (no lip colour)")


def _corner_pit(surf: ScanSurface, hc: np.ndarray, i0: float, j0: float, sgn: int
                ) -> tuple[float, float]:
    """The most concave sample (lowest mean curvature) within 2.5 mm vertically and from 2 mm
    inwards to 6 mm outwards (``sgn``: +1 towards +angle) of (i0, j0)."""
    mmr, mmc = surf.mm_per_row, surf.mm_per_col
    di = int(2.5 / mmr) + 1
    jin, jout = int(2.0 / mmc) + 1, int(6.0 / mmc) + 1
    rows = np.arange(int(round(i0)) - di, int(round(i0)) + di + 1)
    cols = np.arange(int(round(j0)) - (jin if sgn > 0 else jout),
                     int(round(j0)) + (jout if sgn > 0 else jin) + 1)
    H, W = hc.shape
    rows = rows[(rows >= 0) & (rows < H)]
    cols = np.mod(cols, W) if surf.wrap else cols[(cols >= 0) & (cols < W)]
    patch = np.where(surf.valid[np.ix_(rows, cols)], hc[np.ix_(rows, cols)], np.nan)
    if not np.isfinite(patch).any():
        return i0, j0
    k = np.unravel_index(int(np.nanargmin(patch)), patch.shape)
    return float(rows[k[0]]), float(cols[k[1]])


def _eyes(surf: ScanSurface, det: Detection, ni: int, nj: int, nose: np.ndarray) -> None:
    mmr, mmc = surf.mm_per_row, surf.mm_per_col
    protrude = surf.radius - surf.smoothed(surf.scan.radius, 12.0)
    found = {}
    for name, side in (("3.5", +1), ("3.6", -1)):
        # window: 15..50 mm above the tip, 15..50 mm to that side (+angle = person's left)
        lat0, lat1 = 14.0, 52.0
        left, right = (-lat0, lat1) if side > 0 else (lat1, -lat0)
        rs, cs = surf.window(ni, nj, 52.0, -14.0, left, right)
        if rs.stop <= rs.start or cs.stop <= cs.start:
            continue
        hit = None
        if surf.has_texture:
            lum = surf.luma[rs, cs]
            if np.isfinite(lum).mean() > 0.3:
                lv = np.where(np.isfinite(lum), lum, np.nanmedian(lum))
                fine = ndimage.gaussian_filter(lv, (1.5 / mmr, 1.5 / mmc))
                coarse = ndimage.gaussian_filter(lv, (5.0 / mmr, 5.0 / mmc))
                dark = coarse - fine                     # compact dark blobs
                # brows are elongated: penalise darkness that continues sideways
                side_mean = ndimage.uniform_filter1d(fine, max(3, int(12.0 / mmc)), axis=1)
                score = dark - 0.5 * np.clip(coarse - side_mean, 0, None)
                k = np.unravel_index(int(np.argmax(score)), score.shape)
                contrast = float(score[k])
                margin = _peak_margin(score, k, (8.0 / mmr, 8.0 / mmc))
                conf = float(np.clip(contrast / 25.0, 0, 1)) * (1.0 - 0.7 * margin)
                if conf > 0.15:
                    # centre of the dark pupil: centroid of its connected dark region
                    wi, wj = int(5.0 / mmr) + 1, int(5.0 / mmc) + 1
                    a0, a1 = max(0, k[0] - wi), min(lv.shape[0], k[0] + wi + 1)
                    b0, b1 = max(0, k[1] - wj), min(lv.shape[1], k[1] + wj + 1)
                    patch = lv[a0:a1, b0:b1]
                    lo, mid = float(patch.min()), float(np.median(lv))
                    lab, _n = ndimage.label(patch < lo + 0.35 * (mid - lo))
                    comp = lab == lab[k[0] - a0, k[1] - b0]
                    if not comp.any():
                        comp = patch <= lo
                    ii, jj = np.nonzero(comp)
                    hit = (rs.start + a0 + float(ii.mean()), cs.start + b0 + float(jj.mean()),
                           conf, "texture")
        if hit is None:
            pr = protrude[rs, cs]
            pr = np.where(np.isfinite(pr), pr, -np.inf)
            k = np.unravel_index(int(np.argmax(pr)), pr.shape)
            hit = (rs.start + k[0], cs.start + k[1], 0.3, "geometry")
        found[name] = hit
    if len(found) == 2:
        (i5, j5, c5, cue5), (i6, j6, c6, cue6) = found["3.5"], found["3.6"]
        # left and right should be at about the same height and mirror distance from the nose
        dh = abs(i5 - i6) * mmr
        dl = abs((j5 - nj) + (j6 - nj)) * mmc
        agree = float(np.clip(1.0 - max(dh - 2.0, 0) / 8.0 - max(dl - 3.0, 0) / 12.0, 0.2, 1.0))
        found["3.5"] = (i5, j5, c5 * agree, cue5)
        found["3.6"] = (i6, j6, c6 * agree, cue6)
    for name, (i, j, c, cue) in found.items():
        det.features[name] = Feature(name, surf.point(i, j), c, cue)
        if cue != "texture":
            det.warnings.append(f"{FEATURE_NAMES[name]} found from the shape only")
    # ---- eyebrows: the top edge of the dark brow band above each pupil, at the arch's
    # highest point (fall-back: the brow ridge, the most protruding row)
    for name, pup in (("4.3", "3.5"), ("4.4", "3.6")):
        if pup not in found:
            continue
        i, j = found[pup][0], found[pup][1]
        side = 1 if name == "4.3" else -1
        left, right = (6.0, 16.0) if side > 0 else (16.0, 6.0)
        rs, cs = surf.window(i, j, 42.0, -10.0, left, right)
        res = None
        if surf.has_texture:
            lum = surf.luma[rs, cs]
            if np.isfinite(lum).mean() > 0.5:
                lv = np.where(np.isfinite(lum), lum, np.nanmedian(lum))
                lv = ndimage.gaussian_filter(lv, (0.8 / mmr, 0.8 / mmc))
                skin = float(np.percentile(lv, 75))
                dark = float(np.percentile(lv, 3))
                contrast = skin - dark
                if contrast > 10.0:
                    band = lv < dark + 0.5 * contrast
                    lab, n = ndimage.label(band)
                    if n:
                        sizes = np.bincount(lab.ravel())[1:]
                        comp = lab == (1 + int(np.argmax(sizes)))
                        ii, jj = np.nonzero(comp)
                        width = (jj.max() - jj.min()) * mmc
                        # the arch's top above the pupil's outer half (about 6 mm out from the
                        # pupil in the template's proportions)
                        jc = (j + side * 6.0 / mmc) - cs.start
                        near = np.abs(jj - jc) <= max(1.0, 2.0 / mmc)
                        if near.any():
                            top = float(np.median([ii[near & (jj == c)].min()
                                                   for c in np.unique(jj[near])]))
                            conf = float(np.clip(contrast / 60.0, 0.2, 0.6)) * float(
                                np.clip(width / 20.0, 0.3, 1.0))
                            res = (rs.start + top, cs.start + jc, conf, "texture")
        if res is None:
            pr = np.nanmean(protrude[rs, cs], axis=1)
            if np.isfinite(pr).any():
                k = int(np.nanargmax(pr))
                res = (rs.start + k, j + side * 4.5 / mmc, 0.25, "geometry")
        if res is not None:
            det.features[name] = Feature(name, surf.point(res[0], res[1]), res[2], res[3])
