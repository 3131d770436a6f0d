"""Face Space (SPEC step 3): faces of one template topology as points of a linear space.

* :func:`affine_projection`: a novel face approximated by the best affine combination
  ``sum_j w_j * reference_j`` of the reference persons (``sum_j w_j = 1``); the personalised
  visemes (SPEC step 6) use these weights.
* :class:`FaceSpace` (:func:`build_face_space`): PCA of the registered faces of a population
  (:class:`FacePopulation`), shape and texture separately (Blanz & Vetter 1999). The shape
  vector of a face is its skin, every part and the two jaw pivots, so a decoded face keeps its
  eyes, teeth and jaw hinge fitted to its skin. Coefficients are in standard deviations of
  their component. High-level attributes (gender, age, roundness; listed as data in
  ``resources/face_space/attributes.json``) are directions learned from the labels by one joint
  regression in PCA coordinates, with predictors chosen so that moving along one attribute
  leaves the predicted value of every other attribute unchanged.

Units: millimetres (shapes are ``(n, 3)`` arrays on the template's skin vertices), texture grey
levels 0..255, ages in years, gender 0 (female) .. 1 (male).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from app.errors import UserError
from app.model.common.progress import ProgressFn, report

ATTRIBUTES_PATH = (Path(__file__).resolve().parents[3] / "resources" / "face_space"
                   / "attributes.json")
VARIANCE_TARGET = 0.98


@dataclass(eq=False)
class AffineProjection:
    """The result of :func:`affine_projection`.

    ``weights`` (N,) sum to one; ``approximation`` (n, 3) mm, ``sum_j weights[j] * ref_j``;
    ``residual`` (n,) mm, per-vertex distance from the face to its approximation; ``rank`` the
    dimension of the affine hull of the reference faces (N - 1 when they are in general
    position; smaller when the hull is degenerate, and then the weights are the solution closest
    to uniform, the one of minimum norm).
    """

    weights: np.ndarray
    approximation: np.ndarray
    residual: np.ndarray
    rank: int

    @property
    def rms(self) -> float:
        """Root mean square of the per-vertex residual, mm."""
        return float(np.sqrt(np.mean(self.residual ** 2)))


def affine_projection(references: np.ndarray, shape: np.ndarray, *,
                      vertices: np.ndarray | None = None, rcond: float = 1e-9) -> AffineProjection:
    """Orthogonal projection of ``shape`` onto the affine hull of ``references``.

    ``references`` (N, n, 3) mm, the reference persons' faces on one topology; ``shape`` (n, 3)
    mm, the novel face; ``vertices`` optional (k,) indices: fit on these vertices only (e.g. the
    face without the back of the head), while the approximation and residual cover all ``n``.
    Least squares through the SVD of the centred references: singular values below ``rcond``
    times the largest are treated as zero, which gives the minimum-norm weights on a degenerate
    hull (two identical references share their weight equally).
    """
    refs = np.asarray(references, dtype=np.float64)
    x = np.asarray(shape, dtype=np.float64)
    if refs.ndim != 3 or refs.shape[2] != 3 or refs.shape[0] < 1:
        raise ValueError(f"references must have shape (N, n, 3), got {refs.shape}")
    if x.shape != refs.shape[1:]:
        raise ValueError(f"the face has {x.shape[0] if x.ndim else 0} vertices, the references "
                         f"{refs.shape[1]}: they are not on the same topology")
    if not (np.all(np.isfinite(refs)) and np.all(np.isfinite(x))):
        raise ValueError("the faces contain NaN or infinite coordinates")
    n_ref = refs.shape[0]
    sel = slice(None) if vertices is None else np.asarray(vertices, dtype=np.int64)
    a_mat = refs[:, sel].reshape(n_ref, -1)
    mean = a_mat.mean(axis=0)
    d = (a_mat - mean).T                                          # (3k, N), columns sum to 0
    b = x[sel].reshape(-1) - mean
    u, s, vt = np.linalg.svd(d, full_matrices=False)
    keep = s > rcond * (s[0] if s.size and s[0] > 0 else 1.0)
    rank = int(np.count_nonzero(keep))
    coef = vt[keep].T @ ((u[:, keep].T @ b) / s[keep]) if rank else np.zeros(n_ref)
    # coef is orthogonal to the null space, which holds the all-ones vector, so it sums to zero
    weights = 1.0 / n_ref + coef - coef.mean()
    approx = np.tensordot(weights, refs, axes=1)
    residual = np.linalg.norm(x - approx, axis=1)
    return AffineProjection(weights=weights, approximation=approx, residual=residual, rank=rank)


# ------------------------------------------------------------------------------------ attributes
@dataclass(frozen=True)
class AttributeSpec:
    """One high-level slider (from ``resources/face_space/attributes.json``): ``name`` the
    person label it is learned from, ``label`` shown to users, ``unit`` of the label ("years"),
    ``low``/``high`` the words at the two ends. A slider spans the population's labels
    (:meth:`FaceSpace.label_range`), not a fixed number of SD: beyond them the model
    extrapolates."""

    name: str
    label: str
    unit: str = ""
    low: str = ""
    high: str = ""
    description: str = ""

    @classmethod
    def from_dict(cls, d: dict) -> AttributeSpec:
        """From a stored dict; keys it does not know (``range_sd`` of older files) are left
        out."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def load_attribute_specs(path: str | Path | None = None) -> list[AttributeSpec]:
    """The attribute list (default: the built-in one)."""
    from app.errors import InputFileError, read_json_file

    path = Path(path) if path is not None else ATTRIBUTES_PATH
    doc = read_json_file(path)
    items = doc.get("attributes") if isinstance(doc, dict) else None
    if not isinstance(items, list) or not items:
        raise InputFileError(path, "expected a non-empty list", field="attributes")
    out = []
    for i, d in enumerate(items):
        try:
            out.append(AttributeSpec(name=str(d["name"]), label=str(d.get("label", d["name"])),
                                     unit=str(d.get("unit", "")), low=str(d.get("low", "")),
                                     high=str(d.get("high", "")),
                                     description=str(d.get("description", ""))))
        except (KeyError, TypeError, ValueError) as err:
            raise InputFileError(path, f"malformed attribute: {err}",
                                 field=f"attributes[{i}]") from None
    return out


@dataclass(eq=False)
class Attribute:
    """A learned attribute of one linear space. ``mean``/``sd`` of the label over the
    population (label units); ``direction`` (k,) coefficient change per label unit (the partial
    effect with the other labels held, from the joint regression); ``predictor`` (k,) with
    ``predict(c) = mean + predictor @ c``; ``predictor @ direction_j`` is 1 for this attribute
    and 0 for every other one (:func:`learn_attributes`)."""

    spec: AttributeSpec
    mean: float
    sd: float
    direction: np.ndarray
    predictor: np.ndarray

    @property
    def name(self) -> str:
        return self.spec.name

    def predict(self, coefficients: np.ndarray) -> float:
        """The label value (label units) the model assigns to a coefficient vector."""
        c = np.asarray(coefficients, dtype=np.float64)
        return float(self.mean + self.predictor @ c[: self.predictor.size])

    def to_sd(self, value: float) -> float:
        return (float(value) - self.mean) / self.sd

    def from_sd(self, sd: float) -> float:
        return self.mean + float(sd) * self.sd


def learn_attributes(coefficients: np.ndarray, labels: dict[str, np.ndarray],
                     specs: list[AttributeSpec], ids: list[str] | None = None
                     ) -> dict[str, Attribute]:
    """Attribute directions from labelled faces (``coefficients`` (n, k), ``labels`` name ->
    (n,) label values; NaN = unlabelled).

    One joint least-squares regression ``C = (L - mean) B`` of the coefficients on all labels
    (Blanz & Vetter's labelled regression, done jointly so that correlated labels, e.g. age and
    gender, do not leak into each other's direction); the predictors are the rows of the
    pseudo-inverse of ``B``, so moving by ``t`` label units along one direction changes that
    attribute's prediction by ``t`` and every other one's by exactly 0.
    """
    c = np.asarray(coefficients, dtype=np.float64)
    n = c.shape[0]
    names = [s.name for s in specs]
    for s in specs:
        if s.name not in labels:
            raise UserError(f"the population has no '{s.name}' labels (attributes need every "
                            f"face labelled; labels present: {sorted(labels)})")
        v = np.asarray(labels[s.name], dtype=np.float64)
        if v.shape != (n,):
            raise UserError(f"'{s.name}' labels: {v.size} values for {n} faces")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            who = [ids[i] for i in bad] if ids else [str(i) for i in bad]
            raise UserError(f"{bad.size} face(s) have no '{s.name}' label ({', '.join(who[:8])}"
                            f"{', ...' if bad.size > 8 else ''}): label them or leave them out")
    if n < len(specs) + 1 or c.shape[1] < len(specs):
        raise UserError(f"learning {len(specs)} attributes needs at least {len(specs) + 1} "
                        f"labelled faces and {len(specs)} components; the population has {n} "
                        f"faces and {c.shape[1]} components")
    lab = np.column_stack([np.asarray(labels[nm], dtype=np.float64) for nm in names])  # (n, m)
    mean = lab.mean(axis=0)
    sd = lab.std(axis=0, ddof=1)
    for nm, s in zip(names, sd):
        if not s > 0:
            raise UserError(f"every face has the same '{nm}' label: no direction to learn")
    lc = lab - mean
    b, *_ = np.linalg.lstsq(lc, c, rcond=None)                    # (m, k): directions as rows
    pred = np.linalg.pinv(b.T)                                      # (m, k): pred @ b.T = I
    if not np.allclose(pred @ b.T, np.eye(len(specs)), atol=1e-6):
        raise UserError(f"the labels {names} are not independent in this population (one is "
                        "a combination of the others): leave one out")
    return {nm: Attribute(spec=s, mean=float(mean[j]), sd=float(sd[j]), direction=b[j].copy(),
                          predictor=pred[j].copy())
            for j, (nm, s) in enumerate(zip(names, specs))}


# ---------------------------------------------------------------------------------- linear space
@dataclass(eq=False)
class LinearSpace:
    """A PCA space of vectors of dimension ``d``: ``x = mean + (c * sd) @ components``.

    ``mean`` (d,); ``components`` (k, d) orthonormal rows; ``sd`` (k,) standard deviation of each
    component over the population (the unit of a coefficient); ``explained`` (k,) share of the
    total variance each component explains; ``attributes`` learned directions.
    """

    mean: np.ndarray
    components: np.ndarray
    sd: np.ndarray
    explained: np.ndarray
    attributes: dict[str, Attribute] = field(default_factory=dict)

    @property
    def n_components(self) -> int:
        return int(self.sd.size)

    def components_for(self, share: float = VARIANCE_TARGET) -> int:
        """How many leading components keep ``share`` of the variance."""
        cum = np.cumsum(self.explained)
        return int(min(self.n_components, np.searchsorted(cum, share - 1e-12) + 1))

    def decode(self, coefficients: np.ndarray) -> np.ndarray:
        """(d,) vector of a coefficient vector (k,) (shorter: the rest are 0)."""
        c = np.asarray(coefficients, dtype=np.float64).reshape(-1)
        k = min(c.size, self.n_components)
        return self.mean + (c[:k] * self.sd[:k]) @ self.components[:k]

    def encode(self, x: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(k,) coefficients of a vector ``x`` (d,): orthogonal projection; with ``rows`` (r,)
        only those entries of ``x`` are known (``x`` then has r entries) and the coefficients
        are the least-squares fit on them."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if rows is None:
            return ((x - self.mean) @ self.components.T) / self.sd
        a = self.components[:, rows].T * self.sd                       # (r, k)
        sol, *_ = np.linalg.lstsq(a, x - self.mean[rows], rcond=None)
        return sol

    def set_attribute(self, coefficients: np.ndarray, name: str, value: float) -> np.ndarray:
        """Coefficients moved along attribute ``name`` until it predicts ``value`` (label
        units); the other attributes' predictions do not change."""
        a = self.attributes[name]
        c = np.array(coefficients, dtype=np.float64)
        return c + (float(value) - a.predict(c)) * a.direction


def fit_pca(data: np.ndarray, n_components: int | None = None, *, what: str = "faces"
            ) -> LinearSpace:
    """PCA of ``data`` (n, d) (scikit-learn ``PCA``): all components with non-zero variance
    (at most n - 1), or ``n_components`` (UserError when the population is too small)."""
    from sklearn.decomposition import PCA

    x = np.asarray(data)
    n = x.shape[0]
    if n < 2:
        raise UserError(f"a Face Space needs at least 2 {what}, the population has {n}")
    k_max = n - 1
    if n_components is not None:
        if n_components < 1:
            raise UserError(f"the number of components must be at least 1, not {n_components}")
        if n_components > k_max:
            raise UserError(f"{n_components} components requested, but {n} {what} give at most "
                            f"{k_max} (add faces or ask for fewer components)")
    k = n_components or k_max
    pca = PCA(n_components=k, svd_solver="full")
    pca.fit(x)
    var = np.asarray(pca.explained_variance_, dtype=np.float64)
    keep = var > 1e-12 * max(float(var[0]), 1e-300)
    if n_components is not None and not np.all(keep):
        raise UserError(f"the {what} span only {int(keep.sum())} independent directions, "
                        f"fewer than the {n_components} components requested")
    total = float(np.sum(np.var(x, axis=0, ddof=1)))
    return LinearSpace(mean=np.asarray(pca.mean_, dtype=x.dtype if x.dtype == np.float32
                                       else np.float64),
                       components=np.asarray(pca.components_[keep], dtype=x.dtype
                                             if x.dtype == np.float32 else np.float64),
                       sd=np.sqrt(var[keep]), explained=var[keep] / total)


# ---------------------------------------------------------------------------------- population
def resize_texture(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) uint8 image resampled to ``size`` (h, w): block means for whole-number
    reductions, bilinear otherwise."""
    img = np.asarray(image)
    h, w = int(size[0]), int(size[1])
    if img.shape[:2] == (h, w):
        return img.astype(np.uint8, copy=False)
    hi, wi = img.shape[:2]
    if hi % h == 0 and wi % w == 0:
        fy, fx = hi // h, wi // w
        out = img.reshape(h, fy, w, fx, -1).astype(np.float32).mean(axis=(1, 3))
    else:
        from scipy.ndimage import zoom

        out = zoom(img.astype(np.float32), (h / hi, w / wi, 1), order=1)[:h, :w]
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


@dataclass(eq=False)
class FacePopulation:
    """Registered faces of one template topology, the input of :func:`build_face_space`.

    ``ids`` (n,) face ids; ``shapes`` (n, d) float64 mm, each face's skin, parts and jaw pivots
    flattened in the order of ``layout`` (``[(name, n_points)]``: "skin", every part, then
    "jaw_pivots" with 2 points); ``textures`` (n, h, w, 3) uint8 or None; ``labels`` name ->
    (n,) values (NaN: unlabelled); ``reference_ids`` the reference persons (in the population).
    """

    template: object
    ids: list[str]
    shapes: np.ndarray
    layout: list[tuple[str, int]]
    textures: np.ndarray | None
    labels: dict[str, np.ndarray]
    reference_ids: list[str]
    source: str = ""

    def __post_init__(self) -> None:
        self.shapes = np.asarray(self.shapes, dtype=np.float64)
        n = len(self.ids)
        d = 3 * sum(k for _, k in self.layout)
        if self.shapes.shape != (n, d):
            raise ValueError(f"shapes must have shape {(n, d)}, got {self.shapes.shape}")
        if self.textures is not None and self.textures.shape[0] != n:
            raise ValueError(f"{self.textures.shape[0]} textures for {n} faces")
        if not np.all(np.isfinite(self.shapes)):
            bad = np.flatnonzero(~np.all(np.isfinite(self.shapes), axis=1))
            raise UserError(f"faces {[self.ids[i] for i in bad]} contain NaN coordinates")
        missing = [r for r in self.reference_ids if r not in self.ids]
        if missing:
            raise ValueError(f"reference persons {missing} are not in the population")

    @property
    def n_faces(self) -> int:
        return len(self.ids)

    def skins(self) -> np.ndarray:
        """(n, n_skin, 3) mm, the skins."""
        n_skin = self.layout[0][1]
        return self.shapes[:, : 3 * n_skin].reshape(self.n_faces, n_skin, 3)

    def subset(self, keep: list[int]) -> FacePopulation:
        """The faces at indices ``keep`` (reference persons not kept are dropped)."""
        ids = [self.ids[i] for i in keep]
        return FacePopulation(
            template=self.template, ids=ids, shapes=self.shapes[keep], layout=self.layout,
            textures=None if self.textures is None else self.textures[keep],
            labels={k: np.asarray(v)[keep] for k, v in self.labels.items()},
            reference_ids=[r for r in self.reference_ids if r in ids], source=self.source)


def shape_layout(template) -> list[tuple[str, int]]:
    """``[("skin", n), (part, k), ..., ("jaw_pivots", 2)]`` of a template's shape vector."""
    return ([("skin", template.n_vertices)]
            + [(n, p.vertices.shape[0]) for n, p in template.parts.items()]
            + [("jaw_pivots", 2)])


def shape_vector(t) -> np.ndarray:
    """(d,) the shape vector of a face template (skin, parts, jaw pivots; see
    :func:`shape_layout`)."""
    return np.concatenate([t.vertices.reshape(-1)]
                          + [p.vertices.reshape(-1) for p in t.parts.values()]
                          + [t.jaw.pivot_left, t.jaw.pivot_right])


def population_from_library(library, *, texture_size: int | None = 256,
                            persons: list[str] | None = None,
                            progress: ProgressFn | None = None) -> FacePopulation:
    """Every face of a reference library (or the ``persons`` listed) as a population: skins,
    parts and jaw pivots from :meth:`Library.person_template`, textures resampled to
    ``texture_size`` square (None: no texture space), labels gender, age, roundness."""
    people = [library.person(p) for p in persons] if persons else list(library.persons)
    shapes, textures = [], []
    for i, p in enumerate(people):
        t = library.person_template(p.id)
        shapes.append(shape_vector(t))
        if texture_size:
            textures.append(resize_texture(p.texture, (texture_size, texture_size)))
        report(progress, (i + 1) / len(people), f"face {i + 1}/{len(people)}: {p.id}")
    labels = {"gender": np.array([p.gender for p in people], dtype=float),
              "age": np.array([p.age for p in people], dtype=float),
              "roundness": np.array([p.roundness for p in people], dtype=float)}
    return FacePopulation(template=library.template, ids=[p.id for p in people],
                          shapes=np.stack(shapes), layout=shape_layout(library.template),
                          textures=np.stack(textures) if textures else None, labels=labels,
                          reference_ids=[p.id for p in people if p.is_reference],
                          source=f"reference library on {library.template_name}")


# ------------------------------------------------------------------------------------ the space
@dataclass(eq=False)
class FaceSpace:
    """Shape and texture PCA of a population, with attributes and the reference persons.

    ``shape`` the space of shape vectors (mm; layout ``layout``, see :func:`shape_layout`);
    ``texture`` the space of (h, w, 3) textures flattened (grey levels; ``texture_size`` (h, w)),
    or None; ``ids`` the population, ``coefficients`` / ``texture_coefficients`` (n, k) their
    coordinates; ``reference_ids`` and ``reference_skins`` (N, n_skin, 3) mm the persons novel
    faces are projected onto.
    """

    template: object
    ids: list[str]
    layout: list[tuple[str, int]]
    shape: LinearSpace
    texture: LinearSpace | None
    texture_size: tuple[int, int] | None
    coefficients: np.ndarray
    texture_coefficients: np.ndarray | None
    reference_ids: list[str]
    reference_skins: np.ndarray
    labels: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    build_seconds: float = 0.0
    template_ref: dict = field(default_factory=lambda: {"kind": "builtin"})

    def __post_init__(self) -> None:
        n_skin = self.layout[0][1]
        self._n_skin = n_skin
        # the skin block of the basis, pre-scaled and contiguous: the live-drag fast path
        self._skin_mean = np.ascontiguousarray(self.shape.mean[: 3 * n_skin])
        self._skin_basis = np.ascontiguousarray(
            self.shape.components[:, : 3 * n_skin] * self.shape.sd[:, None])
        # the whole shape basis pre-scaled in float32: live previews read half the memory
        self._live_mean = self.shape.mean.astype(np.float32)
        self._live_basis = np.ascontiguousarray(
            (self.shape.components * self.shape.sd[:, None]).astype(np.float32))

    # ---------------------------------------------------------------- sizes
    @property
    def n_shape(self) -> int:
        return self.shape.n_components

    @property
    def n_texture(self) -> int:
        return 0 if self.texture is None else self.texture.n_components

    @property
    def attribute_names(self) -> list[str]:
        return list(self.shape.attributes)

    def label_range(self, name: str) -> tuple[float, float] | None:
        """(lowest, highest) value of label ``name`` over the population (label units: years
        for age), what an attribute slider may span without extrapolating; None without such
        labels."""
        lab = np.asarray(self.labels.get(name, []), dtype=np.float64).reshape(-1)
        lab = lab[np.isfinite(lab)]
        return (float(lab.min()), float(lab.max())) if lab.size else None

    def summary(self) -> dict:
        """Figures users care about: faces, components, how many keep 98 % of the variance."""
        out = {"faces": len(self.ids), "reference_persons": len(self.reference_ids),
               "skin_vertices": self._n_skin,
               "shape_vertices": int(sum(k for _, k in self.layout)),
               "shape_components": self.n_shape,
               "shape_components_98": self.shape.components_for(VARIANCE_TARGET),
               "shape_sd_mm_first": float(self.shape.sd[0] / np.sqrt(self._n_skin)),
               "attributes": self.attribute_names, "build_s": round(self.build_seconds, 3)}
        if self.texture is not None:
            out["texture_size"] = list(self.texture_size)
            out["texture_components"] = self.n_texture
            out["texture_components_98"] = self.texture.components_for(VARIANCE_TARGET)
        return out

    # ---------------------------------------------------------------- decoding
    def _coef(self, c: np.ndarray | None, k: int) -> np.ndarray:
        out = np.zeros(k)
        if c is not None:
            c = np.asarray(c, dtype=np.float64).reshape(-1)
            if not np.all(np.isfinite(c)):
                raise UserError("Face Space coefficients contain NaN or infinite values")
            out[: min(k, c.size)] = c[:k]
        return out

    def skin(self, coefficients: np.ndarray | None) -> np.ndarray:
        """(n_skin, 3) mm skin of shape coefficients (k,) (the fast path for live sliders)."""
        c = self._coef(coefficients, self.n_shape)
        return (self._skin_mean + np.einsum("k,kd->d", c, self._skin_basis)).reshape(
            self._n_skin, 3)

    def shape_parts(self, coefficients: np.ndarray | None) -> dict[str, np.ndarray]:
        """Every block of the decoded shape: ``{"skin": (n, 3), part: (k, 3), "jaw_pivots":
        (2, 3)}`` mm."""
        v = self.shape.decode(self._coef(coefficients, self.n_shape))
        out, i = {}, 0
        for name, k in self.layout:
            out[name] = v[3 * i: 3 * (i + k)].reshape(k, 3)
            i += k
        return out

    def live_blocks(self, coefficients: np.ndarray | None) -> dict[str, np.ndarray]:
        """:meth:`shape_parts` in float32 (about 1e-5 mm from it): the fast path for a slider
        being dragged; characters are decoded with :meth:`shape_parts`."""
        c = self._coef(coefficients, self.n_shape).astype(np.float32)
        # einsum, not BLAS: a (k,) x (k, d) product is too small to gain from BLAS threads, and
        # on a loaded machine their hand-over costs milliseconds (ICT: 23 ms median vs 0.6 ms)
        v = self._live_mean + np.einsum("k,kd->d", c, self._live_basis)
        out, i = {}, 0
        for name, k in self.layout:
            out[name] = v[3 * i: 3 * (i + k)].reshape(k, 3)
            i += k
        return out

    def texture_image(self, coefficients: np.ndarray | None) -> np.ndarray | None:
        """(h, w, 3) uint8 texture of texture coefficients, or None without a texture space."""
        if self.texture is None:
            return None
        x = self.texture.decode(self._coef(coefficients, self.n_texture))
        h, w = self.texture_size
        return np.clip(np.rint(x), 0, 255).astype(np.uint8).reshape(h, w, 3)

    # ---------------------------------------------------------------- encoding
    def person_coefficients(self, face_id: str) -> tuple[np.ndarray, np.ndarray | None]:
        """(shape, texture) coefficients of a face of the population."""
        try:
            i = self.ids.index(face_id)
        except ValueError:
            raise KeyError(f"no face {face_id!r} in the Face Space population") from None
        tex = None if self.texture_coefficients is None else self.texture_coefficients[i].copy()
        return self.coefficients[i].copy(), tex

    def encode(self, face_template, *, use_parts: bool = False
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """(shape, texture) coefficients of any face on the topology (a template or character
        template): the least-squares fit of the space to its skin (``use_parts``: to its skin,
        parts and jaw pivots, when they have the space's layout), and the projection of its
        texture (resampled to the space's texture size). Parts placed by another warp do not
        pull the fit when ``use_parts`` is False (the default)."""
        t = face_template
        if t.n_vertices != self._n_skin:
            raise UserError(f"the face has {t.n_vertices} skin vertices, the Face Space "
                            f"{self._n_skin}: another topology")
        if not np.all(np.isfinite(t.vertices)):
            raise UserError("the face has NaN or infinite coordinates")
        have = {n: p.vertices.shape[0] for n, p in t.parts.items()}
        if use_parts and all(have.get(n) == k for n, k in self.layout[1:-1]):
            cs = self.shape.encode(np.concatenate(
                [t.vertices.reshape(-1)]
                + [t.parts[n].vertices.reshape(-1) for n, _ in self.layout[1:-1]]
                + [t.jaw.pivot_left, t.jaw.pivot_right]))
        else:
            cs = self.shape.encode(t.vertices.reshape(-1), rows=np.arange(3 * self._n_skin))
        ct = None
        if self.texture is not None and t.texture is not None:
            img = resize_texture(t.texture, self.texture_size)
            ct = self.texture.encode(img.reshape(-1).astype(np.float64))
        elif self.texture is not None:
            ct = np.zeros(self.n_texture)
        return cs, ct

    def random(self, seed: int, scale: float = 1.0, clip: float = 2.5
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """A random face: every coefficient drawn from N(0, scale^2), cut at +-clip SD."""
        rng = np.random.default_rng(seed)
        cs = np.clip(rng.normal(0.0, scale, self.n_shape), -clip, clip)
        ct = (np.clip(rng.normal(0.0, scale, self.n_texture), -clip, clip)
              if self.texture is not None else None)
        return cs, ct

    # ---------------------------------------------------------------- attributes
    def attribute_value(self, name: str, coefficients: np.ndarray, *, texture: bool = False
                        ) -> float:
        """The label value an attribute predicts for shape (or texture) coefficients."""
        space = self.texture if texture else self.shape
        return space.attributes[name].predict(self._coef(
            coefficients, self.n_texture if texture else self.n_shape))

    def with_attribute(self, coefficients: np.ndarray, name: str, value: float, *,
                       texture: bool = False) -> np.ndarray:
        """Coefficients moved so that attribute ``name`` predicts ``value`` (label units: years
        for age), the other attributes unchanged."""
        space = self.texture if texture else self.shape
        if space is None:
            raise UserError("this Face Space has no texture")
        if name not in space.attributes:
            raise UserError(f"no attribute {name!r}; the Face Space has "
                            f"{', '.join(space.attributes) or 'none'}")
        k = self.n_texture if texture else self.n_shape
        return space.set_attribute(self._coef(coefficients, k), name, value)

    def attribute_sweep(self, name: str, low: float | None = None, high: float | None = None,
                        coefficients: np.ndarray | None = None) -> np.ndarray:
        """(n_skin, 3) mm, how the skin moves when attribute ``name`` goes from ``low`` to
        ``high`` (label units; default: the population's lowest and highest label) on the face
        of ``coefficients`` (default: the average face). The same for every face: the move is
        linear."""
        span = self.label_range(name)
        if span is None and (low is None or high is None):
            raise UserError(f"the Face Space has no '{name}' labels to take the range from")
        lo = span[0] if low is None else float(low)
        hi = span[1] if high is None else float(high)
        c = self._coef(coefficients, self.n_shape)
        return (self.skin(self.with_attribute(c, name, hi))
                - self.skin(self.with_attribute(c, name, lo)))

    # ---------------------------------------------------------------- projection, characters
    def project(self, skin: np.ndarray) -> tuple[dict[str, float], AffineProjection]:
        """Affine projection of a skin (n_skin, 3) mm onto the reference persons: (weights keyed
        by person id, the projection with the per-vertex residual in mm)."""
        if not self.reference_ids:
            raise UserError("the Face Space population has no reference persons to project onto")
        p = affine_projection(self.reference_skins, skin)
        return dict(zip(self.reference_ids, (float(w) for w in p.weights))), p

    def character(self, name: str, shape_coefficients: np.ndarray | None,
                  texture_coefficients: np.ndarray | None = None, *, source: str = ""):
        """A :class:`~app.model.face_space.character.Character` decoded from coefficients: skin, parts,
        jaw pivots and texture from the space, weights from the projection."""
        from app.model.face_space.character import Character, template_with_skin

        cs = self._coef(shape_coefficients, self.n_shape)
        ct = self._coef(texture_coefficients, self.n_texture) if self.texture is not None \
            else np.zeros(0)
        blocks = self.shape_parts(cs)
        parts = {n: blocks[n] for n, _ in self.layout[1:-1]}
        tex = self.texture_image(ct)
        t = template_with_skin(self.template, blocks["skin"], name=f"{self.template.name}:{name}",
                               texture=tex, parts=parts, jaw_pivots=blocks["jaw_pivots"],
                               source=source or f"designed in Face Space ({self.source})")
        weights, proj = self.project(t.vertices)
        meta = {"n_shape": int(cs.size), "projection_rms_mm": proj.rms,
                **{f"{a}": self.attribute_value(a, cs) for a in self.attribute_names}}
        return Character(name=name, template=t, weights=weights,
                         coefficients=np.concatenate([cs, ct]),
                         source=source or "designed in Face Space", meta=meta)

    def split_coefficients(self, coefficients: np.ndarray, n_shape: int | None = None
                           ) -> tuple[np.ndarray, np.ndarray | None]:
        """A character's stored coefficients (shape then texture) as (shape, texture)."""
        c = np.asarray(coefficients, dtype=np.float64).reshape(-1)
        k = self.n_shape if n_shape is None else int(n_shape)
        if k != self.n_shape or c.size != self.n_shape + self.n_texture:
            raise UserError(f"{c.size} coefficients do not fit this Face Space "
                            f"({self.n_shape} shape + {self.n_texture} texture)")
        return c[:k].copy(), (c[k:].copy() if self.texture is not None else None)


def build_face_space(population: FacePopulation, *, n_components: int | None = None,
                     n_texture_components: int | None = None,
                     attributes: list[AttributeSpec] | None = None,
                     progress: ProgressFn | None = None) -> FaceSpace:
    """PCA of the population's shapes and textures, attributes learned from its labels.

    ``n_components`` / ``n_texture_components``: how many to keep (default: all with non-zero
    variance, at most n_faces - 1). Raises :class:`UserError` for a population smaller than the
    components asked for, or labels missing on some faces.
    """
    t0 = time.perf_counter()
    pop = population
    specs = attributes if attributes is not None else load_attribute_specs()
    report(progress, 0.05, "shape PCA")
    shape = fit_pca(pop.shapes, n_components, what="faces")
    cs = np.stack([shape.encode(x) for x in pop.shapes])
    shape.attributes = learn_attributes(cs, pop.labels, specs, pop.ids)
    texture = ct = None
    size = None
    if pop.textures is not None:
        report(progress, 0.4, "texture PCA")
        size = tuple(int(s) for s in pop.textures.shape[1:3])
        tex = pop.textures.reshape(pop.n_faces, -1).astype(np.float32)
        texture = fit_pca(tex, n_texture_components, what="textures")
        ct = ((tex - texture.mean) @ texture.components.T).astype(np.float64) / texture.sd
        texture.attributes = learn_attributes(ct, pop.labels, specs, pop.ids)
    report(progress, 0.95, "reference persons")
    ref_idx = [pop.ids.index(r) for r in pop.reference_ids]
    space = FaceSpace(template=pop.template, ids=list(pop.ids), layout=list(pop.layout),
                      shape=shape, texture=texture, texture_size=size, coefficients=cs,
                      texture_coefficients=ct, reference_ids=list(pop.reference_ids),
                      reference_skins=pop.skins()[ref_idx].copy(),
                      labels={k: np.asarray(v, dtype=float) for k, v in pop.labels.items()},
                      source=pop.source, build_seconds=time.perf_counter() - t0)
    report(progress, 1.0, f"{space.n_shape} shape components, {space.n_texture} texture")
    return space


def attributes_json(specs: list[AttributeSpec]) -> str:
    """The attribute list as JSON text (the format of ``attributes.json``)."""
    return json.dumps({"format": "viseme-studio-face-attributes", "format_version": 1,
                       "attributes": [s.__dict__ for s in specs]}, indent=2)
