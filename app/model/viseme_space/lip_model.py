"""The inner lips from the painted dots: a correction of the dot warp learned from the library.

No painted dot sits on the inner lip: the dots of the red lip sit on its outer half, and the
inner lip rolls out as the mouth opens and folds into the contact as the lips press. The RBF warp
(:mod:`app.model.viseme_space.warp`) can only continue the dots' motion there, and it misses in
the same way on every person (measured on the built-in library's ten reference persons, open vowel
AA, train sentences, ``benchmarks/bench_lip_aperture.py``):

* the lower inner lip (FP 2.3) drops 0.4-2.1 mm farther than the warp puts it (about 12 % of the
  jaw drop): the lip everts as the jaw opens, its dots on the vermilion follow the jaw only;
* the upper inner lip (FP 2.2) stays or rises a little while its vermilion moves down, and the
  warp drags it down with its dots and with the lower lip (0.1-1.1 mm; 1.2-3.0 mm on the two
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
different sizes share it. It is fitted **for one dot layout**: the layout's dots are painted (by
their barycentric anchors) on the other reference persons' true skin, warped with their warp,
and the warped lips are compared with the truth. So a person whose beard leaves the middle of the
upper lip without dots gets a correction for exactly that gap (fitted instead on the pooled
persons' own layouts, the worst person reached 0.94x). The fit minimises the expected error
under the tracking noise of the dots (``NOISE_MM`` per axis; :meth:`LipStatistics.fit`), which
on tracked takes doubled what the correction gains over a plain ridge fit. Because it reads the
*warped* lips, it also applies to tracked frames with lost dots (after the reduced warp of the
dots kept). Measured: README, Viseme Space, "The inner lips".

A reference person is never corrected by a fit on its own ground truth: its correction is fitted
on the *other* reference persons, as for a new actor (:class:`LipTrainer` leaves a person out of
the statistics of the layout with its own id).
:func:`app.model.viseme_space.training.library_lip_corrections` does the whole pass over a
library's train sentences for several layouts at once and keeps the results with the library
object; :func:`app.model.viseme_space.training.library_training_data` gathers the same
statistics on the way when it warps every reference person's train sentences anyway.

Units: mm.
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass, field

import numpy as np

LAMBDA = 0.003         # ridge weight, mm^2 per frame (conditioning; the noise term regularises)
NOISE_MM = 0.5         # a tracked dot's 3D noise per axis (the Track stage: median error
#                        0.35 mm, 95th percentile 1.0-1.5 mm on the simulated captures)
_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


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
    """The sums of the fit of one dot layout: ``X^T X``, ``X^T Y`` and the frame count, ``X``
    the warped lips (features), ``Y`` the residual at the targets; ``persons`` whose frames went
    in; and, for the dots' noise, the frame-weighted sums of ``M_f M_f^T`` and ``M_f M_t^T``
    (``M_f``, ``M_t`` the warp's rows at the features and targets, per axis)."""

    features: np.ndarray
    targets: np.ndarray
    xtx: np.ndarray | float = 0.0
    xty: np.ndarray | float = 0.0
    frames: int = 0
    persons: list[str] = field(default_factory=list)
    mff: np.ndarray | float = 0.0
    mft: np.ndarray | float = 0.0

    def add(self, person_id: str, x: np.ndarray, residual: np.ndarray,
            matrix_f: np.ndarray, matrix_t: np.ndarray) -> None:
        """Frames of one person: warped displacements ``x`` (T, f, 3) at the features and the
        true minus warped displacements ``residual`` (T, t, 3) at the targets, mm, made by the
        warp whose rows at the features and targets are ``matrix_f`` (f, K), ``matrix_t``
        (t, K)."""
        a = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
        b = np.asarray(residual, dtype=np.float64).reshape(len(residual), -1)
        self.xtx = self.xtx + a.T @ a
        self.xty = self.xty + a.T @ b
        self.mff = self.mff + len(a) * (matrix_f @ matrix_f.T)
        self.mft = self.mft + len(a) * (matrix_f @ matrix_t.T)
        self.frames += len(a)
        if person_id not in self.persons:
            self.persons.append(person_id)

    def fit(self, lam: float = LAMBDA, noise_mm: float = NOISE_MM) -> LipCorrection | None:
        """The fit; None with fewer than two persons (one person's lips are no model of
        another's).

        The training dots are exact (painted on the true skin), a capture's are not: each dot's
        measured position carries noise of ``noise_mm`` per axis, which reaches the warped lips
        as ``M_f n`` and the residual as ``-M_t n``. The fit minimises the expected error under
        that noise: ``(X^T X + N s^2 M_f M_f^T + lam N I) W = X^T Y - N s^2 M_f M_t^T``
        (Tikhonov regularisation shaped by the warp), so the correction does not amplify what
        the tracker adds to the dots."""
        if len(self.persons) < 2:
            return None
        s2 = float(noise_mm) ** 2
        eye3 = np.eye(3)
        a = self.xtx + s2 * np.kron(self.mff, eye3) + lam * self.frames * np.eye(len(self.xtx))
        b = self.xty - s2 * np.kron(self.mft, eye3)
        return LipCorrection(self.features, self.targets, np.linalg.solve(a, b),
                             tuple(self.persons))


def layout_key(layout) -> str:
    """Fingerprint of a dot layout's anchors (where its dots sit on the template)."""
    h = hashlib.sha1(np.ascontiguousarray(layout.triangles, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(np.round(layout.bary, 9), dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


class LipTrainer:
    """Statistics of several dot layouts from the reference persons' true skin.

    ``layouts`` maps a key (the person the layout belongs to: a reference person id, or an
    actor's id) to a :class:`app.model.head.dot_layout.DotLayout`. :meth:`add` takes one
    reference person's true frames and adds them to every layout but the one keyed by that
    person: the layout's dots painted on this person's true skin (head frame), this person's
    warp of them (:func:`app.model.viseme_space.warp.make_dot_warp` on its neutral face), and the
    truth at the targets.
    """

    def __init__(self, template, layouts: dict, *, warp_options: dict | None = None):
        sets = lip_vertex_sets(template)
        self.template = template
        self.layouts = dict(layouts)
        self.warp_options = dict(warp_options or {})
        self.ok = sets is not None
        if not self.ok:
            return
        self.features, self.targets = sets
        self.rows = np.union1d(self.features, self.targets)
        self.at_f = np.searchsorted(self.rows, self.features)
        self.at_t = np.searchsorted(self.rows, self.targets)
        self.stats = {k: LipStatistics(self.features, self.targets) for k in self.layouts}
        self._tris = template.triangles()
        self._warps: dict = {}         # (person, key) -> (neutral dots, warp rows)

    def add(self, person_id: str, neutral: np.ndarray, skin: np.ndarray) -> None:
        """One reference person's frames: ``neutral`` (n, 3) mm and the true head-frame
        ``skin`` (T, n, 3) mm."""
        from app.model.viseme_space.warp import dot_side, make_dot_warp

        if not self.ok:
            return
        neutral = np.asarray(neutral, dtype=np.float64)
        skin = np.asarray(skin, dtype=np.float64)
        truth = skin[:, self.rows] - neutral[self.rows]
        for key, layout in self.layouts.items():
            if key == person_id:
                continue
            if (person_id, key) not in self._warps:
                nd = layout.positions(neutral, self._tris)
                warp = make_dot_warp(self.template, neutral, nd,
                                     dot_side(self.template, layout), **self.warp_options)
                self._warps[person_id, key] = (nd, warp.matrix[self.rows])
            nd, matrix = self._warps[person_id, key]
            disp = layout.positions(skin, self._tris) - nd                 # (T, K, 3)
            k = disp.shape[1]
            est = (matrix @ np.moveaxis(disp, 1, 0).reshape(k, -1)).reshape(
                len(self.rows), len(skin), 3).transpose(1, 0, 2)            # (T, r, 3)
            self.stats[key].add(person_id, est[:, self.at_f],
                                truth[:, self.at_t] - est[:, self.at_t],
                                matrix[self.at_f], matrix[self.at_t])

    def corrections(self, lam: float = LAMBDA, noise_mm: float = NOISE_MM) -> dict:
        """key -> :class:`LipCorrection` (None where fewer than two persons went in)."""
        if not self.ok:
            return {k: None for k in self.layouts}
        return {k: s.fit(lam, noise_mm) for k, s in self.stats.items()}


def _key(person_key: str, layout, warp_options: dict | None) -> tuple:
    return (str(person_key), layout_key(layout), repr(sorted((warp_options or {}).items())))


def cached_lip_corrections(library, layouts: dict, *, warp_options: dict | None = None
                           ) -> dict | None:
    """The corrections :func:`keep_lip_corrections` kept with ``library`` for every one of
    ``layouts``, or None when any is missing (nothing is computed here)."""
    store = _CACHE.get(library, {})
    keys = {k: _key(k, lay, warp_options) for k, lay in layouts.items()}
    if not all(v in store for v in keys.values()):
        return None
    return {k: store[v] for k, v in keys.items()}


def keep_lip_corrections(library, layouts: dict, corrections: dict, *,
                         warp_options: dict | None = None) -> None:
    """Keep ``corrections`` (key -> LipCorrection or None) of ``layouts`` with ``library``."""
    store = _CACHE.setdefault(library, {})
    for k, lay in layouts.items():
        store[_key(k, lay, warp_options)] = corrections.get(k)
