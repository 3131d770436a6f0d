"""A character: one face on the template topology, ready to speak (SPEC steps 3 and 6).

A :class:`Character` carries its face as a full :class:`~app.model.head.template.Template` (skin as
``template.vertices``, the separate parts and jaw pivots moved to fit that skin, its texture),
the Face Space projection ``weights`` on the reference persons (which drive its personalised
visemes) and, when it was designed in Face Space, its ``coefficients`` there.

Characters are built from a reference-library person (:func:`character_from_person`), from any
skin on the template topology (:func:`character_from_skin`: parts and jaw pivots follow the skin
by a smooth warp), or decoded from Face Space (:mod:`app.model.face_space.space`). They are stored in
the project by :mod:`app.io.project.characters`.

Units: millimetres; axes as the template (x to the person's left, y up, z forward).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace

import numpy as np

from app.model.face_space.space import AffineProjection, affine_projection
from app.model.head.template import Template

#: Allowed character names: letters, digits, space, ``_ . -``; 1..60 characters, no leading space.
NAME_RE = re.compile(r"^[A-Za-z0-9_.\-][A-Za-z0-9_. \-]{0,59}$")
WEIGHT_SUM_TOLERANCE = 1e-6


def check_name(name: object) -> str | None:
    """None when ``name`` is a valid character name, else what is wrong with it."""
    if not isinstance(name, str) or not name:
        return "a character name is a non-empty string"
    if not NAME_RE.match(name) or name != name.strip():
        return (f"character name {name!r} may only use letters, digits, spaces and _ . - "
                "(1 to 60 characters, no leading or trailing space)")
    return None


def check_weights(weights: object) -> str | None:
    """None when ``weights`` is a dict person id -> finite float summing to one (or None)."""
    if weights is None:
        return None
    if not isinstance(weights, dict) or not weights:
        return "weights must be a non-empty mapping of person id to weight"
    vals = []
    for k, v in weights.items():
        if not isinstance(k, str) or not k:
            return f"weight key {k!r} is not a person id"
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            return f"weight of {k} is not a number ({v!r})"
        if not np.isfinite(float(v)):
            return f"weight of {k} is not finite ({v})"
        vals.append(float(v))
    total = float(np.sum(vals))
    if abs(total - 1.0) > WEIGHT_SUM_TOLERANCE:
        return f"weights sum to {total:.9g}, not 1"
    return None


@dataclass(eq=False)
class Character:
    """A named face on the template topology.

    ``template`` the face: ``template.vertices`` (n, 3) mm the neutral skin, ``template.parts``
    and ``template.jaw`` fitted to it, ``template.texture`` (h, w, 3) uint8 or None;
    ``weights`` Face Space projection weights on the reference persons keyed by person id
    (``"ref03"``), summing to one, or None when not projected yet; ``coefficients`` (k,) its
    Face Space coordinates when designed there (shape coefficients first, then texture ones;
    ``meta["n_shape"]`` says where the split is), else None; ``source`` where it came from.
    """

    name: str
    template: Template
    weights: dict[str, float] | None = None
    coefficients: np.ndarray | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        problem = check_name(self.name)
        if problem:
            raise ValueError(problem)
        if self.weights is not None:
            self.weights = {str(k): float(v) for k, v in self.weights.items()}
            problem = check_weights(self.weights)
            if problem:
                raise ValueError(f"character {self.name}: {problem}")
        if self.coefficients is not None:
            self.coefficients = np.asarray(self.coefficients, dtype=np.float64).reshape(-1)
            if not np.all(np.isfinite(self.coefficients)):
                raise ValueError(f"character {self.name}: coefficients contain NaN or "
                                 "infinite values")

    @property
    def skin(self) -> np.ndarray:
        """(n, 3) mm, the neutral skin."""
        return self.template.vertices

    def weight_vector(self, person_ids: list[str]) -> np.ndarray:
        """(N,) weights in the order of ``person_ids`` (KeyError names a missing person)."""
        if self.weights is None:
            raise ValueError(f"character {self.name} has no projection weights yet")
        missing = [p for p in person_ids if p not in self.weights]
        if missing:
            raise KeyError(f"character {self.name} has no weight for {missing}")
        return np.array([self.weights[p] for p in person_ids], dtype=np.float64)


# ------------------------------------------------------------------------------ parts follow
def _control_vertices(template: Template, count: int = 600) -> np.ndarray:
    """About ``count`` skin vertices spread over the head (a regular stride plus every feature
    point): the centres of the warp that carries the parts along."""
    n = template.n_vertices
    step = max(1, n // count)
    idx = set(range(0, n, step)) | set(template.feature_points.values())
    used = np.unique(template.faces.reshape(-1))
    return np.array(sorted(idx & set(used.tolist())) or sorted(idx), dtype=np.int64)


def follow_skin(template: Template, skin: np.ndarray, points: np.ndarray, *,
                smoothing: float = 1.0) -> np.ndarray:
    """``points`` (m, 3) mm moved by the smooth space warp that takes the template's skin to
    ``skin`` (n, 3): a thin-plate radial basis function interpolation of the skin displacement
    at a spread of control vertices (``smoothing`` mm^2 regularisation). Eyes, teeth, tongue
    and the jaw pivots placed by it follow the face's proportions."""
    from scipy.interpolate import RBFInterpolator

    src = np.asarray(template.vertices, dtype=np.float64)
    dst = np.asarray(skin, dtype=np.float64)
    if dst.shape != src.shape:
        raise ValueError(f"skin has shape {dst.shape}, the template {src.shape}: not the "
                         "template topology")
    ctrl = _control_vertices(template)
    rbf = RBFInterpolator(src[ctrl], dst[ctrl] - src[ctrl], kernel="thin_plate_spline",
                          smoothing=smoothing, degree=1)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p + rbf(p)


def template_with_skin(template: Template, skin: np.ndarray, *, name: str | None = None,
                       texture: np.ndarray | None = None, parts: dict[str, np.ndarray] | None = None,
                       jaw_pivots: np.ndarray | None = None, source: str = "") -> Template:
    """A copy of ``template`` with skin ``skin`` (n, 3) mm; parts and jaw pivots given
    (``parts`` name -> (k, 3), ``jaw_pivots`` (2, 3) left, right) or else warped along with the
    skin by :func:`follow_skin`; ``texture`` (h, w, 3) uint8 or the template's."""
    skin = np.array(skin, dtype=np.float64)
    if skin.shape != template.vertices.shape:
        raise ValueError(f"skin has {skin.shape[0] if skin.ndim == 2 else '?'} vertices, the "
                         f"template {template.n_vertices}: not the template topology")
    if not np.all(np.isfinite(skin)):
        raise ValueError("skin contains NaN or infinite coordinates")
    given = dict(parts or {})
    need = [n for n in template.parts if n not in given]
    pivots = None if jaw_pivots is None else np.asarray(jaw_pivots, dtype=np.float64).reshape(2, 3)
    if need or pivots is None:
        stack = [template.parts[n].vertices for n in need]
        stack.append(np.stack([template.jaw.pivot_left, template.jaw.pivot_right]))
        moved = follow_skin(template, skin, np.concatenate(stack))
        k = 0
        for n in need:
            m = template.parts[n].vertices.shape[0]
            given[n] = moved[k:k + m]
            k += m
        if pivots is None:
            pivots = moved[k:k + 2]
    new_parts = {}
    for n, part in template.parts.items():
        v = np.array(given[n], dtype=np.float64)
        if v.shape != part.vertices.shape:
            raise ValueError(f"part {n} has shape {v.shape}, the template's {part.vertices.shape}")
        new_parts[n] = replace(part, vertices=v)
    jaw = replace(template.jaw, pivot_left=pivots[0].copy(), pivot_right=pivots[1].copy())
    return replace(template, name=name or template.name, vertices=skin, parts=new_parts, jaw=jaw,
                   texture=template.texture if texture is None else np.asarray(texture, np.uint8),
                   source=source or template.source)


# ------------------------------------------------------------------------------ constructors
def reference_shapes(library) -> tuple[list[str], np.ndarray]:
    """(ids, (N, n, 3) mm skins) of the library's reference persons."""
    refs = library.references
    if not refs:
        raise ValueError("the library has no reference persons to project onto")
    return [p.id for p in refs], np.stack([p.shape for p in refs])


def project_onto_references(library, skin: np.ndarray) -> tuple[dict[str, float],
                                                                 AffineProjection]:
    """Affine projection of ``skin`` (n, 3) mm onto the library's reference persons: (weights
    keyed by person id, the full :class:`AffineProjection` with the per-vertex residual)."""
    ids, refs = reference_shapes(library)
    proj = affine_projection(refs, skin)
    return dict(zip(ids, (float(w) for w in proj.weights))), proj


def character_from_person(library, person_id: str, *, name: str | None = None) -> Character:
    """The library person ``person_id`` as a character: skin, parts, jaw pivots and texture
    from :meth:`Library.person_template`; weights from :func:`affine_projection` onto the
    library's reference persons (a reference person gets weight 1 on itself, exactly)."""
    person = library.person(person_id)
    t = library.person_template(person_id)
    if person.is_reference:
        weights = {p.id: (1.0 if p.id == person.id else 0.0) for p in library.references}
    else:
        weights, _ = project_onto_references(library, person.shape)
    return Character(name=name or person.id, template=t, weights=weights, coefficients=None,
                     source=f"reference library person {person.id}",
                     meta={"gender": float(person.gender), "age": float(person.age),
                           "roundness": float(person.roundness)})


def character_from_skin(library, skin: np.ndarray, name: str, *, texture: np.ndarray | None = None,
                        source: str = "", coefficients: np.ndarray | None = None,
                        parts: dict[str, np.ndarray] | None = None,
                        jaw_pivots: np.ndarray | None = None, meta: dict | None = None
                        ) -> Character:
    """A character from any skin (n, 3) mm on the library's template topology (a designed face,
    a remeshed scan): parts and jaw pivots given or warped along with the skin, weights from the
    affine projection onto the reference persons."""
    t = template_with_skin(library.template, skin, name=f"{library.template.name}:{name}",
                           texture=texture, parts=parts, jaw_pivots=jaw_pivots,
                           source=source or f"character {name}")
    weights, proj = project_onto_references(library, t.vertices)
    m = dict(meta or {})
    m.setdefault("projection_rms_mm", proj.rms)
    return Character(name=name, template=t, weights=weights, coefficients=coefficients,
                     source=source, meta=m)
