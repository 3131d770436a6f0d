"""Emotions (SPEC step 9): 30 expressions of the six basic emotions, as data, added to speech.

``resources/emotions/emotions.json`` defines *regional actions* (after FACS action units: inner
brow raise, lip corner pull, nose wrinkle, ...) and 30 *expressions* that mix them (joy,
sadness, anger, fear, disgust, surprise at several intensities, plus blends). On a template with
MPEG-4 feature points (the built-in head) an action is a smooth displacement field: a Gaussian
window around each anchor FP times a displacement given in anatomical directions (``out`` away
from the midline, ``up``, ``forward``), optionally cut by a soft half-space (e.g. only vertices
above the pupil, so raising the upper lid leaves the lower lid alone); ``jaw_drop`` opens the
template's own jaw model. On the ICT Face Model the same actions are mixes of its ARKit shapes.

An expression's field is linear in its actions, so it is a morph target; an
:class:`EmotionTrack` (keys of time and intensity) gives its weight over time. Units: mm, s.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError, read_json_file

EMOTIONS_PATH = Path(__file__).resolve().parents[3] / "resources" / "emotions" / "emotions.json"
BASIC_EMOTIONS = ("joy", "sadness", "anger", "fear", "disgust", "surprise")
_DIRS = {"out": 0, "up": 1, "forward": 2}


@dataclass(frozen=True)
class Action:
    """One regional action: ``anchors`` FP names, ``sd`` mm, ``move`` (out, up, forward) mm,
    ``mask`` None or (fp, "above"|"below", offset mm, soft mm), ``jaw`` rad (jaw_drop) or 0,
    ``arkit`` {ARKit shape: weight}."""

    name: str
    anchors: tuple[str, ...]
    sd: float
    move: tuple[float, float, float]
    mask: tuple[str, str, float, float] | None
    jaw: float
    arkit: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Expression:
    """``name``; ``emotion`` a basic emotion or a blend "a+b"; ``intensity`` 0..1 (how strong
    the expression is, for sorting in the GUI); ``actions`` ((action, weight), ...)."""

    name: str
    emotion: str
    intensity: float
    actions: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class EmotionLibrary:
    actions: dict[str, Action]
    expressions: dict[str, Expression]

    @property
    def names(self) -> list[str]:
        return list(self.expressions)

    def expression(self, name: str) -> Expression:
        try:
            return self.expressions[name]
        except KeyError:
            raise UserError(f"unknown emotion {name!r}; choose from "
                            f"{', '.join(self.expressions)}") from None


def _parse(data: dict, path: Path) -> EmotionLibrary:
    if not isinstance(data, dict) or data.get("format") != "viseme-studio.emotions":
        raise InputFileError(path, "not a viseme-studio emotion file (missing format tag)")
    actions: dict[str, Action] = {}
    try:
        for name, a in data["actions"].items():
            where = f"actions.{name}"
            move = a.get("move", {})
            bad = set(move) - set(_DIRS)
            if bad:
                raise InputFileError(path, f"unknown direction(s) {sorted(bad)}", field=where)
            m = a.get("mask")
            mask = None
            if m is not None:
                if m["side"] not in ("above", "below"):
                    raise InputFileError(path, "mask side must be 'above' or 'below'", field=where)
                mask = (str(m["fp"]), str(m["side"]), float(m.get("offset", 0.0)),
                        float(m.get("soft", 1.0)))
            jaw = float(a.get("jaw", 0.0))
            anchors = tuple(str(x) for x in a.get("anchors", ()))
            if not anchors and jaw == 0.0:
                raise InputFileError(path, "an action needs anchors or a jaw angle", field=where)
            actions[name] = Action(name, anchors, float(a.get("sd", 8.0)),
                                   tuple(float(move.get(k, 0.0)) for k in _DIRS), mask, jaw,
                                   tuple((str(k), float(v)) for k, v in a.get("arkit", {}).items()))
        expressions: dict[str, Expression] = {}
        for i, e in enumerate(data["expressions"]):
            where = f"expressions[{i}]"
            name = str(e["name"])
            if name in expressions:
                raise InputFileError(path, f"expression {name!r} is defined twice", field=where)
            parts = str(e["emotion"]).split("+")
            if any(p not in BASIC_EMOTIONS for p in parts):
                raise InputFileError(path, f"{name}: emotion {e['emotion']!r} is not one of "
                                     f"{BASIC_EMOTIONS} or a blend of them", field=where)
            acts = tuple((str(k), float(v)) for k, v in e["actions"].items())
            unknown = [k for k, _ in acts if k not in actions]
            if unknown:
                raise InputFileError(path, f"{name}: unknown action(s) {unknown}", field=where)
            expressions[name] = Expression(name, str(e["emotion"]), float(e["intensity"]), acts)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise InputFileError(path, f"broken emotion definition: {err!r}") from err
    return EmotionLibrary(actions, expressions)


@lru_cache(maxsize=4)
def _load_cached(path: str) -> EmotionLibrary:
    p = Path(path)
    return _parse(read_json_file(p, missing="no such emotion file"), p)


def load_emotions(path: str | Path | None = None) -> EmotionLibrary:
    """The emotion library (default: ``resources/emotions/emotions.json``)."""
    return _load_cached(str(Path(path) if path is not None else EMOTIONS_PATH))


# ------------------------------------------------------------------------------------- fields
def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60, 60)))


def action_field(template, action: Action) -> np.ndarray:
    """(n, 3) mm displacement of ``action`` at activation 1 on ``template``'s skin."""
    v = np.asarray(template.vertices, dtype=np.float64)
    fps = template.feature_points
    if action.jaw:
        m = np.asarray(template.jaw.transform(action.jaw), dtype=np.float64)
        moved = v @ m[:3, :3].T + m[:3, 3]
        return np.asarray(template.jaw.weights, dtype=np.float64)[:, None] * (moved - v)
    missing = [a for a in action.anchors if a not in fps]
    if action.mask is not None and action.mask[0] not in fps:
        missing.append(action.mask[0])
    if missing:
        raise UserError(f"template {template.name!r} lacks the feature point(s) {missing} that "
                        f"the emotion action {action.name!r} needs")
    mid = float(np.median(v[:, 0]))
    out = np.zeros_like(v)
    for a in action.anchors:
        p = v[fps[a]]
        w = np.exp(-0.5 * np.sum((v - p) ** 2, axis=1) / action.sd ** 2)
        side = 1.0 if p[0] >= mid + 1e-6 else (-1.0 if p[0] <= mid - 1e-6 else 0.0)
        out += w[:, None] * np.array([side * action.move[0], action.move[1], action.move[2]])
    if action.mask is not None:
        fp, side, offset, soft = action.mask
        y0 = v[fps[fp], 1] + offset
        s = (v[:, 1] - y0) / max(soft, 1e-3)
        out *= _sigmoid(s if side == "above" else -s)[:, None]
    return out


def expression_field(template, expression: Expression, library: EmotionLibrary | None = None, *,
                     arkit_shapes: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """(n, 3) mm field of an expression at full weight: regional actions on a template with FPs,
    or (with ``arkit_shapes``, name -> (n, 3) mm) the ARKit mixes of its actions."""
    library = library or load_emotions()
    n = template.n_vertices
    out = np.zeros((n, 3))
    for name, weight in expression.actions:
        act = library.actions[name]
        if arkit_shapes is not None:
            for shape, w in act.arkit:
                if shape in arkit_shapes:
                    out += weight * w * np.asarray(arkit_shapes[shape], dtype=np.float64)
        else:
            out += weight * action_field(template, act)
    return out


def expression_fields(template, names: Sequence[str] | None = None, *,
                      library: EmotionLibrary | None = None,
                      arkit_shapes: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """name -> (n, 3) mm for the expressions ``names`` (default: all 30), computed once per
    action."""
    library = library or load_emotions()
    names = list(library.expressions) if names is None else list(names)
    cache: dict[str, np.ndarray] = {}
    out: dict[str, np.ndarray] = {}
    for nm in names:
        e = library.expression(nm)
        f = np.zeros((template.n_vertices, 3))
        for a, w in e.actions:
            if a not in cache:
                act = library.actions[a]
                if arkit_shapes is None:
                    cache[a] = action_field(template, act)
                else:
                    cache[a] = sum((wt * np.asarray(arkit_shapes[s], dtype=np.float64)
                                    for s, wt in act.arkit if s in arkit_shapes),
                                   np.zeros((template.n_vertices, 3)))
            f += w * cache[a]
        out[nm] = f
    return out


# -------------------------------------------------------------------------------------- tracks
@dataclass
class EmotionTrack:
    """The intensity curve of one expression: ``keys`` [(time s, intensity 0..1.5)] sorted;
    between keys the intensity follows a smoothstep, before the first and after the last it
    holds (0 when the curve starts and ends at 0, as :meth:`span` makes)."""

    name: str
    keys: list[tuple[float, float]]

    def __post_init__(self) -> None:
        self.keys = sorted((float(t), float(v)) for t, v in self.keys)
        if not self.keys:
            raise UserError(f"emotion {self.name}: no keys")
        for t, v in self.keys:
            if not (np.isfinite(t) and np.isfinite(v)) or not 0.0 <= v <= 1.5:
                raise UserError(f"emotion {self.name}: intensity {v} at {t} s is outside 0..1.5")

    @classmethod
    def span(cls, name: str, start: float, end: float, intensity: float = 1.0,
             ramp: float | None = None) -> EmotionTrack:
        """0 before ``start``, rising over ``ramp`` s to ``intensity``, held, falling back to 0 at
        ``end`` (``ramp`` default: a third of the span, at most 0.3 s)."""
        if not end > start:
            raise UserError(f"emotion {name}: it ends ({end} s) before it starts ({start} s)")
        r = min(0.3, (end - start) / 3.0) if ramp is None else float(ramp)
        r = min(max(r, 0.0), 0.5 * (end - start))
        keys = [(start, 0.0), (start + r, intensity), (end - r, intensity), (end, 0.0)]
        if r == 0.0:
            keys = [(start, intensity), (end, intensity)]
        return cls(name, keys)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        kt = np.array([k[0] for k in self.keys])
        kv = np.array([k[1] for k in self.keys])
        if kt.size == 1:
            return np.full(t.size, kv[0])
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 2)
        h = np.maximum(kt[i + 1] - kt[i], 1e-9)
        x = np.clip((t - kt[i]) / h, 0.0, 1.0)
        s = x * x * (3.0 - 2.0 * x)
        return kv[i] + (kv[i + 1] - kv[i]) * s

    def to_json(self) -> dict:
        return {"name": self.name, "keys": [[t, v] for t, v in self.keys]}

    @classmethod
    def from_json(cls, d: dict) -> EmotionTrack:
        return cls(str(d["name"]), [(float(t), float(v)) for t, v in d["keys"]])


def parse_emotion_spec(text: str, library: EmotionLibrary | None = None) -> EmotionTrack:
    """``NAME@T0-T1`` or ``NAME:INTENSITY@T0-T1`` (seconds) -> a track (the CLI's --emotion)."""
    library = library or load_emotions()
    head, sep, span = text.partition("@")
    if not sep:
        raise UserError(f"--emotion {text!r}: expected NAME@START-END, e.g. joy@0.5-2.0")
    name, _, inten = head.partition(":")
    library.expression(name.strip())
    try:
        a, b = span.split("-", 1)
        t0, t1 = float(a), float(b)
        intensity = float(inten) if inten else 1.0
    except ValueError:
        raise UserError(f"--emotion {text!r}: START-END must be two numbers of seconds, and "
                        "INTENSITY a number") from None
    if t0 < 0:
        raise UserError(f"--emotion {text!r}: the start time is negative")
    return EmotionTrack.span(name.strip(), t0, t1, intensity)
