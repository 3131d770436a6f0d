"""Fitting the head template to a cylindrical scan (SPEC step 2: the Remeshing tool).

Steps (each a function, :class:`RemeshSession` chains them and caches what a re-fit reuses):

1. **Features** (:mod:`app.model.remesh.features`): nose tip, pupils, mouth corners, subnasale,
   chin, eyebrows, each with a confidence; the user may fix any of them (``landmarks``).
2. **Rough alignment** (:func:`rough_alignment`): a confidence-weighted similarity (rotation,
   translation, scale) of the template's feature points onto the landmarks, then anisotropic
   scale in the head frame, then a piecewise-constant vertical stretch of four bands: above the
   eyebrows, eyebrows to eyes, eyes to the base of the nose, nose base to chin.
3. **Local morph** (:mod:`app.model.remesh.rbf`): an RBF network anchored on the landmarks, exponential
   kernels with a small support at high-curvature anchors and Hermite-type compact kernels with a
   large support at the smooth ones; then a second, smooth RBF that pulls the whole skin to the
   scan surface (anchored on skin samples and their cylindrical projection), so that vertices
   that are not projected still lie near the scan.
4. **Projection** onto the scan by cylindrical mapping: each skin vertex takes the scan's radius
   at its own angle and height, except vertices in cavities (nostrils, inner mouth, eye corners,
   eye surface), where the scanner data is unreliable, vertices without scan data, vertices seen
   at a grazing angle, and vertices whose projection would jump far (hair, ear shadows). Those
   follow the morph.
5. **Parts and jaw**: eyes, teeth, gums, tongue and the jaw pivots move with a smooth warp of the
   template skin to the fitted skin (eye parts rigidly with a uniform scale, so eyeballs stay
   round).
6. **Texture** (:func:`resample_texture`): the scan's colour resampled into the template's UV.

Frames: the scan frame is the scanner's (x, y up along the scanner axis, z); the fitted head
(``FitResult.skin``) is given in the template's head frame (x to the person's left, y up, z
forward), and ``FitResult.scan_from_head`` (4, 4) maps it into the scan frame. Units: mm, rad.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import ndimage

from app.model.remesh.features import (
    FEATURE_NAMES,
    Detection,
    Feature,
    ScanSurface,
    detect_features,
)
from app.model.remesh.rbf import solve_morph
from app.model.remesh.scan import CylindricalScan

#: Anchors at high-curvature places: exponential kernels with a small support.
SHARP_FPS = frozenset({"9.3", "9.15", "8.3", "8.4", "3.5", "3.6", "2.10", "2.1", "3.7", "3.8",
                       "3.11", "3.12"})
SHARP_SUPPORT_MM = 14.0
SMOOTH_SUPPORT_MM = 70.0
SURFACE_SUPPORT_MM = 45.0
#: Landmarks a user placed count fully (confidence 1).
USER_CONFIDENCE = 1.0

ProgressFn = Callable[[float, str], None]

#: The pupils are found as the dark disc of the eye's pupil: they anchor on the template's
#: pupil parts (their centre) rather than on the skin vertex named 3.5 / 3.6.
PUPIL_PARTS = {"3.5": "pupil_l", "3.6": "pupil_r"}


def anchor_positions(template, names, skin: np.ndarray | None = None,
                     parts: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """(k, 3) where the template's landmark ``names`` are: the FP vertex on ``skin`` (default the
    rest skin), or for the pupils the centre of the pupil part (``parts`` default the rest ones).
    """
    v = template.vertices if skin is None else skin
    out = []
    for n in names:
        part = PUPIL_PARTS.get(n)
        if part in template.parts:
            pv = template.parts[part].vertices if parts is None else parts[part]
            out.append(np.asarray(pv).mean(axis=0))
        else:
            out.append(v[template.feature_points[n]])
    return np.array(out, dtype=np.float64).reshape(-1, 3)


class FitCancelled(Exception):
    """The fit was cancelled through its ``cancel`` callback."""


@dataclass
class Alignment:
    """Rough alignment: head-frame template point ``p`` goes to the scan frame as
    ``scan_from_head @ stretch(scale * p + offset)``.

    ``rotation`` (3, 3) and ``translation`` (3,) form ``scan_from_head``; ``scale`` (3,) the
    anisotropic scale and ``offset`` (3,) mm in the head frame; ``band_levels`` (m,) template y
    levels (mm, after scaling, decreasing) and ``band_targets`` (m,) where they go.
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: np.ndarray
    offset: np.ndarray
    band_levels: np.ndarray
    band_targets: np.ndarray

    @property
    def scan_from_head(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def stretch_y(self, y: np.ndarray) -> np.ndarray:
        """Piecewise-linear vertical map of head-frame heights (slope 1 outside the bands)."""
        lv, tg = self.band_levels, self.band_targets
        if len(lv) < 2:
            return y + (tg[0] - lv[0] if len(lv) else 0.0)
        xs, ys = lv[::-1], tg[::-1]                      # increasing
        out = np.interp(y, xs, ys)
        out = np.where(y > xs[-1], ys[-1] + (y - xs[-1]), out)
        out = np.where(y < xs[0], ys[0] + (y - xs[0]), out)
        return out

    def to_head(self, p: np.ndarray) -> np.ndarray:
        """Template points (n, 3) after scale and stretch, still in the head frame."""
        q = np.asarray(p, dtype=np.float64) * self.scale + self.offset
        q[:, 1] = self.stretch_y(q[:, 1])
        return q

    def apply(self, p: np.ndarray) -> np.ndarray:
        """(n, 3) template points -> scan frame."""
        return self.to_head(p) @ self.rotation.T + self.translation

    def head_to_scan(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(p, dtype=np.float64) @ self.rotation.T + self.translation

    def scan_to_head(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, dtype=np.float64) - self.translation) @ self.rotation


def _weighted_similarity(src: np.ndarray, dst: np.ndarray, w: np.ndarray):
    """dst ~ s R src + t, weighted (Umeyama); returns (R, s, t)."""
    w = w / w.sum()
    ms, md = w @ src, w @ dst
    a, b = src - ms, dst - md
    cov = (b * w[:, None]).T @ a
    u, sv, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    dm = np.diag([1.0, 1.0, d])
    r = u @ dm @ vt
    var = float((w * (a ** 2).sum(1)).sum())
    s = float(np.trace(np.diag(sv) @ dm) / var) if var > 0 else 1.0
    return r, s, md - s * r @ ms


def _band_pairs(template, targets_head: dict[str, np.ndarray], scaled: np.ndarray):
    """(template levels, target levels) of the band boundaries present in the landmarks."""
    fp = template.feature_points
    groups = (("4.3", "4.4"), ("3.5", "3.6"), ("9.15",), ("2.1", "2.10"))
    lv, tg = [], []
    for names in groups:
        have = [n for n in names if n in targets_head and n in fp]
        if not have:
            continue
        if names == ("2.1", "2.10"):
            have = have[:1]
        lv.append(float(np.mean([scaled[fp[n], 1] for n in have])))
        tg.append(float(np.mean([targets_head[n][1] for n in have])))
    lv, tg = np.array(lv), np.array(tg)
    order = np.argsort(-lv)
    lv, tg = lv[order], tg[order]
    # keep the map monotone with stretches in a plausible range
    for k in range(1, len(lv)):
        gap = lv[k - 1] - lv[k]
        tg[k] = tg[k - 1] - np.clip(tg[k - 1] - tg[k], 0.6 * gap, 1.6 * gap)
    return lv, tg


def rough_alignment(template, landmarks: Mapping[str, np.ndarray],
                    weights: Mapping[str, float]) -> Alignment:
    """Rotation, translation, anisotropic scale and the four-band vertical stretch that bring
    the template's feature points onto ``landmarks`` (name -> (3,) mm, scan frame), weighted by
    ``weights`` (name -> confidence). Needs three or more landmarks not on a line."""
    fp = template.feature_points
    names = [n for n in landmarks if n in fp and weights.get(n, 0.0) > 0]
    if len(names) < 3:
        raise ValueError(f"the rough alignment needs at least 3 landmarks, got {len(names)}")
    src = anchor_positions(template, names)
    dst = np.array([landmarks[n] for n in names], dtype=np.float64)
    w = np.array([max(weights[n], 1e-3) for n in names])
    r, s, t = _weighted_similarity(src, dst, w)
    al = Alignment(r, t, np.full(3, s), np.zeros(3), np.zeros(0), np.zeros(0))
    for _ in range(3):
        head = al.scan_to_head(dst)                            # landmarks in the head frame
        scale, offset = np.empty(3), np.empty(3)
        for ax in range(3):                                    # weighted LS: head = a * src + b
            a = np.column_stack([src[:, ax], np.ones(len(src))]) * w[:, None]
            sol = np.linalg.lstsq(a, head[:, ax] * w, rcond=None)[0]
            spread = np.ptp(src[:, ax])
            # an axis the landmarks hardly span (depth) keeps the overall scale
            scale[ax] = float(np.clip(sol[0], 0.8 * s, 1.25 * s)) if spread > 20 else s
            offset[ax] = float(np.average(head[:, ax] - scale[ax] * src[:, ax], weights=w))
        scaled = template.vertices * scale + offset
        lv, tg = _band_pairs(template, dict(zip(names, head, strict=True)), scaled)
        al = Alignment(al.rotation, al.translation, scale, offset, lv, tg)
        # re-fit rotation and translation on the scaled and stretched template
        cur = al.to_head(src)
        r, s2, t = _weighted_similarity(cur, dst, w)
        al = Alignment(r, t, scale * s2, offset * s2, lv * s2, tg * s2)
    return al


def refine_alignment(al: Alignment, template, samples: np.ndarray, lookup, landmarks: np.ndarray,
                     anchors: np.ndarray, weights: np.ndarray, *, landmark_weight: float = 2.0,
                     x0: np.ndarray | None = None, max_nfev: int = 40
                     ) -> tuple[Alignment, np.ndarray]:
    """Rotation, translation and anisotropic scale refined on the whole scan surface: the
    radial distances (robust loss) of the template ``samples`` (vertex indices) to the scan,
    plus the landmark offsets (``landmarks`` (k, 3) mm, scan frame, for template vertices
    rest-template points ``anchors`` (k, 3), weights (k,) confidences). ``lookup(points (n, 3)) -> (dr (n,))`` gives
    the scan radius minus the point's radius along its ray (NaN: no data). ``x0`` (11,) a
    previous solution to start from (a re-fit after a small landmark move converges in a few
    steps). Returns (alignment, solution vector)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    base = template.vertices
    head_s = al.to_head(base[samples])
    head_l = al.to_head(anchors)
    centre = head_l.mean(axis=0)
    sw = np.sqrt(np.maximum(weights, 1e-3)) * landmark_weight

    top = float(al.band_targets[0]) if len(al.band_targets) else float(centre[1] + 30.0)
    bottom = float(al.band_targets[-1]) if len(al.band_targets) else float(centre[1] - 60.0)

    def bend(h: np.ndarray, x) -> np.ndarray:
        """Extra stretch of the part above the top band level and below the bottom one."""
        h = h.copy()
        y = h[:, 1]
        h[:, 1] = np.where(y > top, top + (y - top) * np.exp(x[9]),
                           np.where(y < bottom, bottom + (y - bottom) * np.exp(x[10]), y))
        return h

    def make(x):
        r = Rotation.from_rotvec(x[:3]).as_matrix() @ al.rotation
        return r, al.translation + x[3:6], np.exp(x[6:9])

    def res(x):
        r, t, sc = make(x)
        ps = ((bend(head_s, x) - centre) * sc + centre) @ r.T + t
        pl = ((bend(head_l, x) - centre) * sc + centre) @ r.T + t
        dr = lookup(ps)
        dr = np.where(np.isfinite(dr), np.clip(dr, -15.0, 15.0), 0.0)
        return np.concatenate([dr, ((pl - landmarks) * sw[:, None]).ravel()])

    start = np.zeros(11) if x0 is None else np.clip(np.asarray(x0, dtype=float), -0.29, 0.29)
    start[3:6] = 0.0 if x0 is None else np.clip(np.asarray(x0, dtype=float)[3:6], -49, 49)
    start[10] = 0.0
    sol = least_squares(res, start, loss="soft_l1", f_scale=3.0, max_nfev=max_nfev,
                        x_scale=np.array([0.05, 0.05, 0.05, 5, 5, 5, 0.05, 0.05, 0.05, 0.1, 0.1]),
                        bounds=(np.r_[[-0.5] * 3, [-50] * 3, [-0.3] * 3, -0.4, -1e-9],
                                np.r_[[0.5] * 3, [50] * 3, [0.3] * 3, 0.4, 1e-9]))
    r, t, sc = make(sol.x)
    tops = (np.exp(sol.x[9]), np.exp(sol.x[10]))
    # fold the scale about ``centre`` into scale/offset/bands (head frame); the extra top and
    # bottom stretches become two more band levels
    scale = al.scale * sc
    offset = (al.offset - centre) * sc + centre
    lv, tg = list(al.band_levels), list(al.band_targets)
    if len(lv):
        lv = [lv[0] + 100.0] + lv + [lv[-1] - 100.0]
        tg = [tg[0] + 100.0 * tops[0]] + tg + [tg[-1] - 100.0 * tops[1]]
    lv = (np.array(lv) - centre[1]) * sc[1] + centre[1]
    tg = (np.array(tg) - centre[1]) * sc[1] + centre[1]
    return Alignment(r, t, scale, offset, lv, tg), sol.x


# --------------------------------------------------------------------------------------- result
@dataclass
class FitResult:
    """A fitted head.

    ``skin`` (n, 3) mm and ``parts`` name -> (k, 3) mm in the head frame; ``skin_scan`` (n, 3)
    the skin in the scan frame; ``scan_from_head`` (4, 4); ``pivots`` (2, 3) mm jaw pivots (left,
    right) in the head frame; ``projected`` (n,) bool, vertices that took the scan's surface;
    ``distance`` (n,) mm from each vertex to the scan along its cylinder ray (NaN: no data);
    ``landmarks`` the features used (user-fixed ones have cue "user"); ``landmark_error``
    name -> mm between a landmark and its feature point on the fitted skin; ``timings`` s.
    """

    skin: np.ndarray
    skin_scan: np.ndarray
    parts: dict[str, np.ndarray]
    pivots: np.ndarray
    scan_from_head: np.ndarray
    projected: np.ndarray
    distance: np.ndarray
    landmarks: dict[str, Feature]
    landmark_error: dict[str, float]
    alignment: Alignment
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    texture: np.ndarray | None = None
    verdict: object = None              # app.model.remesh.verdict.FitVerdict

    def summary(self) -> dict:
        d = self.distance[self.projected]
        return {"projected_share": float(self.projected.mean()),
                "verdict": self.verdict.to_json() if self.verdict is not None else None,
                "landmarks": {k: f.to_json() | {"error_mm": round(self.landmark_error.get(k, 0.0),
                                                                  3)}
                              for k, f in self.landmarks.items()},
                "mean_surface_distance_mm": float(np.nanmean(np.abs(d))) if len(d) else None,
                "timings_s": {k: round(v, 4) for k, v in self.timings.items()}}

    def character_template(self, template, name: str | None = None):
        """A copy of ``template`` with the fitted skin, parts, jaw pivots and texture."""
        parts = {k: replace(p, vertices=self.parts.get(k, p.vertices))
                 for k, p in template.parts.items()}
        jaw = replace(template.jaw, pivot_left=self.pivots[0], pivot_right=self.pivots[1])
        return replace(template, name=name or f"{template.name}:fit", vertices=self.skin.copy(),
                       parts=parts, jaw=jaw,
                       texture=self.texture if self.texture is not None else template.texture,
                       source="fitted to a scan")


# --------------------------------------------------------------------------------------- session
class RemeshSession:
    """One scan and one template: detects features once, then fits (and re-fits after landmark
    edits) quickly by reusing the scan's derived grids.

    ``fit(overrides)`` takes user-placed landmarks (name -> (3,) mm, scan frame) that replace or
    add to the detected ones.
    """

    def __init__(self, template, scan: CylindricalScan, *, progress: ProgressFn | None = None):
        t0 = time.perf_counter()
        self.template = template
        self.scan = scan
        _check_scan(scan)
        self.surface = ScanSurface(scan)
        self._proj_radius = _projection_radius(self.surface)
        t1 = time.perf_counter()
        if progress:
            progress(0.3, "finding features")
        self.detection: Detection = detect_features(scan, self.surface)
        self.timings = {"prepare": t1 - t0, "features": time.perf_counter() - t1}
        skin = template.vertices
        cav = np.zeros(len(skin), dtype=bool)
        for reg in ("cavities", "eye_surface", "nostrils", "inner_mouth", "eye_corners"):
            if reg in template.regions:
                cav[template.regions[reg]] = True
        self.cavity = cav
        self.normals = _vertex_normals(skin, template.triangles())
        # skin samples that anchor the surface-attraction morph: spread over the non-cavity skin
        self._samples = _spread_samples(skin, ~cav, 260, seed=0)
        self._part_samples = _spread_samples(skin, np.ones(len(skin), dtype=bool), 160, seed=1)
        self._last_x: np.ndarray | None = None
        self._last_names: set[str] = set()

    @property
    def alignment_state(self) -> dict | None:
        """Where the last fit's alignment ended (JSON data), to continue from it in another
        session on the same scan (:meth:`warm_start`): the next fit then lands where this
        one did instead of on a fresh start's slightly different optimum."""
        if self._last_x is None:
            return None
        return {"x": [float(v) for v in self._last_x], "names": sorted(self._last_names)}

    def warm_start(self, state: dict | None) -> None:
        """Continue from :attr:`alignment_state` of an earlier session (None: start afresh)."""
        if not state:
            self._last_x, self._last_names = None, set()
            return
        x = np.asarray(state["x"], dtype=np.float64)
        if x.ndim != 1 or not np.all(np.isfinite(x)):
            raise ValueError("alignment state: expected finite numbers")
        self._last_x, self._last_names = x, set(state["names"])

    def features(self, overrides: Mapping[str, np.ndarray] | None = None) -> dict[str, Feature]:
        feats = dict(self.detection.features)
        fp = self.template.feature_points
        for k, p in (overrides or {}).items():
            if k not in fp:
                raise ValueError(f"unknown feature point {k!r}; the template has "
                                 f"{', '.join(sorted(fp, key=_fp_key))}")
            p = np.asarray(p, dtype=np.float64).reshape(3)
            if not np.all(np.isfinite(p)):
                raise ValueError(f"feature point {k}: position must be finite")
            feats[k] = Feature(k, p, USER_CONFIDENCE, "user")
        return feats

    def fit(self, overrides: Mapping[str, np.ndarray] | None = None, *,
            progress: ProgressFn | None = None, cancel: Callable[[], bool] | None = None,
            texture: bool = False) -> FitResult:
        """Fit the template; ``texture`` also resamples the scan colour into the template UV."""
        from threadpoolctl import threadpool_limits

        # the linear systems here are small: BLAS threads only fight over the cores
        with threadpool_limits(limits=1, user_api="blas"):
            return self._fit(overrides, progress=progress, cancel=cancel, texture=texture)

    def _fit(self, overrides, *, progress, cancel, texture) -> FitResult:
        tm = self.template
        times: dict[str, float] = dict(self.timings)

        def step(frac: float, msg: str) -> None:
            if cancel is not None and cancel():
                raise FitCancelled("fit cancelled")
            if progress:
                progress(frac, msg)

        t = time.perf_counter()
        feats = self.features(overrides)
        fp = tm.feature_points
        use = {k: f for k, f in feats.items() if k in fp}
        step(0.4, "rough alignment")
        al = rough_alignment(tm, {k: f.position for k, f in use.items()},
                             {k: _weight(f) for k, f in use.items()})
        lm_names = list(use)
        warm = self._last_x is not None and set(lm_names) == self._last_names
        al, self._last_x = refine_alignment(
            al, tm, self._samples[::2], self.radial_offset,
            np.array([use[n].position for n in lm_names]), anchor_positions(tm, lm_names),
            np.array([_weight(use[n]) for n in lm_names]),
            x0=self._last_x if warm else None, max_nfev=12 if warm else 40)
        self._last_names = set(lm_names)
        head0 = al.to_head(tm.vertices)                      # aligned template, head frame
        times["align"] = time.perf_counter() - t
        t = time.perf_counter()
        step(0.55, "landmark morph")
        names = list(use)
        c = anchor_positions(tm, names, head0,
                             {k: al.to_head(p.vertices) for k, p in tm.parts.items()
                              if k in PUPIL_PARTS.values()})
        q = al.scan_to_head(np.array([use[n].position for n in names]))
        conf = np.array([max(_weight(use[n]), 0.02) for n in names])
        sharp = np.array([n in SHARP_FPS for n in names])
        supp = np.where(sharp, SHARP_SUPPORT_MM, SMOOTH_SUPPORT_MM)
        m1 = solve_morph(c, q - c, supp, sharp, smoothing=0.15 * (1.0 - conf) / conf)
        head1 = m1.apply(head0)
        times["morph"] = time.perf_counter() - t
        t = time.perf_counter()
        step(0.7, "surface attraction")
        head2 = self._attract(head1, al, fixed=np.array([fp[n] for n in names]))
        times["attract"] = time.perf_counter() - t
        t = time.perf_counter()
        step(0.8, "projection")
        skin, projected, dist = self._project(head2, al)
        times["project"] = time.perf_counter() - t
        t = time.perf_counter()
        step(0.9, "parts and jaw")
        parts, pivots = self._parts(head0, skin, al)
        times["parts"] = time.perf_counter() - t
        skin_scan = al.head_to_scan(skin)
        fitted = al.head_to_scan(anchor_positions(tm, names, skin, parts))
        err = {n: float(np.linalg.norm(fitted[k] - use[n].position)) for k, n in enumerate(names)}
        res = FitResult(skin=skin, skin_scan=skin_scan, parts=parts, pivots=pivots,
                        scan_from_head=al.scan_from_head, projected=projected, distance=dist,
                        landmarks=use, landmark_error=err, alignment=al,
                        warnings=list(self.detection.warnings), timings=times)
        from app.model.remesh.verdict import judge_fit

        res.verdict = judge_fit(tm, projected, use)
        if texture:
            t = time.perf_counter()
            step(0.95, "texture")
            res.texture = resample_texture(tm, skin_scan, self.scan, tm.texture)
            times["texture"] = time.perf_counter() - t
        step(1.0, "done")
        return res

    # ------------------------------------------------------------------ steps
    def _ray_lookup(self, head: np.ndarray, al: Alignment):
        """For head-frame points: scan-frame cylinder coords, the projected scan-frame point
        (NaN where the scan has no data) and the |cos| between the vertex normal and the ray."""
        s = self.scan
        pts = al.head_to_scan(head)
        cyl = s.cylindrical_coords(pts)
        r = _lookup(self._proj_radius, s, cyl[:, 0], cyl[:, 1])
        proj = np.column_stack([s.axis_x + r * np.sin(cyl[:, 0]), cyl[:, 1],
                                s.axis_z + r * np.cos(cyl[:, 0])])
        return pts, cyl, r, proj

    def radial_offset(self, pts: np.ndarray) -> np.ndarray:
        """(n,) scan radius minus the radius of scan-frame points along their rays (mm)."""
        cyl = self.scan.cylindrical_coords(pts)
        return _lookup(self._proj_radius, self.scan, cyl[:, 0], cyl[:, 1]) - cyl[:, 2]

    def _attract(self, head: np.ndarray, al: Alignment, fixed: np.ndarray) -> np.ndarray:
        """A smooth morph pulling the skin onto the scan (anchored on spread skin samples)."""
        idx = self._samples
        pts, cyl, r, proj = self._ray_lookup(head[idx], al)
        ok = np.isfinite(r) & (np.abs(r - cyl[:, 2]) < 15.0)
        ok &= self._facing(head, al)[idx] > 0.35
        keep = idx[ok]
        disp = al.scan_to_head(proj[ok]) - head[keep]
        fixed = np.setdiff1d(fixed, keep)
        c = np.vstack([head[keep], head[fixed]])
        d = np.vstack([disp, np.zeros((len(fixed), 3))])
        m = solve_morph(c, d, SURFACE_SUPPORT_MM, False, smoothing=0.05)
        return m.apply(head)

    def _facing(self, head: np.ndarray, al: Alignment) -> np.ndarray:
        """(n,) |cos| between each vertex normal (head frame) and its horizontal cylinder ray."""
        n = _vertex_normals(head, self.template.triangles())
        pts = al.head_to_scan(head)
        ray = np.column_stack([pts[:, 0] - self.scan.axis_x, np.zeros(len(pts)),
                               pts[:, 2] - self.scan.axis_z])
        ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
        return np.abs((n @ al.rotation.T * ray).sum(1))

    def _project(self, head: np.ndarray, al: Alignment):
        pts, cyl, r, proj = self._ray_lookup(head, al)
        dist = r - cyl[:, 2]
        facing = self._facing(head, al)
        ok = np.isfinite(r) & ~self.cavity & (np.abs(dist) < 8.0) & (facing > 0.3)
        out = head.copy()
        out[ok] = al.scan_to_head(proj[ok])
        return out, ok, dist

    def _parts(self, head0: np.ndarray, skin: np.ndarray, al: Alignment):
        """Parts and pivots: rough alignment, then a smooth warp of aligned skin -> fitted skin."""
        tm = self.template
        idx = self._part_samples
        warp = solve_morph(head0[idx], skin[idx] - head0[idx], 60.0, False, smoothing=0.02)
        names = list(tm.parts)
        stack = [tm.parts[n].vertices for n in names]
        stack.append(np.stack([tm.jaw.pivot_left, tm.jaw.pivot_right]))
        moved = warp.apply(al.to_head(np.concatenate(stack)))      # one evaluation for all
        parts, k = {}, 0
        for name, rest in zip(names, stack[:-1], strict=True):
            b = moved[k:k + len(rest)]
            k += len(rest)
            if name.split("_")[0] in ("eyeball", "iris", "pupil", "eye"):
                # eye parts move rigidly with one scale: eyeballs stay round
                b = _similarity_fit(rest, b)
            parts[name] = b
        return parts, moved[k:k + 2]


# --------------------------------------------------------------------------------------- helpers
def _weight(f: Feature) -> float:
    """A landmark's weight in the fit: the detector's own score (the calibrated confidence is
    for people and the verdict; the fit's weights were tuned on the scores)."""
    return float(f.confidence if f.raw_confidence is None else f.raw_confidence)


def _fp_key(name: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in name.split("."))
    except ValueError:
        return (999,)


def _check_scan(scan: CylindricalScan) -> None:
    r = scan.radius
    if not np.any(np.isfinite(r)):
        raise ValueError("the scan has no range data")
    if scan.coverage() < 0.05:
        raise ValueError(f"the scan has range data in only {100 * scan.coverage():.1f}% of its "
                         "grid: too little to fit a head")


def _projection_radius(surf: ScanSurface) -> np.ndarray:
    """The range image the skin is projected onto: spikes removed (3x3 median), holes up to a
    few samples filled, lightly smoothed; NaN where there is no data nearby."""
    r = surf.clean_radius
    sm = surf.smoothed(r, 0.6)
    near = ndimage.binary_dilation(np.isfinite(r), iterations=2)
    return np.where(near, sm, np.nan)


def _lookup(grid: np.ndarray, s: CylindricalScan, angles: np.ndarray, heights: np.ndarray):
    """Bilinear lookup in an (H, W) grid laid out like ``s`` (NaN off the grid or near holes)."""
    tmp = CylindricalScan(radius=grid.astype(np.float32), texture=np.zeros(grid.shape + (3,),
                                                                            np.uint8),
                          angle0=s.angle0, angle_step=s.angle_step, height0=s.height0,
                          height_step=s.height_step, axis_x=s.axis_x, axis_z=s.axis_z)
    return tmp.radius_at(angles, heights)


def _vertex_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    for k in range(3):
        np.add.at(n, tris[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 1e-12, n / np.maximum(ln, 1e-12), 0.0)


def _spread_samples(v: np.ndarray, mask: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Up to ``k`` indices of ``mask``ed points spread by farthest-point sampling."""
    cand = np.nonzero(mask)[0]
    if len(cand) <= k:
        return cand
    rng = np.random.default_rng(seed)
    p = v[cand]
    chosen = [int(rng.integers(len(cand)))]
    d = np.linalg.norm(p - p[chosen[0]], axis=1)
    for _ in range(k - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(p - p[j], axis=1))
    return cand[np.array(chosen)]


def _similarity_fit(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` moved by the similarity that best maps it onto ``b`` (both (n, 3))."""
    r, s, t = _weighted_similarity(a, b, np.ones(len(a)))
    return s * a @ r.T + t


# --------------------------------------------------------------------------------------- texture
def resample_texture(template, skin_scan: np.ndarray, scan: CylindricalScan,
                     fallback: np.ndarray | None, size: tuple[int, int] | None = None
                     ) -> np.ndarray:
    """(h, w, 3) uint8 texture in the template's UV layout, sampled from the scan's colour at
    the fitted skin (``skin_scan`` (n, 3) mm, scan frame); texels the scan did not see (no data,
    cavities) come from ``fallback`` (the template's texture) or mid grey."""
    if size is None:
        size = fallback.shape[:2] if fallback is not None else (512, 512)
    h, w = size
    tris = template.triangles()
    pos, tri_id = _raster_uv_cached(template, h, w)
    hit = tri_id >= 0
    bary = pos[hit]
    t = tris[tri_id[hit]]
    p = np.einsum("ij,ijk->ik", bary, skin_scan[t])
    cyl = scan.cylindrical_coords(p)
    a, y = cyl[:, 0], cyl[:, 1]
    fj = (a - scan.angle0) / scan.angle_step
    if scan.full_circle:
        fj = np.mod(fj, scan.shape[1])
    fi = (scan.height0 - y) / scan.height_step
    r_here = scan.radius_at(a, y)
    seen = np.isfinite(r_here) & (np.abs(r_here - cyl[:, 2]) < 4.0)
    col = np.stack([ndimage.map_coordinates(scan.texture[..., k].astype(np.float64), [fi, fj],
                                            order=1, mode="nearest") for k in range(3)], -1)
    if fallback is not None:
        fb = np.asarray(fallback, dtype=np.float64)
        if fb.shape[:2] != (h, w):
            fb = ndimage.zoom(fb, (h / fb.shape[0], w / fb.shape[1], 1), order=1)
    else:
        fb = np.full((h, w, 3), 128.0)
    out = fb.copy()
    rows, cols = np.nonzero(hit)
    out[rows[seen], cols[seen]] = col[seen]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


_RASTER_CACHE: dict = {}


def _raster_uv_cached(template, h: int, w: int):
    """:func:`_raster_uv` of the template's triangles, kept per template and size (the layout
    never changes, so a re-fit only samples)."""
    key = (id(template), template.uv.shape, h, w)
    hit = _RASTER_CACHE.get(key)
    if hit is None or hit[0] is not template:
        if len(_RASTER_CACHE) > 8:
            _RASTER_CACHE.clear()
        hit = (template, _raster_uv(template.uv, template.triangles(), h, w))
        _RASTER_CACHE[key] = hit
    return hit[1]


def _raster_uv(uv: np.ndarray, tris: np.ndarray, h: int, w: int):
    """Rasterise triangles in UV space (v = 0 at the bottom row): per texel barycentric
    coordinates (h, w, 3) and triangle index (h, w) (-1 outside every triangle)."""
    bary = np.zeros((h, w, 3))
    tid = -np.ones((h, w), dtype=np.int64)
    px = uv[:, 0] * w - 0.5
    py = (1.0 - uv[:, 1]) * h - 0.5
    for k, (a, b, c) in enumerate(tris):
        xs, ys = px[[a, b, c]], py[[a, b, c]]
        x0, x1 = int(np.floor(xs.min())), int(np.ceil(xs.max()))
        y0, y1 = int(np.floor(ys.min())), int(np.ceil(ys.max()))
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, w - 1), min(y1, h - 1)
        if x1 < x0 or y1 < y0:
            continue
        gy, gx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        det = (ys[1] - ys[2]) * (xs[0] - xs[2]) + (xs[2] - xs[1]) * (ys[0] - ys[2])
        if abs(det) < 1e-12:
            continue
        l0 = ((ys[1] - ys[2]) * (gx - xs[2]) + (xs[2] - xs[1]) * (gy - ys[2])) / det
        l1 = ((ys[2] - ys[0]) * (gx - xs[2]) + (xs[0] - xs[2]) * (gy - ys[2])) / det
        l2 = 1.0 - l0 - l1
        inside = (l0 >= -1e-6) & (l1 >= -1e-6) & (l2 >= -1e-6)
        if not inside.any():
            continue
        yy, xx = gy[inside], gx[inside]
        tid[yy, xx] = k
        bary[yy, xx] = np.column_stack([l0[inside], l1[inside], l2[inside]])
    return bary, tid


# --------------------------------------------------------------------------------------- errors
def head_width(template, skin: np.ndarray) -> float:
    """Head width (mm): x extent of the skin without the ears."""
    keep = np.ones(len(skin), dtype=bool)
    if "ears" in template.regions:
        keep[template.regions["ears"]] = False
    return float(np.ptp(skin[keep, 0]))


def vertex_errors(template, fitted_scan: np.ndarray, truth_scan: np.ndarray) -> dict:
    """Per-vertex distances (mm) between a fit and the true skin (same topology, both in the
    scan frame): mean / p95 over the whole skin and over the face region, feature points, and
    the same as % of the true head width."""
    d = np.linalg.norm(np.asarray(fitted_scan) - np.asarray(truth_scan), axis=1)
    used = np.zeros(len(d), dtype=bool)
    used[np.unique(template.faces)] = True
    width = head_width(template, truth_scan)
    face = template.regions.get("face", np.arange(len(d)))
    fpi = np.array(list(template.feature_points.values()))
    out = {"mean_mm": float(d[used].mean()), "p95_mm": float(np.percentile(d[used], 95)),
           "face_mean_mm": float(d[face].mean()), "face_p95_mm": float(np.percentile(d[face], 95)),
           "fp_mean_mm": float(d[fpi].mean()), "head_width_mm": width}
    out["mean_pct"] = 100.0 * out["mean_mm"] / width
    out["p95_pct"] = 100.0 * out["p95_mm"] / width
    out["fp"] = {k: float(d[i]) for k, i in template.feature_points.items() if k in FEATURE_NAMES}
    return out


def landmarks_off_scan(scan: CylindricalScan, landmarks: Mapping[str, np.ndarray],
                       tolerance_mm: float = 10.0) -> dict[str, float]:
    """Landmarks (name -> (3,) mm, scan frame) farther than ``tolerance_mm`` from the scan
    surface along their cylinder ray (inf where the scan has no data there)."""
    out = {}
    for k, p in landmarks.items():
        a, y, r = scan.cylindrical_coords(np.asarray(p, dtype=np.float64).reshape(1, 3))[0]
        rs = scan.radius_at(np.array([a]), np.array([y]))[0]
        d = abs(rs - r) if np.isfinite(rs) else float("inf")
        if d > tolerance_mm:
            out[k] = float(d)
    return out


def fit_character(result: FitResult, template, name: str, *, source: str = ""):
    """A :class:`app.model.face_space.character.Character` of the fitted head (no Face Space weights yet:
    the Face Space stage projects it onto the reference persons)."""
    from app.model.face_space.character import Character, template_with_skin

    t = template_with_skin(template, result.skin, name=f"{template.name}:{name}",
                           texture=result.texture, parts=result.parts,
                           jaw_pivots=result.pivots, source=source or "fitted to a scan")
    meta = {"fit": {k: v for k, v in result.summary().items() if k != "timings_s"},
            "scan_from_head": np.round(result.scan_from_head, 9).tolist()}
    return Character(name=name, template=t, weights=None, source=source, meta=meta)
