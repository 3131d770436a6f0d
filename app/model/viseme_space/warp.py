"""Dense deformations from painted dots (SPEC step 4, last sentence): an RBF warp of the template.

The dots' relation to the skin is fixed once on a person's neutral face: ``neutral_dots`` (K, 3)
mm where the dots sit on the neutral skin ``neutral`` (n, 3) mm. Each frame's dots (K, 3), rigid
head motion removed, then give the displacement of every skin vertex by radial basis function
interpolation of the dot displacements, anchored on the dots:

    u(x) = sum_k w_k phi(|x~ - c~_k|) + a . [1, x]         (one such field per axis)

with the biharmonic kernel ``phi(r) = r`` and an affine term. ``x~`` is the point lifted into a
fourth dimension, ``x~ = (x, y, z, lip_gap_mm * side(x))``, where ``side`` is 0 on the upper lip
and above, 1 on the lower lip, chin and jaw, and blends in between over the cheeks (the template's
jaw weights, with the upper and lower lip regions set to exactly 0 and 1). So a lower-lip vertex
and an upper-lip dot 3 mm apart are ``lip_gap_mm`` (default 40 mm) apart for the warp: the upper
and lower lip are separate regions and move with their own dots, apart when the dots are apart and
closed when the dots are closed, while the cheeks, where ``side`` varies slowly, see all dots.

Vertices far from every dot (cranium, ears, back of the neck) are held by fixed anchors with zero
displacement, so the affine term cannot swing the back of the head.

The dots' centres are the same for every frame of a person, so the warp is one linear map
``(n, K)`` from dot displacements to vertex displacements, computed once per person
(:class:`DotWarp`); warping a frame is a matrix product.

No dot sits on the inner lip, so the warp alone misses how it rolls out as the mouth opens and
folds into the contact as the lips press (the open-vowel aperture comes out 0.68-0.90x the true
skin's); :attr:`DotWarp.lips` adds the inner-lip correction learned from the reference library
(:mod:`app.model.viseme_space.lip_model`) to every warped frame.

:func:`remove_head_motion` takes dots in the studio (or camera) frame to the head frame of the
neutral face by a robust rigid alignment (iteratively reweighted Kabsch on the dots far from the
mouth first, then on every dot with Geman-McClure weights).

Units: mm. Axes: x to the person's left, y up, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from app.errors import UserError

LIP_GAP_MM = 40.0        # lift between the upper and lower lip in the warp's fourth dimension
ANCHOR_DISTANCE_MM = 35.0  # vertices this far from every dot are candidates for fixed anchors
N_ANCHORS = 80


def lip_side(template) -> np.ndarray:
    """(n,) side field in [0, 1]: 0 on the upper lip and above, 1 on the lower lip, chin, jaw.

    The template's jaw weights, with the ``upper_lip`` / ``inner_lip_upper`` regions forced to 0
    and ``lower_lip`` / ``inner_lip_lower`` to 1 (so the two lips never blend).
    """
    n = template.n_vertices
    w = getattr(getattr(template, "jaw", None), "weights", None)
    side = np.zeros(n) if w is None or len(w) != n else np.clip(np.asarray(w, float), 0.0, 1.0)
    side = side.copy()
    regions = getattr(template, "regions", {}) or {}
    for name, value in (("upper_lip", 0.0), ("inner_lip_upper", 0.0), ("lower_lip", 1.0),
                        ("inner_lip_lower", 1.0)):
        idx = regions.get(name)
        if idx is not None and len(idx):
            side[np.asarray(idx)] = value
    return side


def dot_side(template, layout) -> np.ndarray:
    """(K,) side value of each dot of a :class:`app.model.head.dot_layout.DotLayout`: that of the vertices
    of its triangle (barycentric blend), rounded to 0 / 1 on the lips."""
    side = lip_side(template)
    tris = template.triangles()[layout.triangles]                     # (K, 3)
    return np.einsum("kj,kj->k", layout.bary, side[tris])


def _farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` points chosen by farthest-point sampling (deterministic: starts at the
    point farthest from the centroid)."""
    if len(points) <= k:
        return np.arange(len(points))
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(points - points[j], axis=1))
    return np.asarray(chosen)


KERNELS = ("linear", "cubic", "thin_plate")


def _kernel(r: np.ndarray, kind: str) -> np.ndarray:
    if kind == "linear":
        return r
    if kind == "cubic":
        return r ** 3
    if kind == "thin_plate":
        return np.where(r > 0, r * r * np.log(np.maximum(r, 1e-300)), 0.0)
    raise ValueError(f"unknown RBF kernel {kind!r}; choose one of {KERNELS}")


@dataclass(eq=False)
class DotWarp:
    """The warp of one person: vertex displacements = ``matrix @ dot displacements``.

    ``neutral`` (n, 3) mm neutral skin; ``neutral_dots`` (K, 3) mm dots on it; ``matrix`` (n, K);
    ``anchors`` (A,) vertex indices held fixed.
    """

    neutral: np.ndarray
    neutral_dots: np.ndarray
    matrix: np.ndarray
    anchors: np.ndarray
    #: inverse (m + 4, m + 4) of the RBF system (rows: the K dots, the anchors, the affine
    #: term) and the evaluation matrix (n, m + 4) at the vertices; kept by :func:`make_dot_warp`
    #: for :meth:`without` and :meth:`loo_residuals` (None on a warp made elsewhere)
    system_inverse: np.ndarray | None = None
    evaluation: np.ndarray | None = None
    #: the inner-lip correction added to every warped frame
    #: (:class:`app.model.viseme_space.lip_model.LipCorrection`), or None: the plain RBF warp
    lips: object | None = None

    def with_lips(self, correction) -> DotWarp:
        """The same warp with the inner-lip ``correction`` (None: the plain RBF warp)."""
        return replace(self, lips=correction)

    @property
    def n_dots(self) -> int:
        return int(self.neutral_dots.shape[0])

    def without(self, keep: np.ndarray) -> DotWarp:
        """The warp of the dots ``keep`` ((K,) bool) only: the same RBF system with the other
        dots' rows and columns removed (a block downdate of the stored inverse, no new solve), so
        that lost dots can be left out of a frame. Its dots are ``neutral_dots[keep]``."""
        keep = np.asarray(keep, dtype=bool).reshape(-1)
        if keep.shape[0] != self.n_dots:
            raise ValueError(f"keep has {keep.shape[0]} entries, the warp {self.n_dots} dots")
        if self.system_inverse is None or self.evaluation is None:
            raise ValueError("this warp keeps no RBF system (make it with make_dot_warp)")
        if keep.all():
            return self
        if keep.sum() < 5:
            raise UserError(f"only {int(keep.sum())} dots left: too few for a warp")
        rows = np.concatenate([keep, np.ones(len(self.system_inverse) - self.n_dots, bool)])
        inv = self.system_inverse
        a, s = np.flatnonzero(rows), np.flatnonzero(~rows)
        # (M without S)^-1 = Minv[a, a] - Minv[a, s] Minv[s, s]^-1 Minv[s, a]
        red = inv[np.ix_(a, a)] - inv[np.ix_(a, s)] @ np.linalg.solve(inv[np.ix_(s, s)],
                                                                      inv[np.ix_(s, a)])
        ev = self.evaluation[:, a]
        k = int(keep.sum())
        return DotWarp(neutral=self.neutral, neutral_dots=self.neutral_dots[keep],
                       matrix=ev @ red[:, :k], anchors=self.anchors, system_inverse=red,
                       evaluation=ev, lips=self.lips)

    def loo_residuals(self, dots: np.ndarray) -> np.ndarray:
        """(..., K, 3) mm: each dot's displacement minus what the warp of all the other dots
        (and the anchors) gives at its place -- the leave-one-out residual of the RBF
        interpolation, in closed form (Rippa: coefficient over the inverse's diagonal). A dot
        that moved unlike its neighbours (a tracking slip) has a large residual."""
        if self.system_inverse is None:
            raise ValueError("this warp keeps no RBF system (make it with make_dot_warp)")
        d = np.asarray(dots, dtype=np.float64) - self.neutral_dots
        k = self.n_dots
        inv = self.system_inverse[:k, :k]
        coef = np.einsum("ij,...jc->...ic", inv, d)
        return coef / np.diag(inv)[:, None]

    def deformation(self, dots: np.ndarray) -> np.ndarray:
        """(..., K, 3) dots in the head frame -> (..., n, 3) mm vertex displacements from the
        neutral skin."""
        d = np.asarray(dots, dtype=np.float64)
        if d.shape[-2:] != self.neutral_dots.shape:
            raise UserError(f"the frames have {d.shape[-2] if d.ndim >= 2 else 0} dots, the "
                            f"warp was made for {self.n_dots}: the recording's dots do not match "
                            "the dot layout")
        if not np.all(np.isfinite(d)):
            bad = np.unique(np.nonzero(~np.isfinite(d.reshape(-1, *d.shape[-2:])))[0])
            raise UserError(f"frames {bad[:8].tolist()} have dots without a position (lost "
                            "dots must be filled in before warping)")
        disp = d - self.neutral_dots                                     # (..., K, 3)
        lead = disp.shape[:-2]
        flat = np.moveaxis(disp.reshape((-1,) + self.neutral_dots.shape), 0, 1)  # (K, F, 3)
        out = self.matrix @ flat.reshape(self.n_dots, -1)                 # one product
        out = np.moveaxis(out.reshape(len(self.matrix), -1, 3), 1, 0)
        if self.lips is not None:
            out = self.lips.apply(out)
        return out.reshape(lead + (len(self.matrix), 3))

    def skin(self, dots: np.ndarray) -> np.ndarray:
        """(..., K, 3) dots -> (..., n, 3) mm warped skin."""
        return self.neutral + self.deformation(dots)


def make_dot_warp(template, neutral: np.ndarray, neutral_dots: np.ndarray,
                  dot_sides: np.ndarray, *, lip_gap_mm: float = LIP_GAP_MM,
                  anchor_distance_mm: float = ANCHOR_DISTANCE_MM, n_anchors: int = N_ANCHORS,
                  smoothing: float = 0.0, kernel: str = "linear") -> DotWarp:
    """The RBF warp of one person (see the module docstring).

    Args:
        template: the template (for the lip side field); ``neutral`` (n, 3) mm the person's
            neutral skin on it; ``neutral_dots`` (K, 3) mm the dots on that neutral skin;
        dot_sides: (K,) side value of each dot (:func:`dot_side`).
        lip_gap_mm: the lift between the lips in the fourth dimension (0: a plain 3D warp).
        smoothing: added to the kernel's diagonal for the dots (mm; 0 interpolates exactly).
    """
    v = np.asarray(neutral, dtype=np.float64)
    c = np.asarray(neutral_dots, dtype=np.float64)
    s_dot = np.asarray(dot_sides, dtype=np.float64).reshape(-1)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] != template.n_vertices:
        raise UserError(f"the neutral face has shape {v.shape}, the template "
                        f"{template.n_vertices} vertices")
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 5 or s_dot.shape[0] != c.shape[0]:
        raise UserError(f"need at least 5 neutral dots with a side value each (got {c.shape})")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(c))):
        raise UserError("the neutral face or its dots contain NaN or infinite coordinates")
    from scipy.spatial.distance import cdist

    side = lip_side(template)
    K = c.shape[0]
    # fixed anchors: vertices far from every dot, spread out by farthest-point sampling
    dist = cdist(v, c).min(axis=1)
    far = np.nonzero(dist > anchor_distance_mm)[0]
    anchors = far[_farthest_points(v[far], n_anchors)] if len(far) and n_anchors > 0 else \
        np.zeros(0, dtype=np.int64)
    centres = np.vstack([np.column_stack([c, lip_gap_mm * s_dot]),
                         np.column_stack([v[anchors], lip_gap_mm * side[anchors]])])
    m = len(centres)
    phi = _kernel(cdist(centres, centres), kernel)
    phi[np.arange(K), np.arange(K)] += float(smoothing)
    poly = np.column_stack([np.ones(m), centres[:, :3]])             # (m, 4)
    q = poly.shape[1]
    system = np.zeros((m + q, m + q))
    system[:m, :m] = phi
    system[:m, m:] = poly
    system[m:, :m] = poly.T
    pts = np.column_stack([v, lip_gap_mm * side])
    e = _kernel(cdist(pts, centres), kernel)                                 # (n, m)
    evaluation = np.hstack([e, np.column_stack([np.ones(len(v)), v])])     # (n, m + q)
    # matrix = evaluation @ inv(system)[:, :K]; the whole inverse is kept for leaving dots out
    try:
        inverse = np.linalg.inv(system)
    except np.linalg.LinAlgError as err:
        raise UserError(f"the dots do not define a warp ({err}); are several dots at the same "
                        "place?") from None
    if not np.all(np.isfinite(inverse)):
        raise UserError("the dots do not define a warp; are several dots at the same place?")
    return DotWarp(neutral=v, neutral_dots=c, matrix=evaluation @ inverse[:, :K],
                   anchors=anchors, system_inverse=inverse, evaluation=evaluation)


# ----------------------------------------------------------------------------- head motion
def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted rigid fits for a batch: ``src`` (T, K, 3) onto ``dst`` (K, 3) with weights
    ``w`` (T, K); R (T, 3, 3), t (T, 3) minimise sum w |R src + t - dst|^2 (proper rotations)."""
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    ms = np.einsum("tk,tkc->tc", w, src)
    md = w @ dst                                                          # (T, 3)
    h = np.matmul(np.swapaxes(src - ms[:, None], 1, 2), (dst[None] - md[:, None]) * w[..., None])
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(np.matmul(v, np.swapaxes(u, 1, 2))))
    d[d == 0] = 1.0
    fix = np.tile(np.eye(3), (len(src), 1, 1))
    fix[:, 2, 2] = d
    r = np.matmul(np.matmul(v, fix), np.swapaxes(u, 1, 2))
    return r, md - np.einsum("tij,tj->ti", r, ms)


def remove_head_motion(dots: np.ndarray, neutral_dots: np.ndarray, *,
                       mouth_centre: np.ndarray | None = None, far_mm: float = 40.0,
                       scale_mm: float = 1.0, iterations: int = 4,
                       valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rigidly align each frame's dots onto the neutral dots.

    Args:
        dots: (T, K, 3) mm, in any rigid frame (studio, camera).
        neutral_dots: (K, 3) mm, the dots on the neutral face in the head frame.
        mouth_centre: (3,) mm; the first fit uses the dots farther than ``far_mm`` from it (the
            mouth moves most); default: all dots. Later fits use every dot with Geman-McClure
            weights of residual scale ``scale_mm``.
        valid: (T, K) bool, the dots measured in each frame (default: all); the others have
            no weight in the fit (their coordinates may be NaN) and come back as NaN.
    Returns:
        ``(aligned (T, K, 3) mm in the head frame, transforms (T, 4, 4) frame -> head)``.
    """
    x = np.asarray(dots, dtype=np.float64)
    ref = np.asarray(neutral_dots, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != ref.shape:
        raise UserError(f"dots of shape {x.shape} do not match the {ref.shape[0]} neutral dots")
    ok = np.ones(x.shape[:2], bool) if valid is None else \
        np.asarray(valid, dtype=bool) & np.isfinite(x).all(-1)
    if ok.shape != x.shape[:2]:
        raise UserError(f"valid of shape {ok.shape} does not match the dots {x.shape[:2]}")
    x = np.where(ok[..., None], x, 0.0)
    w = np.ones(x.shape[:2])
    if mouth_centre is not None:
        far = np.linalg.norm(ref - np.asarray(mouth_centre), axis=1) > far_mm
        if far.sum() >= 4:
            w = np.broadcast_to(far.astype(float), x.shape[:2]).copy()
    w = w * ok
    # a frame whose far dots are all lost starts from all its measured dots
    w = np.where((w > 0).sum(axis=1, keepdims=True) >= 4, w, ok.astype(float))
    for _ in range(max(1, iterations)):
        r, t = _kabsch(x, ref, w)
        aligned = np.matmul(x, np.swapaxes(r, 1, 2)) + t[:, None]
        res2 = ((aligned - ref) ** 2).sum(-1)
        w = (scale_mm ** 2 / (scale_mm ** 2 + res2)) ** 2 * ok
    if valid is not None:
        aligned = np.where(ok[..., None], aligned, np.nan)
    mats = np.tile(np.eye(4), (len(x), 1, 1))
    mats[:, :3, :3], mats[:, :3, 3] = r, t
    return aligned, mats
