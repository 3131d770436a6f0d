"""The inner lips from the painted dots: a correction of the dot warp learned from the library.

No painted dot sits on the inner lip: the dots of the red lip sit on its outer half, and the
inner lip rolls out as the mouth opens and folds into the contact as the lips press. The RBF warp
(:mod:`app.model.viseme_space.warp`) can only continue the dots' motion there, and it misses in
the same way on every person (measured on the built-in library's ten reference persons, open vowel
AA, train sentences, ``benchmarks/bench_lip_aperture.py``):

* the lower inner lip (FP 2.3) drops 0.4-2.1 mm farther than the warp puts it (about 12 % of the
  jaw drop): the lip everts as the jaw opens, its dots on the vermilion follow the jaw only;
* the upper inner lip (FP 2.2) stays or rises a little while its vermilion moves down, and the
  warp drags it down with its dots and with the lower lip (0.1-0.6 mm; 1.2-3.0 mm on the two
  persons whose beard shadow leaves no dot on the middle of the upper red lip);
* pressed lips (p b m), which meet in the truth, are warped 4-7 mm through each other.

So the open-vowel aperture is 0.68-0.90x the truth's. A better-conditioned warp alone does not
recover it (a cubic kernel, a separate affine part per lip or a larger lift between the lips:
0.82-0.92x median, 0.72-0.77x at worst), because what is missing is not in the dots' motion.

:class:`LipCorrection` adds what the warp misses, learned from the reference persons' ground-truth
skin: the residual (true minus warped displacement) at the mouth's vertices (``targets``: the
lips and the mouth cavity) as a linear function of the warped displacement of the lips
(``features``)::

    d[targets] += (d[features].reshape(3 f) @ weights).reshape(t, 3)

Linear and without a constant term, it is zero at rest and scales with the motion, so persons of
different sizes share it; it is fitted by ridge regression (``LAMBDA`` times the frame count on
the diagonal) on each frame and its mirror image (so it is mirror-symmetric). Because it reads the
*warped* lips, not the dots, it does not depend on where a person's dots are: it works for any dot
layout and for tracked dots with lost samples (after the reduced warp of the dots kept).

:class:`LipStatistics` keeps, per reference person, the sums the ridge fit needs (``X^T X``,
``X^T Y``, frame count), so the fit on any subset of persons is one solve: the library's own
Viseme Space build corrects each person with the fit on the *other* persons, never on its own
ground truth, as for a new actor. :func:`library_lip_statistics` computes them from a library's
train sentences (through the same dots, head-motion removal and warp as the build), once per
library object and warp options.

Units: mm.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from app.model.common.progress import ProgressFn, report

LAMBDA = 0.03          # ridge weight, mm^2 per frame (chosen leave one person out on train)
_STATS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def lip_vertex_sets(template) -> tuple[np.ndarray, np.ndarray] | None:
    """``(features, targets)`` vertex indices of a template: the lips (``lips`` region) and the
    lips with the mouth cavity (``inner_mouth``); None when the template names no lips."""
    regions = getattr(template, "regions", {}) or {}
    lips = regions.get("lips")
    if lips is None or len(lips) < 4:
        return None
    lips = np.unique(np.asarray(lips, dtype=np.int64))
    inner = np.asarray(regions.get("inner_mouth", []), dtype=np.int64)
    return lips, np.union1d(lips, inner)


def mirror_order(vertices: np.ndarray, idx: np.ndarray, tol_mm: float = 0.05
                 ) -> np.ndarray | None:
    """(m,) positions into ``idx`` of each vertex's mirror image (x -> -x) among ``idx``, or None
    when the set is not mirror-symmetric within ``tol_mm`` on the rest mesh ``vertices``."""
    from scipy.spatial import cKDTree

    p = np.asarray(vertices, dtype=np.float64)[idx]
    d, j = cKDTree(p).query(p * np.array([-1.0, 1.0, 1.0]))
    if not len(p) or float(d.max()) > tol_mm:
        return None
    return j.astype(np.int64)


@dataclass(eq=False)
class LipCorrection:
    """``d[targets] += (d[features] . weights)``: see the module docstring.

    ``features`` (f,), ``targets`` (t,) vertex indices; ``weights`` (3 f, 3 t); ``persons`` the
    reference persons it was fitted on.
    """

    features: np.ndarray
    targets: np.ndarray
    weights: np.ndarray
    persons: tuple[str, ...] = ()

    def correction(self, deformation: np.ndarray) -> np.ndarray:
        """(..., n, 3) warped displacements -> (..., t, 3) mm to add at ``targets``."""
        d = np.asarray(deformation)
        lead = d.shape[:-2]
        x = d[..., self.features, :].reshape(-1, 3 * len(self.features))
        y = x.astype(np.float64) @ self.weights
        return y.reshape(lead + (len(self.targets), 3))

    def apply(self, deformation: np.ndarray) -> np.ndarray:
        """(..., n, 3) warped displacements -> corrected copy (same dtype)."""
        d = np.array(deformation, copy=True)
        d[..., self.targets, :] += self.correction(d).astype(d.dtype)
        return d


@dataclass(eq=False)
class LipStatistics:
    """Per-person sums of the ridge fit: ``sums[person] = (X^T X, X^T Y, frames)`` with ``X``
    the warped lips (features) and ``Y`` the residual at the targets, each frame and its mirror
    image (when ``mirror`` is given)."""

    features: np.ndarray
    targets: np.ndarray
    mirror_features: np.ndarray | None = None
    mirror_targets: np.ndarray | None = None
    sums: dict = field(default_factory=dict)

    @classmethod
    def for_template(cls, template) -> LipStatistics | None:
        sets = lip_vertex_sets(template)
        if sets is None:
            return None
        f, t = sets
        v = np.asarray(template.vertices, dtype=np.float64)
        mf, mt = mirror_order(v, f), mirror_order(v, t)
        if mf is None or mt is None:
            mf = mt = None
        return cls(f, t, mf, mt)

    def add(self, person_id: str, warped: np.ndarray, truth: np.ndarray) -> None:
        """Add frames of one person: ``warped`` and ``truth`` (T, n, 3) mm displacements from
        the neutral face."""
        w = np.asarray(warped, dtype=np.float64)
        x = w[:, self.features]
        y = np.asarray(truth, dtype=np.float64)[:, self.targets] - w[:, self.targets]
        xs, ys = [x], [y]
        if self.mirror_features is not None:
            flip = np.array([-1.0, 1.0, 1.0])
            xs.append(x[:, self.mirror_features] * flip)
            ys.append(y[:, self.mirror_targets] * flip)
        xtx, xty, n = self.sums.get(person_id, (0.0, 0.0, 0))
        for a, b in zip(xs, ys, strict=True):
            a = a.reshape(len(a), -1)
            b = b.reshape(len(b), -1)
            xtx = xtx + a.T @ a
            xty = xty + a.T @ b
            n += len(a)
        self.sums[person_id] = (xtx, xty, n)

    @property
    def persons(self) -> tuple[str, ...]:
        return tuple(self.sums)

    def fit(self, exclude=(), lam: float = LAMBDA) -> LipCorrection | None:
        """The ridge fit on every person but ``exclude``; None when fewer than two persons
        remain (one person's lips are no model of another's)."""
        use = [p for p in self.sums if p not in set(exclude)]
        if len(use) < 2:
            return None
        xtx = sum(self.sums[p][0] for p in use)
        xty = sum(self.sums[p][1] for p in use)
        n = sum(self.sums[p][2] for p in use)
        a = xtx + lam * n * np.eye(len(xtx))
        return LipCorrection(self.features, self.targets, np.linalg.solve(a, xty), tuple(use))


def _key(warp_options: dict | None) -> str:
    return repr(sorted((warp_options or {}).items()))


def cached_lip_statistics(library, *, warp_options: dict | None = None
                          ) -> LipStatistics | None:
    """The statistics :func:`library_lip_statistics` keeps with ``library``, or None when
    they have not been computed yet (nothing is computed here)."""
    return _STATS.get(library, {}).get(_key(warp_options))


def keep_lip_statistics(library, stats: LipStatistics, *,
                        warp_options: dict | None = None) -> None:
    """Keep ``stats`` (of every reference person's train sentences) with ``library``."""
    _STATS.setdefault(library, {})[_key(warp_options)] = stats


def library_lip_statistics(library, *, warp_options: dict | None = None,
                           progress: ProgressFn | None = None) -> LipStatistics | None:
    """:class:`LipStatistics` of every reference person of ``library`` reading its train
    sentences: the dots the studio paints on them, in the studio frame with head motion, the
    head motion removed from the dots and the person's warp (with ``warp_options``), against the
    ground-truth skin. Kept with the library object (a second call is free); None when the
    template has no lips or the library has no train sentences."""
    from app.model.studio.library import simulate_performance
    from app.model.viseme_space.training import person_dot_layout
    from app.model.viseme_space.warp import dot_side, make_dot_warp, remove_head_motion

    key = _key(warp_options)
    store = _STATS.setdefault(library, {})
    if key in store:
        return store[key]
    t = library.template
    stats = LipStatistics.for_template(t)
    sentences = library.sentences_of("train")
    if stats is None or not sentences or len(library.references) < 2:
        store[key] = None
        return None
    tris = t.triangles()
    mouth = t.vertices[stats.features].mean(axis=0)
    refs = [p.id for p in library.references]
    for i, pid in enumerate(refs):
        layout = person_dot_layout(library, pid)
        neutral = np.asarray(library.person(pid).shape, dtype=np.float64)
        nd = layout.positions(neutral, tris)
        warp = make_dot_warp(t, neutral, nd, dot_side(t, layout), **(warp_options or {}))
        for s in sentences:
            perf = simulate_performance(library, pid, s.id)
            pose = perf.head_pose
            world = np.matmul(perf.skin, np.swapaxes(pose[:, :3, :3], 1, 2)) + \
                pose[:, None, :3, 3]
            dots, _ = remove_head_motion(layout.positions(world, tris), nd, mouth_centre=mouth)
            stats.add(pid, warp.deformation(dots), perf.skin - neutral)
        report(progress, (i + 1) / len(refs), f"inner-lip model: {pid}")
    store[key] = stats
    return stats


def library_lip_correction(library, *, exclude=(), warp_options: dict | None = None,
                           progress: ProgressFn | None = None) -> LipCorrection | None:
    """The inner-lip correction fitted on the library's reference persons except ``exclude``
    (a reference person's own takes are corrected by the fit on the others)."""
    stats = library_lip_statistics(library, warp_options=warp_options, progress=progress)
    return None if stats is None else stats.fit(exclude=exclude)
