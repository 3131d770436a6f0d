"""The built-in reference library: a simulated capture studio with ground truth (issue 3).

A :class:`Library` holds a population of labelled faces (:class:`Person`; the first
``n_reference`` are the *reference persons* who also speak), the prompt sentences
(:class:`Sentence`, with time-stamped phones, split into ``"train"`` and ``"heldout"``), and the
template they live on. It is stored compactly (seeds, coefficients, styles, timings; see
:mod:`app.io.library_io` and ``docs/library.md``); shapes are rebuilt from the coefficients on
load, textures and performances are derived on demand.

:func:`simulate_performance` is the ground truth of a reading: articulatory curves from
:mod:`app.model.studio.articulation` (Cohen-Massaro coarticulation, per-person style, per-token
variation), mapped to the skin by the library's action rig (:mod:`app.model.studio.actions`), plus a
small rigid head motion. The product's own animation model is *not* used here.

Two shape models share the code: ``"anatomy"`` (the built-in template, anatomical fields of
:mod:`app.model.studio.population`) and ``"identity-modes"`` (a linear morphable model such as the ICT
Face Model's 100 identity modes; see :class:`IdentityModel`).

Units: mm, seconds, radians. Axes: x to the person's left, y up, z forward.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.common.progress import ProgressFn, report
from app.model.studio import population as pop
from app.model.studio.actions import ActionRig, TemplateRig, posed_tongue
from app.model.studio.articulation import (
    PARAMETERS,
    ArticulationTable,
    Style,
    articulate,
    head_motion,
    load_articulation_table,
    normalise_phone,
    sample_style,
)

PROMPTS_PATH = Path(__file__).resolve().parents[3] / "resources" / "library" / "prompts.json"
SIL = "SIL"


# ------------------------------------------------------------------------------------ sentences
@dataclass
class Sentence:
    """One prompt sentence. ``phones``: ``[(ARPAbet label or "SIL", start s, end s)]`` covering
    ``[0, duration]``; ``words``: ``[(word, start, end)]``; ``split``: "train" (for building
    Viseme Space) or "heldout" (evaluation only); ``sets``: e.g. ``["default"]``, ``["small"]``."""

    id: str
    text: str
    split: str
    phones: list[tuple[str, float, float]]
    words: list[tuple[str, float, float]] = field(default_factory=list)
    sets: list[str] = field(default_factory=lambda: ["default"])

    @property
    def duration(self) -> float:
        return float(self.phones[-1][2]) if self.phones else 0.0

    def phoneme_track(self):
        """The sentence as an :class:`app.model.speech.phonemes.PhonemeTrack`."""
        from app.model.speech.phonemes import Phone, PhonemeTrack, Word

        return PhonemeTrack([Phone(lab, s, e) for lab, s, e in self.phones],
                            words=[Word(w, s, e) for w, s, e in self.words],
                            source=f"reference library prompt {self.id}")

    def to_json(self) -> dict:
        return {"id": self.id, "text": self.text, "split": self.split, "sets": list(self.sets),
                "phones": [[lab, round(float(s), 4), round(float(e), 4)] for lab, s, e in self.phones],
                "words": [[w, round(float(s), 4), round(float(e), 4)] for w, s, e in self.words]}

    @classmethod
    def from_json(cls, d: dict, path: Path | str = "<prompts>", where: str = "sentences") -> Sentence:
        try:
            sid, text, split = str(d["id"]), str(d["text"]), str(d["split"])
            phones = [(str(lab), float(s), float(e)) for lab, s, e in d["phones"]]
            words = [(str(w), float(s), float(e)) for w, s, e in d.get("words", [])]
            sets = [str(s) for s in d.get("sets", ["default"])]
        except (KeyError, TypeError, ValueError) as err:
            raise InputFileError(path, f"malformed sentence: {err}", field=where) from err
        if split not in ("train", "heldout"):
            raise InputFileError(path, f"split must be 'train' or 'heldout', not {split!r}",
                                 field=f"{where}.split")
        if not phones:
            raise InputFileError(path, "no phones", field=f"{where}.phones")
        prev = 0.0
        for i, (lab, s, e) in enumerate(phones):
            if not e > s or s < prev - 1e-6:
                raise InputFileError(path, f"phone {i + 1} ({lab} {s}-{e} s) is empty, unsorted "
                                     "or overlaps the one before", field=f"{where}.phones")
            prev = e
        return cls(sid, text, split, phones, words, sets)


def load_prompts(path: str | Path | None = None) -> list[Sentence]:
    """The prompt sentences with their timings (default ``resources/library/prompts.json``)."""
    path = Path(path) if path is not None else PROMPTS_PATH
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        items = data["sentences"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise InputFileError(path, f"cannot read prompts: {err}") from err
    out = [Sentence.from_json(d, path, f"sentences[{i}]") for i, d in enumerate(items)]
    ids = [s.id for s in out]
    if len(set(ids)) != len(ids):
        raise InputFileError(path, "duplicate sentence ids", field="sentences")
    return out


# ------------------------------------------------------------------------------ duration model
#: Inherent phone durations (ms), after the rule-based duration model of Klatt (1979) as used in
#: MITalk; diphthongs are long, lax vowels short, stops include their closure.
INHERENT_MS: dict[str, float] = {
    "AA": 240, "AE": 230, "AH": 140, "AO": 240, "AW": 260, "AY": 250, "EH": 150, "ER": 180,
    "EY": 190, "IH": 135, "IY": 155, "OW": 220, "OY": 280, "UH": 160, "UW": 210,
    "B": 85, "CH": 120, "D": 75, "DH": 50, "F": 100, "G": 80, "HH": 80, "JH": 100, "K": 90,
    "L": 80, "M": 70, "N": 60, "NG": 95, "P": 90, "R": 80, "S": 105, "SH": 105, "T": 75,
    "TH": 90, "V": 60, "W": 80, "Y": 80, "Z": 75, "ZH": 90,
}
VOWELS = frozenset({"AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY",
                    "UH", "UW"})


def phone_timings(words: list[tuple[str, list[str]]], *, rate: float = 0.85,
                  pause_after: set[int] | None = None, lead: float = 0.35, tail: float = 0.35,
                  pause: float = 0.2) -> tuple[list[tuple[str, float, float]],
                                               list[tuple[str, float, float]]]:
    """Phone and word timings of a sentence from its pronunciations (a duration model).

    ``words``: ``[(word, ["DH", "AH0", ...])]`` with CMUdict stress digits. Rules: inherent
    duration x ``rate``; unstressed vowels x 0.6; the last syllable of a phrase (before a pause
    or the end) x 1.4; consonants next to another consonant in the word x 0.8; function words
    (one syllable, unstressed) x 0.85; minimum 35 ms. Silence ``SIL`` of ``lead`` / ``tail`` s
    around the sentence and ``pause`` s after the word indices in ``pause_after``.
    Returns ``(phones, words)`` as ``[(label, start, end)]`` lists (s, rounded to 0.1 ms).
    """
    pause_after = pause_after or set()
    phones: list[tuple[str, float, float]] = []
    wout: list[tuple[str, float, float]] = []
    t = 0.0
    if lead > 0:
        phones.append((SIL, 0.0, lead))
        t = lead
    n = len(words)
    for wi, (word, pron) in enumerate(words):
        labels = [p.rstrip("012") for p in pron]
        stress = [p[-1] if p[-1] in "012" else "" for p in pron]
        phrase_end = wi == n - 1 or wi in pause_after
        vowel_idx = [i for i, lab in enumerate(labels) if lab in VOWELS]
        last_v = vowel_idx[-1] if vowel_idx else len(labels)
        function_word = len(vowel_idx) == 1 and stress[vowel_idx[0]] == "0"
        w0 = t
        for i, lab in enumerate(labels):
            if lab not in INHERENT_MS:
                raise ValueError(f"word {word!r}: unknown phone {pron[i]!r}")
            d = INHERENT_MS[lab] * rate
            if lab in VOWELS:
                if stress[i] == "0":
                    d *= 0.6
            else:
                cluster = (i > 0 and labels[i - 1] not in VOWELS) or (
                    i + 1 < len(labels) and labels[i + 1] not in VOWELS)
                if cluster:
                    d *= 0.8
            if phrase_end and i >= last_v:
                d *= 1.4
            if function_word:
                d *= 0.85
            d = max(d, 35.0) / 1000.0
            phones.append((lab, round(t, 4), round(t + d, 4)))
            t = round(t + d, 4)
        wout.append((word, round(w0, 4), round(t, 4)))
        if wi in pause_after and wi != n - 1:
            phones.append((SIL, t, round(t + pause, 4)))
            t = round(t + pause, 4)
    if tail > 0:
        phones.append((SIL, t, round(t + tail, 4)))
    return phones, wout


def split_words(text: str) -> tuple[list[str], set[int]]:
    """Lower-case words of ``text`` and the indices of words followed by a comma/semicolon."""
    tokens = re.findall(r"[A-Za-z']+|[,;:]", text)
    words: list[str] = []
    pauses: set[int] = set()
    for tok in tokens:
        if tok in ",;:":
            if words:
                pauses.add(len(words) - 1)
        else:
            words.append(tok.lower())
    return words, pauses


# ---------------------------------------------------------------------------------- shape models
class AnatomyModel:
    """Faces on a template by anatomical fields (:mod:`app.model.studio.population`)."""

    kind = "anatomy"

    def __init__(self, template):
        self.template = template
        self.basis = pop.field_basis(template)
        self._bump_pool = pop.left_face_vertices(template)
        self._part_basis = {name: pop.field_basis(template, p.vertices)
                            for name, p in template.parts.items()}

    def sample(self, rng: np.random.Generator, gender: float, age: float) -> dict:
        fp = pop.sample_face(rng, self.template.n_vertices, gender=gender, age=age,
                             face_vertices=self._bump_pool)
        return {"coefficients": fp.coefficients, "bumps": fp.bumps, "roundness": fp.roundness,
                "texture": fp.texture}

    def _params(self, person: Person) -> pop.FaceParams:
        return pop.FaceParams(gender=person.gender, age=person.age, roundness=person.roundness,
                              coefficients=person.coefficients, bumps=person.bumps,
                              texture=person.texture_params)

    def shape(self, person: Person) -> np.ndarray:
        return pop.face_shape(self.template, self._params(person), self.basis)

    def parts(self, person: Person) -> dict[str, np.ndarray]:
        fp = self._params(person)
        return {name: pop.warp_points(self.template, fp, p.vertices, self._part_basis[name])
                for name, p in self.template.parts.items()}

    def warp(self, person: Person, points: np.ndarray) -> np.ndarray:
        return pop.warp_points(self.template, self._params(person), points)


class IdentityModel:
    """Faces of a linear morphable model: ``shape = template skin + coefficients @ modes``.

    ``modes`` (M, n, 3) mm identity offsets on the template's skin vertices (e.g. the ICT Face
    Model's 100 identity modes, unit-variance coefficients); ``part_modes`` the same for the parts.
    Gender, age and roundness shift the coefficients along the directions that best reproduce the
    anatomical gender/age/roundness fields (:func:`population.label_directions_in_modes`).
    """

    kind = "identity-modes"

    def __init__(self, template, modes: np.ndarray, part_modes: dict[str, np.ndarray] | None = None,
                 *, individual_sd: float = 0.8):
        self.template = template
        self.modes = np.asarray(modes, dtype=np.float64)
        self.part_modes = part_modes or {}
        self.individual_sd = float(individual_sd)
        self.directions = pop.label_directions_in_modes(template, self.modes)

    def sample(self, rng: np.random.Generator, gender: float, age: float) -> dict:
        roundness = float(np.clip(rng.normal(0.0, 1.0), -2.2, 2.2))
        coef = pop.ict_coefficients(rng, gender, age, self.directions,
                                    n_modes=self.modes.shape[0], roundness=roundness,
                                    individual_sd=self.individual_sd)
        tex = pop.sample_texture_params(rng, gender=gender, age=age)
        return {"coefficients": coef, "bumps": np.zeros((0, 4)), "roundness": roundness,
                "texture": tex}

    def shape(self, person: Person) -> np.ndarray:
        return self.template.vertices + np.einsum("m,mnd->nd", person.coefficients, self.modes)

    def parts(self, person: Person) -> dict[str, np.ndarray]:
        out = {}
        for name, p in self.template.parts.items():
            m = self.part_modes.get(name)
            out[name] = p.vertices + (np.einsum("m,mnd->nd", person.coefficients, m)
                                      if m is not None else 0.0)
        return out


# -------------------------------------------------------------------------------------- persons
@dataclass(eq=False)
class Person:
    """One face of the population. ``gender`` 0 (female) .. 1 (male); ``age`` years;
    ``shape`` (n, 3) neutral skin mm; ``texture`` (h, w, 3) uint8 (derived on first use);
    ``style``: how the person speaks (reference persons); ``coefficients`` / ``bumps``: the
    compact shape parameters of the library's shape model."""

    id: str
    gender: float
    age: float
    is_reference: bool
    shape: np.ndarray
    style: Style
    coefficients: np.ndarray
    bumps: np.ndarray
    roundness: float
    texture_params: dict
    _library: Library | None = field(default=None, repr=False)

    @property
    def gender_label(self) -> str:
        return "male" if self.gender >= 0.5 else "female"

    @cached_property
    def texture(self) -> np.ndarray:
        """(h, w, 3) uint8, in the template's UV layout (computed once, on first use)."""
        lib = self._library
        if lib is None:
            raise ValueError(f"person {self.id} is not attached to a library")
        return pop.face_texture(lib.template, pop.FaceParams(
            self.gender, self.age, self.roundness, self.coefficients, self.bumps,
            self.texture_params), size=lib.texture_size)

    @cached_property
    def parts(self) -> dict[str, np.ndarray]:
        """Rest vertices of every part of the template, warped to this face (mm)."""
        return self._library.shape_model.parts(self)


# ----------------------------------------------------------------------------------- performance
@dataclass(eq=False)
class Performance:
    """Ground truth of one reading (derived, never stored).

    ``times`` (T,) s; ``skin`` (T, n, 3) mm in the head frame (jaw and lips applied, before the
    rigid head motion); ``head_pose`` (T, 4, 4) head frame -> world (studio) transforms;
    ``jaw_angle`` (T,) rad; ``actions`` (T, k) articulatory parameters named ``action_names``
    (jaw in rad, the rest activations); ``phones`` / ``visemes`` (T,) labels at each frame.
    """

    person_id: str
    sentence_id: str
    fps: float
    times: np.ndarray
    skin: np.ndarray
    head_pose: np.ndarray
    jaw_angle: np.ndarray
    actions: np.ndarray
    action_names: tuple[str, ...]
    phones: list[str]
    visemes: list[str]
    _library: Library | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.times.size)

    def action(self, name: str) -> np.ndarray:
        return self.actions[:, self.action_names.index(name)]

    def world_skin(self, i: int) -> np.ndarray:
        """(n, 3) skin of frame ``i`` after the rigid head motion."""
        m = self.head_pose[i]
        return self.skin[i] @ m[:3, :3].T + m[:3, 3]

    def frame(self, i: int, *, world: bool = False) -> dict[str, np.ndarray]:
        """Skin and every part of frame ``i`` (``{"skin": (n, 3), part: (k, 3)}``): parts warped
        to the person, jaw parts opened by the frame's jaw angle, the tongue bent by the tongue
        parameters; in the head frame, or the studio frame with ``world=True``."""
        lib = self._library
        t = lib.template
        person = lib.person(self.person_id)
        m = np.asarray(t.jaw.transform(float(self.jaw_angle[i])))
        out = {"skin": self.skin[i].copy()}
        for name, rest in person.parts.items():
            v = rest
            if name == "tongue":
                v = posed_tongue(rest, self.action("tongue_tip")[i], self.action("tongue_back")[i])
            if t.parts[name].follows == "jaw":
                v = v @ m[:3, :3].T + m[:3, 3]
            out[name] = np.array(v, dtype=float)
        if world:
            h = self.head_pose[i]
            out = {k: v @ h[:3, :3].T + h[:3, 3] for k, v in out.items()}
        return out


# ---------------------------------------------------------------------------------------- library
@dataclass(eq=False)
class Library:
    """A reference library (see the module docstring)."""

    template_name: str
    template: object
    shape_model: object
    rig: ActionRig
    persons: list[Person]
    sentences: list[Sentence]
    seed: int = 0
    small: bool = False
    texture_size: tuple[int, int] | None = None
    table: ArticulationTable | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        for p in self.persons:
            p._library = self
        self._by_id = {p.id: p for p in self.persons}
        self._sent = {s.id: s for s in self.sentences}
        if self.table is None:
            self.table = load_articulation_table()

    def person(self, person_id: str) -> Person:
        try:
            return self._by_id[person_id]
        except KeyError:
            raise KeyError(f"no person {person_id!r} in the library; it has "
                           f"{[p.id for p in self.persons][:12]}...") from None

    def sentence(self, sentence_id: str) -> Sentence:
        try:
            return self._sent[sentence_id]
        except KeyError:
            raise KeyError(f"no sentence {sentence_id!r}; the library has "
                           f"{list(self._sent)}") from None

    @property
    def references(self) -> list[Person]:
        return [p for p in self.persons if p.is_reference]

    def sentences_of(self, split: str) -> list[Sentence]:
        return [s for s in self.sentences if s.split == split]

    def person_template(self, person_id: str):
        """A copy of the template with this person's neutral skin, parts, jaw pivots and
        texture (for rendering, remeshing tests, Face Space)."""
        p = self.person(person_id)
        t = self.template
        parts = {name: replace(part, vertices=p.parts[name]) for name, part in t.parts.items()}
        if hasattr(self.shape_model, "warp"):
            piv = self.shape_model.warp(p, np.stack([t.jaw.pivot_left, t.jaw.pivot_right]))
            jaw = replace(t.jaw, pivot_left=piv[0], pivot_right=piv[1])
        else:
            jaw = t.jaw
        return replace(t, name=f"{t.name}:{p.id}", vertices=p.shape.copy(), parts=parts, jaw=jaw,
                       texture=p.texture, source=f"reference library person {p.id}")


def _labels_for(n_faces: int, n_reference: int, rng: np.random.Generator):
    labels = pop.draw_labels(n_faces, rng)
    return labels, [i < n_reference for i in range(n_faces)]


#: Default share of the variance of each face-linked style trait that the face explains.
STYLE_FACE_SHARE = 0.5


def face_measures(template, shape: np.ndarray) -> dict[str, float]:
    """Face measures (mm) of a skin ``shape`` (n, 3) on ``template``'s feature points that a
    speaking style may follow: ``lower_face_length`` (subnasale FP 9.15 to chin FP 2.1),
    ``jaw_width`` (jaw corners FP 2.13 / 2.14), ``lip_thickness`` (red-lip heights, FP 8.1 to
    2.2 plus 2.3 to 8.2), ``mouth_width`` (corners FP 8.3 / 8.4). Measures whose points the
    template lacks are left out."""
    fp = template.feature_points
    v = np.asarray(shape, dtype=float)
    out: dict[str, float] = {}

    def has(*names):
        return all(n in fp for n in names)

    if has("9.15", "2.1"):
        out["lower_face_length"] = float(v[fp["9.15"], 1] - v[fp["2.1"], 1])
    if has("2.13", "2.14"):
        out["jaw_width"] = float(abs(v[fp["2.13"], 0] - v[fp["2.14"], 0]))
    if has("8.1", "2.2", "2.3", "8.2"):
        out["lip_thickness"] = float(v[fp["8.1"], 1] - v[fp["2.2"], 1]
                                     + v[fp["2.3"], 1] - v[fp["8.2"], 1])
    if has("8.3", "8.4"):
        out["mouth_width"] = float(np.linalg.norm(v[fp["8.3"]] - v[fp["8.4"]]))
    return out


def style_face_predictors(template, shapes: list[np.ndarray]) -> list[dict[str, float]]:
    """Per face: the standardised face predictor of every trait of
    :data:`app.model.studio.articulation.FACE_PREDICTORS` (the sum of the z-scores of its measures in
    this population, rescaled to unit s.d.)."""
    from app.model.studio.articulation import FACE_PREDICTORS

    m = [face_measures(template, s) for s in shapes]
    names = sorted(set.intersection(*(set(x) for x in m))) if m else []
    z = {}
    for n in names:
        col = np.array([x[n] for x in m])
        sd = col.std()
        z[n] = (col - col.mean()) / sd if sd > 1e-9 else np.zeros_like(col)
    out: list[dict[str, float]] = [{} for _ in shapes]
    for trait, preds in FACE_PREDICTORS.items():
        if not all(p in z for p in preds):
            continue
        total = np.sum([z[p] for p in preds], axis=0)
        sd = total.std()
        total = total / sd if sd > 1e-9 else total * 0.0
        for i, v in enumerate(total):
            out[i][trait] = float(v)
    return out


def build_library(template, *, n_faces: int = 40, n_reference: int = 10, seed: int = 0,
                  small: bool = False, progress: ProgressFn | None = None,
                  sentences: list[Sentence] | None = None, shape_model=None,
                  rig: ActionRig | None = None, texture_size: tuple[int, int] | None = None,
                  style_face_share: float = STYLE_FACE_SHARE) -> Library:
    """Build a reference library on ``template`` deterministically from ``seed``.

    ``small=True``: 4 faces (all reference persons) and the prompts of set "small" (two short
    sentences) for tests. ``shape_model`` defaults to :class:`AnatomyModel` (anatomical fields);
    pass an :class:`IdentityModel` and an :class:`app.model.studio.actions.ArkitRig` for the ICT Face
    Model (see :func:`app.io.library_io.build_ict_library`). ``texture_size`` (h, w) of the
    person textures (default: the template texture's size; 128 x 128 when ``small``).
    ``style_face_share`` (0..1): the share of the variance of the face-linked style traits
    (jaw use, rounding, lip compression, spreading) that each reference person's face explains
    (see :func:`app.model.studio.articulation.sample_style`); 0 draws styles independently of faces.
    """
    if not 0.0 <= style_face_share <= 1.0:
        raise ValueError(f"style face share must be between 0 and 1, not {style_face_share}")
    if small:
        n_faces, n_reference = 4, 4
        texture_size = texture_size or (128, 128)
    if n_faces < 1 or not 0 <= n_reference <= n_faces:
        raise ValueError(f"need 1 <= n_faces and 0 <= n_reference <= n_faces "
                         f"(got {n_faces}, {n_reference})")
    report(progress, 0.0, "shape model")
    all_sentences = sentences if sentences is not None else load_prompts()
    want = "small" if small else "default"
    chosen = [s for s in all_sentences if want in s.sets]
    if not chosen:
        raise ValueError(f"no prompt sentences in set {want!r}")
    shape_model = shape_model or AnatomyModel(template)
    rig = rig or TemplateRig(template)
    ss = np.random.SeedSequence([int(seed), 3])
    rng_labels, rng_faces, rng_styles = (np.random.default_rng(s) for s in ss.spawn(3))
    labels, refs = _labels_for(n_faces, n_reference, rng_labels)
    face_rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(
        [int(seed), 5]).spawn(n_faces)]
    persons: list[Person] = []
    for i, ((gender, age), is_ref) in enumerate(zip(labels, refs)):
        sp = shape_model.sample(face_rngs[i], gender, age)
        p = Person(id=f"{'ref' if is_ref else 'face'}{i:02d}", gender=gender, age=age,
                   is_reference=is_ref, shape=np.zeros((0, 3)), style=Style(),
                   coefficients=np.asarray(sp["coefficients"], dtype=float),
                   bumps=np.asarray(sp["bumps"], dtype=float), roundness=float(sp["roundness"]),
                   texture_params=dict(sp["texture"]))
        p.shape = shape_model.shape(p)
        persons.append(p)
        report(progress, 0.05 + 0.9 * (i + 1) / n_faces, f"face {i + 1}/{n_faces}")
    predictors = style_face_predictors(template, [p.shape for p in persons])
    for p, face in zip(persons, predictors):
        if p.is_reference:
            p.style = sample_style(rng_styles, face, style_face_share)
    lib = Library(template_name=getattr(template, "name", "template"), template=template,
                  shape_model=shape_model, rig=rig, persons=persons, sentences=chosen,
                  seed=int(seed), small=bool(small), texture_size=texture_size,
                  meta={"n_faces": n_faces, "n_reference": n_reference,
                        "style_face_share": float(style_face_share),
                        "shape_model": shape_model.kind, "rig": rig.name})
    report(progress, 1.0, f"{n_faces} faces, {len(chosen)} sentences")
    return lib


def _frame_labels(times: np.ndarray, intervals: list[tuple[str, float, float]],
                  default: str) -> list[str]:
    out = [default] * times.size
    starts = np.array([s for _, s, _ in intervals])
    ends = np.array([e for _, _, e in intervals])
    for k, t in enumerate(times):
        j = int(np.searchsorted(starts, t, side="right")) - 1
        if 0 <= j < len(intervals) and t < ends[j] + 1e-9:
            out[k] = intervals[j][0]
    return out


def performance_parameters(library: Library, person_id: str, sentence_id: str, *,
                           fps: float = 25.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
    """``(times (T,) s, articulatory parameters (T, P), head-motion seed)`` of the reading
    :func:`simulate_performance` makes (the same frames, seeds and curves, without the skin)."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, not {fps}")
    person = library.person(person_id)
    sentence = library.sentence(sentence_id)
    pi = library.persons.index(person)
    si = library.sentences.index(sentence)
    ss = np.random.SeedSequence([library.seed, 11, pi, si, int(seed)])
    s_art, s_head = (int(s.generate_state(1)[0]) for s in ss.spawn(2))
    n = int(np.floor(sentence.duration * fps + 1e-9)) + 1
    times = np.arange(n) / fps
    params = articulate(sentence.phones, times, library.table, person.style, seed=s_art)
    return times, params, s_head


def simulate_performance(library: Library, person_id: str, sentence_id: str, *,
                         fps: float = 25.0, seed: int = 0) -> Performance:
    """Ground-truth performance of ``person_id`` reading ``sentence_id`` (deterministic).

    ``seed`` selects the *take*: different seeds give different token variation and head motion
    of the same person and sentence. Frames at ``i / fps`` for ``0 <= i / fps <= duration``.
    """
    from app.model.speech.transcription import transcribe

    person = library.person(person_id)
    sentence = library.sentence(sentence_id)
    times, params, s_head = performance_parameters(library, person_id, sentence_id, fps=fps,
                                                   seed=seed)
    skin = library.rig.apply(person.shape, params, asymmetry=person.style.asymmetry)
    pivot = _neck_pivot(library.template, person.shape)
    pose = head_motion(times, pivot, seed=s_head)
    phones = [normalise_phone(p) for p in _frame_labels(times, sentence.phones, SIL)]
    phones = [SIL if p == "sil" else p for p in phones]
    tr = transcribe(sentence.phoneme_track())
    visemes = _frame_labels(times, [(v.viseme, v.start, v.end) for v in tr.visemes], "neutral")
    return Performance(person_id=person_id, sentence_id=sentence_id, fps=float(fps), times=times,
                       skin=skin, head_pose=pose, jaw_angle=params[:, 0].copy(), actions=params,
                       action_names=PARAMETERS, phones=phones, visemes=visemes, _library=library)


def _neck_pivot(template, skin: np.ndarray) -> np.ndarray:
    """Rotation centre of the head motion: the top of the neck (centre of the neck region's
    upper part), else 100 mm behind and 60 mm below the nose tip."""
    neck = (getattr(template, "regions", {}) or {}).get("neck")
    if neck is not None and len(neck):
        pts = skin[np.asarray(neck)]
        top = pts[pts[:, 1] >= np.quantile(pts[:, 1], 0.7)]
        return top.mean(axis=0)
    nose = skin[np.argmax(skin[:, 2])]
    return nose + np.array([0.0, -60.0, -100.0])
