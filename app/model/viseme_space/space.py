"""Viseme Space (SPEC steps 5-6, paper section V): 16 independent components of speech motion.

Building (:func:`build_viseme_space`, or :func:`fit_viseme_space` on prepared frames):

1. Deformations ``p_ij = shape_ij - neutral_j`` of every frame ``i`` of every reference person
   ``j`` (from the ground-truth dots through the RBF warp by default; see
   :mod:`app.model.viseme_space.training`), as vectors of ``3n`` mm.
2. Centred per person (each person's mean deformation removed, so the modes describe how people
   articulate rather than how their resting mouths differ) and globally: the space's origin
   ``mean`` is the average of the persons' means (each person counts once).
3. PCA keeping 16 components (``explained``: share of the per-person-centred variance; computed
   from each person's own rank-16 factorisation, which keeps all but a negligible part of a
   person's variance, so that refitting on a subset of persons is cheap), whitening
   (every PCA score scaled to unit variance), then FastICA (scikit-learn, negentropy
   approximation ``logcosh``, fixed seed, started from the PCA axes rather than a random
   rotation, so that the result does not depend on the seed) finds the rotation ``R`` of the
   whitened scores that makes them as non-Gaussian as possible.
4. Canonical order and sign, so that two builds are comparable: the components are sorted by the
   displacement energy of their modes (largest first), and each one's sign puts the rest face
   (no deformation) on the negative side, so that positive means moving away from rest ("jaw
   opening" rather than "jaw closing"); a component whose rest coordinate is within 0.1 SD of
   zero is signed so that its frames are skewed to the positive side. Each is named by its most-moved face region and direction
   (:func:`app.model.viseme_space.regions.mode_name`); a component that carries more than half of its
   energy in one person's frames gets that person's id in brackets ("jaw opening (ref06)"):
   ICA happily finds one person's way of moving as a source of its own.

Coordinates are in standard deviations: the whitened ICA sources have unit variance over the
training frames, and ``components[k]`` (n, 3) is the deformation in mm of one SD of coordinate
``k``. ``decode(c) = mean + sum_k c_k components[k]``; ``encode`` is its least-squares inverse
(the unmixing matrix ``R diag(1/sigma) V^T``, exact because the PCA basis ``V`` is orthonormal).

Visemes (:class:`VisemePoint`, :class:`VisemeSet`): each viseme of each reference person is the
mean of the coordinates of its frames around the viseme centres -- in every run of frames that
carry the viseme's label (``Performance.visemes``) within one recording, the frames in the middle
half of the run, at least the one or two central frames -- with the covariance of those frames
(its ellipsoid), shrunk towards the person's pooled within-viseme covariance by
``prior_frames`` pseudo-frames (so a viseme with few frames still gets a sensible ellipsoid).

Units: mm for deformations; Viseme Space coordinates in SD.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from app.errors import UserError
from app.model.common.progress import ProgressFn, report, sub_progress

N_COMPONENTS = 16
PRIOR_FRAMES = 4.0      # shrinkage of a viseme's covariance towards the person's pooled one
COV_FLOOR = 1e-3        # SD^2 added to every covariance's diagonal
MIN_FRAMES = 2          # fewer frames of a viseme than this (per person) is an error
PERSON_SPECIFIC = 0.5   # a component whose energy is over half one person's is named after them


# ----------------------------------------------------------------------------------------- space
@dataclass(eq=False)
class VisemeSpace:
    """The 16-D Viseme Space (see the module docstring).

    ``components`` (16, n, 3) mm per unit coordinate (one SD): the ICA modes in vertex space;
    ``mean`` (n, 3) mm the global mean deformation; ``names`` one human name per component;
    ``unmixing`` (16, 3n) coordinates per mm (``encode``); ``pca_components`` (16, n, 3) mm per
    SD of the whitened PCA scores (the PCA modes, for comparison); ``pca_sd`` (16,) mm, the SD of
    each PCA score; ``explained`` (16,) share of the per-person-centred variance of each PCA
    component; ``rotation`` (16, 16) the ICA rotation of the whitened PCA scores; ``info``:
    persons, sentences, source, seed, timings, figures.
    """

    components: np.ndarray
    mean: np.ndarray
    names: tuple[str, ...]
    unmixing: np.ndarray | None = None
    pca_components: np.ndarray | None = None
    pca_sd: np.ndarray | None = None
    explained: np.ndarray | None = None
    rotation: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.components = np.asarray(self.components, dtype=np.float64)
        self.mean = np.asarray(self.mean, dtype=np.float64)
        k, n, _ = self.components.shape
        if self.mean.shape != (n, 3):
            raise ValueError(f"mean has shape {self.mean.shape}, expected ({n}, 3)")
        self.names = tuple(str(s) for s in self.names)
        if len(self.names) != k:
            raise ValueError(f"{len(self.names)} names for {k} components")
        if self.unmixing is None:
            self.unmixing = np.linalg.pinv(self.components.reshape(k, -1).T)
        self.unmixing = np.asarray(self.unmixing, dtype=np.float64)
        if self.unmixing.shape != (k, 3 * n):
            raise ValueError(f"unmixing has shape {self.unmixing.shape}, expected ({k}, {3 * n})")

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.components.shape[1])

    @property
    def mixing(self) -> np.ndarray:
        """(3n, 16) mm per coordinate: ``deformation = mean + mixing @ coords`` (flattened)."""
        return self.components.reshape(self.n_components, -1).T

    def encode(self, deformation: np.ndarray) -> np.ndarray:
        """(..., n, 3) mm deformation(s) -> (..., 16) coordinates (least squares)."""
        d = np.asarray(deformation, dtype=np.float64)
        if d.shape[-2:] != self.mean.shape:
            raise ValueError(f"deformation of shape {d.shape}; Viseme Space has "
                             f"{self.n_vertices} vertices")
        x = (d - self.mean).reshape(d.shape[:-2] + (-1,))
        return x @ self.unmixing.T

    def decode(self, coords: np.ndarray) -> np.ndarray:
        """(..., 16) coordinates -> (..., n, 3) mm deformation; add it to a neutral face."""
        c = np.asarray(coords, dtype=np.float64)
        if c.shape[-1] != self.n_components:
            raise ValueError(f"coordinates of shape {c.shape}; Viseme Space has "
                             f"{self.n_components} components")
        return self.mean + np.tensordot(c, self.components, axes=([-1], [0]))

    def pca_decode(self, coords: np.ndarray) -> np.ndarray:
        """(..., 16) whitened PCA scores -> (..., n, 3) mm deformation (PCA modes)."""
        c = np.asarray(coords, dtype=np.float64)
        return self.mean + np.tensordot(c, self.pca_components, axes=([-1], [0]))

    def reconstruct(self, deformation: np.ndarray) -> np.ndarray:
        """The deformation(s) projected into Viseme Space and back (mm)."""
        return self.decode(self.encode(deformation))


# ---------------------------------------------------------------------------------------- visemes
@dataclass(eq=False)
class VisemePoint:
    """One viseme in Viseme Space: ``mean`` (16,) SD, ``cov`` (16, 16) SD^2 (its ellipsoid),
    ``n_samples`` the frames it was estimated from."""

    mean: np.ndarray
    cov: np.ndarray
    n_samples: int

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=np.float64)
        self.cov = np.asarray(self.cov, dtype=np.float64)
        self.n_samples = int(self.n_samples)

    def radius(self, direction: np.ndarray) -> float:
        """The ellipsoid's radius (SD) along a (16,) direction: ``(d^T S^-1 d)^(-1/2)``, ``d``
        normalised."""
        d = np.asarray(direction, dtype=np.float64)
        d = d / max(np.linalg.norm(d), 1e-300)
        return float(1.0 / np.sqrt(d @ np.linalg.solve(self.cov, d)))


@dataclass(eq=False)
class VisemeSet:
    """The visemes of every reference person: ``persons[person_id][viseme] -> VisemePoint``."""

    persons: dict[str, dict[str, VisemePoint]]

    @property
    def person_ids(self) -> list[str]:
        return list(self.persons)

    def viseme_names(self) -> list[str]:
        """Visemes every person has (in inventory order when they come from the inventory)."""
        from app.model.speech.transcription import viseme_inventory

        common = set.intersection(*(set(v) for v in self.persons.values())) if self.persons \
            else set()
        inv = [v for v in viseme_inventory() if v in common]
        return inv + sorted(common - set(inv))

    def personalise(self, weights: dict[str, float]) -> dict[str, VisemePoint]:
        """Visemes of a novel face: ``mean = sum_j w_j * mean_j`` with its Face Space weights
        ``w_j`` (``app.model.face_space.space.affine_projection`` onto the reference persons' neutral
        faces; they sum to one and may be negative).

        The covariance is the convex mixture ``sum_j a_j cov_j`` with ``a_j = |w_j| / sum_k
        |w_k|``: a plain weighted sum with a negative weight could lose positive definiteness,
        and ``sum_j w_j^2 cov_j`` (the spread of a weighted mean of independent estimates) would
        shrink the ellipsoids far below any person's observed spread. ``n_samples`` is the
        ``a``-weighted mean sample count. Persons not in ``weights`` weigh zero; an unknown
        person is an error. Only visemes every weighted person has are returned.
        """
        w = {str(k): float(v) for k, v in weights.items()}
        unknown = [k for k in w if k not in self.persons]
        if unknown:
            raise UserError(f"no visemes for person(s) {unknown}; this Viseme Space has "
                            f"{self.person_ids}")
        if not w or not np.isfinite(list(w.values())).all():
            raise UserError("personalising needs finite Face Space weights")
        used = [k for k, v in w.items() if v != 0.0]
        total_abs = sum(abs(w[k]) for k in used)
        if not used or total_abs == 0:
            raise UserError("all Face Space weights are zero")
        names = set.intersection(*(set(self.persons[k]) for k in used))
        out = {}
        for name in [v for v in self.viseme_names() if v in names] or sorted(names):
            pts = [self.persons[k][name] for k in used]
            mean = sum(w[k] * p.mean for k, p in zip(used, pts))
            a = [abs(w[k]) / total_abs for k in used]
            cov = sum(ai * p.cov for ai, p in zip(a, pts))
            n = int(round(sum(ai * p.n_samples for ai, p in zip(a, pts))))
            out[name] = VisemePoint(mean, cov, n)
        return out

    def copy_from(self, person_id: str) -> dict[str, VisemePoint]:
        """One reference person's visemes, to put on another face (for comparison)."""
        if person_id not in self.persons:
            raise UserError(f"no visemes for person {person_id!r}; this Viseme Space has "
                            f"{self.person_ids}")
        return {k: VisemePoint(v.mean.copy(), v.cov.copy(), v.n_samples)
                for k, v in self.persons[person_id].items()}


def viseme_frames(visemes: list[str], takes: np.ndarray) -> dict[str, np.ndarray]:
    """Frame indices used for each viseme: in every run of one label within one take, the frames
    ``i`` with ``|i - centre| <= max(0.5, (length - 1) / 4)`` (the middle half of the run, at
    least its central frame or two)."""
    lab = list(visemes)
    tk = np.asarray(takes)
    out: dict[str, list[int]] = {}
    start = 0
    for i in range(1, len(lab) + 1):
        if i == len(lab) or lab[i] != lab[start] or tk[i] != tk[start]:
            length = i - start
            c = start + 0.5 * (length - 1)
            half = max(0.5, 0.25 * (length - 1))
            idx = [j for j in range(start, i) if abs(j - c) <= half + 1e-9]
            out.setdefault(lab[start], []).extend(idx)
            start = i
    return {k: np.asarray(v, dtype=np.int64) for k, v in out.items()}


def viseme_points(coords: np.ndarray, visemes: list[str], takes: np.ndarray, *,
                  names: list[str] | None = None, min_frames: int = MIN_FRAMES,
                  prior_frames: float = PRIOR_FRAMES, person: str = "",
                  missing: str = "error") -> dict[str, VisemePoint]:
    """The viseme points of one person from its frames' (T, 16) coordinates.

    ``names``: the visemes wanted (default: the 20 of the inventory). A viseme with fewer than
    ``min_frames`` frames is an error naming it (``missing="skip"``: it is left out instead).
    """
    from app.model.speech.transcription import viseme_inventory

    names = list(names) if names is not None else viseme_inventory()
    frames = viseme_frames(visemes, takes)
    c = np.asarray(coords, dtype=np.float64)
    few = [v for v in names if len(frames.get(v, ())) < min_frames]
    if few and missing == "error":
        counts = ", ".join(f"{v} ({len(frames.get(v, ()))})" for v in few)
        raise UserError(f"person {person}: too few frames (under {min_frames}) of the visemes "
                        f"{counts}; record sentences that contain them")
    use = [v for v in names if v not in few]
    if not use:
        raise UserError(f"person {person}: no viseme has {min_frames} frames or more")
    k = c.shape[1]
    dev = np.concatenate([c[frames[v]] - c[frames[v]].mean(axis=0) for v in use])
    pooled = dev.T @ dev / max(len(dev) - len(use), 1)
    out = {}
    for v in use:
        x = c[frames[v]]
        m = len(x)
        s = (x - x.mean(axis=0)).T @ (x - x.mean(axis=0)) / m
        cov = (m * s + prior_frames * pooled) / (m + prior_frames) + COV_FLOOR * np.eye(k)
        out[v] = VisemePoint(x.mean(axis=0), cov, m)
    return out


# -------------------------------------------------------------------------------------- building
def _canonical(coords: np.ndarray, components: np.ndarray, rest: np.ndarray):
    """Order by mode energy (descending); sign so that the rest face (no deformation, (k,)
    coordinates ``rest``) lies on the negative side, i.e. positive means moving away from rest
    (when the rest face is within 0.1 SD of the origin: positive skewness of the frames)."""
    energy = np.sum(components.reshape(len(components), -1) ** 2, axis=1)
    order = np.argsort(-energy, kind="stable")
    c = coords[:, order]
    skew = np.mean((c - c.mean(0)) ** 3, axis=0)
    r = rest[order]
    sign = np.where(np.abs(r) >= 0.1, -np.sign(r), np.where(skew < 0, -1.0, 1.0))
    return order, sign


PERSON_RANK = 16        # rank of each person's own factorisation (their frames' variance kept)


def _person_factors(d) -> tuple[np.ndarray, None, np.ndarray, float]:
    """``(mean (3n,) mm, None, S V^T (r, 3n), centred sum of squares mm^2)`` of one person's
    frames: a randomized SVD of rank :data:`PERSON_RANK` of the person-centred deformations,
    kept on the :class:`PersonFrames` object (a leave-one-out evaluation refits many subsets)."""
    from sklearn.utils.extmath import randomized_svd

    key = (PERSON_RANK, d.deformations.shape)
    cached = getattr(d, "_factors", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    x = d.deformations.reshape(d.n_frames, -1)
    m = x.mean(axis=0, dtype=np.float64)
    xc = x - m.astype(np.float32)
    ss = sum(float(np.sum(np.square(xc[i:i + 1024], dtype=np.float64)))
             for i in range(0, len(xc), 1024))
    r = int(min(PERSON_RANK, len(xc) - 1, xc.shape[1]))
    if len(xc) <= 200:                     # few frames: the exact SVD is cheap
        _, s, vt = np.linalg.svd(xc.astype(np.float64), full_matrices=False)
        s, vt = s[:r], vt[:r]
    else:                                  # a numerical approximation: its own fixed seed
        _, s, vt = randomized_svd(xc, r, n_oversamples=10, n_iter=3, random_state=0)
    out = (m, None, (s[:, None] * vt).astype(np.float64), ss)
    d._factors = (key, out)
    return out


ICA_MAX_ITER = 400


def _fast_ica(white: np.ndarray, k: int, seed: int):
    """FastICA on the whitened scores, started from the PCA axes (not a random rotation, so that
    the weak components, whose rotation the data pin down least, come out the same in every
    build); when that start does not converge, from a random rotation drawn with ``seed``."""
    import warnings

    from sklearn.decomposition import FastICA
    from sklearn.exceptions import ConvergenceWarning

    starts = [np.eye(k), np.linalg.qr(np.random.default_rng(seed).normal(size=(k, k)))[0]]
    best = None
    for w_init in starts:
        ica = FastICA(whiten=False, fun="logcosh", max_iter=ICA_MAX_ITER, tol=1e-5,
                      random_state=seed, w_init=w_init)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            ica.fit(white)
        if ica.n_iter_ < ICA_MAX_ITER:
            return ica
        best = best or ica
    return best


def one_blas_thread():
    """Context: numpy/scipy's BLAS on one thread. The products here are small enough that a
    second thread gains little, and on a shared, loaded machine the threads' contention made
    them up to ten times slower (measured: a rank-16 SVD of 914 x 7215, 0.19 s on one thread,
    2.6 s on two at load 12)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def fit_viseme_space(data: list, template, *, n_components: int = N_COMPONENTS, seed: int = 0,
                     progress: ProgressFn | None = None, min_frames: int = MIN_FRAMES,
                     missing: str = "error", info: dict | None = None
                     ) -> tuple[VisemeSpace, VisemeSet]:
    """Viseme Space and the visemes from prepared frames (``list[PersonFrames]``).

    ``template`` gives the face regions for naming the modes. Raises :class:`UserError` naming
    the person or viseme when the data cannot build a space; nothing is returned half built.
    """
    with one_blas_thread():
        return _fit(data, template, n_components=n_components, seed=seed, progress=progress,
                    min_frames=min_frames, missing=missing, info=info)


def _fit(data, template, *, n_components, seed, progress, min_frames, missing, info):
    from app.model.viseme_space.regions import face_regions, mode_name, unique_names

    t0 = time.perf_counter()
    if len(data) < 2:
        raise UserError(f"Viseme Space needs at least 2 reference persons, got {len(data)}")
    n = template.n_vertices
    for d in data:
        d.check(n)
    total_frames = sum(d.n_frames for d in data)
    if total_frames < 4 * n_components:
        raise UserError(f"only {total_frames} frames: too few for {n_components} components")
    report(progress, 0.0, "PCA")
    factors = []
    for i, d in enumerate(data):
        factors.append(_person_factors(d))
        report(progress, 0.5 * (i + 1) / len(data), f"PCA: {d.person_id}")
    person_means = [f[0] for f in factors]
    mean = np.mean(person_means, axis=0)
    total_var = sum(f[3] for f in factors) / total_frames
    # the pooled PCA from the persons' own (near-exact) low-rank factors X_j ~ U_j S_j V_j^T:
    # X^T X ~ sum_j V_j S_j^2 V_j^T, the Gram matrix of the stacked S_j V_j^T
    stacked = np.vstack([f[2] for f in factors])                          # (sum r_j, 3n)
    evals, evecs = np.linalg.eigh(stacked @ stacked.T)
    top = np.argsort(-evals)[:n_components]
    vt = (evecs[:, top].T @ stacked) / np.sqrt(np.maximum(evals[top], 1e-300))[:, None]
    pu, _, pw = np.linalg.svd(vt, full_matrices=False)
    vt = pu @ pw                                    # orthonormal rows (rounding removed)
    v32 = vt.T.astype(np.float32)
    scores = np.vstack([d.deformations.reshape(d.n_frames, -1) @ v32 - (f[0] @ vt.T)
                        for d, f in zip(data, factors)]).astype(np.float64)   # (N, k), exact
    sd = np.sqrt(np.mean(scores ** 2, axis=0))
    explained = sd ** 2 / total_var
    white = scores / sd
    report(progress, 0.6, "ICA")
    ica = _fast_ica(white, n_components, seed)
    r = np.asarray(ica.components_, dtype=np.float64)                     # sources = white @ r.T
    u, _, wt = np.linalg.svd(r)
    r = u @ wt                                                             # exactly orthogonal
    pca_modes = (vt * sd[:, None]).reshape(n_components, n, 3)
    ica_modes = (r @ (vt * sd[:, None])).reshape(n_components, n, 3)      # mm per SD
    coords = white @ r.T
    rest = -(r @ (vt / sd[:, None])) @ mean                                # encode(0)
    order, sign = _canonical(coords, ica_modes, rest)
    r = r[order] * sign[:, None]
    ica_modes = ica_modes[order] * sign[:, None, None]
    coords = coords[:, order] * sign
    unmixing = r @ (vt / sd[:, None])                                      # (k, 3n)
    regions = face_regions(template)
    base = template.vertices
    names = [mode_name(mode, regions, base, template) for mode in ica_modes]
    # a component that one person's frames carry most of is that person's way of moving
    share = np.zeros((len(data), n_components))
    row = 0
    for i, d in enumerate(data):
        share[i] = np.sum(coords[row:row + d.n_frames] ** 2, axis=0)
        row += d.n_frames
    share /= np.maximum(share.sum(axis=0, keepdims=True), 1e-300)
    names = unique_names([f"{nm} ({data[int(np.argmax(share[:, k]))].person_id})"
                          if share[:, k].max() > PERSON_SPECIFIC else nm
                          for k, nm in enumerate(names)])
    report(progress, 0.8, "visemes")
    # coordinates of the training frames: per-person centring is undone (global origin)
    vis = {}
    row = 0
    for d, m in zip(data, person_means):
        c = coords[row:row + d.n_frames] + (m - mean) @ unmixing.T
        row += d.n_frames
        vis[d.person_id] = viseme_points(c, d.visemes, d.takes, min_frames=min_frames,
                                         person=d.person_id, missing=missing)
    space = VisemeSpace(components=ica_modes, mean=mean.reshape(n, 3), names=names,
                        unmixing=unmixing, pca_components=pca_modes, pca_sd=sd,
                        explained=explained, rotation=r,
                        info={**(info or {}), "persons": [d.person_id for d in data],
                              "frames": int(total_frames), "seed": int(seed),
                              "variance_explained": float(explained.sum()),
                              "ica_iterations": int(ica.n_iter_),
                              "ica_converged": bool(ica.n_iter_ < ICA_MAX_ITER),
                              "person_factor_kept": float(
                                  sum(float(np.sum(f[2] ** 2)) for f in factors)
                                  / max(sum(f[3] for f in factors), 1e-300)),
                              "person_share": np.round(share, 4).tolist(),
                              "fit_seconds": round(time.perf_counter() - t0, 3)})
    report(progress, 1.0, f"{n_components} components, {float(explained.sum()) * 100:.1f}% "
                          "of the variance")
    return space, VisemeSet(vis)


def build_viseme_space(library, *, persons=None, sentences="train", seed: int = 0,
                       progress: ProgressFn | None = None, source: str = "dots",
                       n_components: int = N_COMPONENTS, min_frames: int = MIN_FRAMES,
                       missing: str = "error", warp_errors=None, cache_frames: bool = False
                       ) -> tuple[VisemeSpace, VisemeSet]:
    """Build Viseme Space and the reference persons' visemes from the library (see the module
    docstring).

    ``persons``: reference person ids (None: all of them); ``sentences``: ``"train"`` (held-out
    sentences are never used to build anything) or a list of ids; ``source``: ``"dots"`` (the
    ground-truth 3D dots through the RBF warp) or ``"skin"`` (the ground-truth skin);
    ``missing="skip"`` leaves out visemes with fewer than ``min_frames`` frames instead of
    failing (for small test libraries); ``warp_errors``: a
    :class:`app.model.viseme_space.training.WarpErrors` that collects the warp's errors;
    ``cache_frames=True`` keeps each person's training frames with the library object, so that
    building again on a subset of the persons (leave one out) costs about a second instead of
    re-simulating and re-warping every frame.
    The callback ``progress`` may raise :class:`app.errors.Cancelled`.
    """
    from app.model.viseme_space.training import library_training_data

    t0 = time.perf_counter()
    with one_blas_thread():
        data = library_training_data(library, persons=persons, sentences=sentences,
                                     source=source, progress=sub_progress(progress, 0.0, 0.75),
                                     warp_errors=warp_errors, cache=cache_frames)
    t_data = time.perf_counter() - t0
    sent = sentences if isinstance(sentences, str) else list(sentences)
    space, vis = fit_viseme_space(
        data, library.template, n_components=n_components, seed=seed,
        progress=sub_progress(progress, 0.75, 1.0), min_frames=min_frames, missing=missing,
        info={"source": source, "sentences": sent, "library_seed": int(library.seed),
              "template": library.template_name, "data_seconds": round(t_data, 3)})
    space.info["build_seconds"] = round(time.perf_counter() - t0, 3)
    return space, vis


__all__ = ["VisemeSpace", "VisemePoint", "VisemeSet", "build_viseme_space", "fit_viseme_space",
           "viseme_points", "viseme_frames"]


# ------------------------------------------------------------------------------------ characters
def face_space_weights(reference_neutrals: np.ndarray, person_ids: list[str], neutral: np.ndarray,
                       *, vertices: np.ndarray | None = None) -> dict[str, float]:
    """Face Space weights of a face (n, 3) mm on the reference persons' neutral faces
    (P, n, 3): the affine projection (:func:`app.model.face_space.space.affine_projection`), fitted
    on ``vertices`` (e.g. the template's ``face`` region). They sum to one."""
    from app.model.face_space.space import affine_projection

    refs = np.asarray(reference_neutrals, dtype=np.float64)
    if len(person_ids) != refs.shape[0]:
        raise ValueError(f"{len(person_ids)} person ids for {refs.shape[0]} neutral faces")
    try:
        proj = affine_projection(refs, np.asarray(neutral, dtype=np.float64), vertices=vertices)
    except ValueError as err:
        raise UserError(f"the character's face does not fit the reference persons: {err}") \
            from None
    return {pid: float(w) for pid, w in zip(person_ids, proj.weights)}


def viseme_skin(space: VisemeSpace, point, neutral: np.ndarray) -> np.ndarray:
    """(n, 3) mm: a viseme (a :class:`VisemePoint` or (16,) coordinates) decoded onto a neutral
    face of the same topology."""
    coords = point.mean if isinstance(point, VisemePoint) else np.asarray(point, dtype=np.float64)
    return np.asarray(neutral, dtype=np.float64) + space.decode(coords)
