"""Articulatory simulator of the reference library: phonemes -> articulatory parameter curves.

This is the *ground-truth* speech model of the built-in reference library. It deliberately does
not use the product's own animation model (SPEC step 8: a cubic spline pulled by viseme
attractors); it follows the coarticulation model of Cohen & Massaro (1993) instead:

* every phone segment ``k`` carries a target ``T_kp`` for each articulatory parameter ``p`` and a
  dominance function ``D_kp(t) = alpha_kp * exp(-theta_kp * |t - c_k| ** c)`` centred on the
  segment (``theta`` differs before and after the centre: anticipation vs. carry-over);
* the parameter curve is the dominance-weighted mean of the targets,
  ``x_p(t) = sum_k D_kp(t) T_kp / sum_k D_kp(t)``.

Strong segments (bilabial closure, lip tuck for f/v, rounding for /uw/ /w/) have large ``alpha``
and reach their targets; weak ones (/h/) take the shape of their neighbours. Bilabials are
centred a little early (lips close before the sound).

Per-person :class:`Style` (amplitude, speed, asymmetry, habitual rounding) and per-token random
variation (target, timing and dominance jitter) make every reading different, deterministically
from a seed. :func:`head_motion` gives a small smooth rigid head motion.

Parameters (``PARAMETERS``; jaw in radians, the rest activations 0..1 of the action fields of
:mod:`app.model.actions`): jaw, lip_close, lip_press, protrude, round, spread, lip_tuck,
upper_raise, tongue_tip, tongue_back.

The targets are data: ``resources/library/articulation.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from app.errors import InputFileError

PARAMETERS: tuple[str, ...] = ("jaw", "lip_close", "lip_press", "protrude", "round", "spread",
                               "lip_tuck", "upper_raise", "tongue_tip", "tongue_back")
SILENCE = "sil"
BILABIALS = frozenset({"P", "B", "M"})

_RESOURCE = Path(__file__).resolve().parents[2] / "resources" / "library" / "articulation.json"


def normalise_phone(label: str) -> str:
    """ARPAbet label without stress digits, upper case; silences (``""``, ``sp``, ``sil``,
    ``SIL``, ``<sil>``, ``pau``) become ``"sil"``."""
    lab = label.strip().strip("<>").rstrip("012")
    if lab.lower() in ("", "sil", "sp", "spn", "pau", "silence", "_"):
        return SILENCE
    return lab.upper()


@dataclass(frozen=True)
class PhoneTargets:
    """One phone's articulatory spec: ``target``, ``alpha`` (P,) arrays, theta before/after (1/s)."""

    target: np.ndarray
    alpha: np.ndarray
    theta_before: float
    theta_after: float


@dataclass(frozen=True)
class ArticulationTable:
    """Per-phone targets and dominance parameters (see module docstring)."""

    phones: dict[str, PhoneTargets]
    splits: dict[str, tuple[str, str]]
    exponent: float
    bilabial_lead_s: float

    def spec(self, phone: str) -> PhoneTargets:
        if phone not in self.phones:
            raise KeyError(f"no articulatory targets for phone {phone!r}")
        return self.phones[phone]


def load_articulation_table(path: str | Path | None = None) -> ArticulationTable:
    """Read the target table (default: the built-in ``resources/library/articulation.json``).

    Raises :class:`InputFileError` naming the file and field when the table is malformed.
    """
    path = Path(path) if path is not None else _RESOURCE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputFileError(path, f"cannot read articulation table: {err}") from err
    if not isinstance(data, dict):
        raise InputFileError(path, "expected a JSON object")
    params = data.get("parameters")
    if list(params or []) != list(PARAMETERS):
        raise InputFileError(path, f"expected parameters {list(PARAMETERS)}", field="parameters")
    try:
        dflt = data["defaults"]
        d_target = {p: float(dflt["target"][p]) for p in PARAMETERS}
        d_alpha = {p: float(dflt["alpha"][p]) for p in PARAMETERS}
        d_tb, d_ta = float(dflt["theta_before"]), float(dflt["theta_after"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputFileError(path, f"missing or non-numeric default {err}", field="defaults") from err
    phones: dict[str, PhoneTargets] = {}
    splits: dict[str, tuple[str, str]] = {}
    for name, spec in dict(data.get("phones", {})).items():
        where = f"phones.{name}"
        if not isinstance(spec, dict):
            raise InputFileError(path, "expected an object", field=where)
        if "split" in spec:
            sp = spec["split"]
            if not (isinstance(sp, list) and len(sp) == 2):
                raise InputFileError(path, "split must list two phones", field=where + ".split")
            splits[name] = (str(sp[0]), str(sp[1]))
            continue
        unknown = (set(spec.get("target", {})) | set(spec.get("alpha", {}))) - set(PARAMETERS)
        if unknown:
            raise InputFileError(path, f"unknown parameter(s) {sorted(unknown)}", field=where)
        try:
            tgt = np.array([float(spec.get("target", {}).get(p, d_target[p])) for p in PARAMETERS])
            alp = np.array([float(spec.get("alpha", {}).get(p, d_alpha[p])) for p in PARAMETERS])
            tb = float(spec.get("theta_before", d_tb))
            ta = float(spec.get("theta_after", d_ta))
        except (TypeError, ValueError) as err:
            raise InputFileError(path, f"non-numeric value: {err}", field=where) from err
        if np.any(alp <= 0) or tb <= 0 or ta <= 0:
            raise InputFileError(path, "alpha and theta must be positive", field=where)
        phones[name] = PhoneTargets(tgt, alp, tb, ta)
    for name, (a, b) in splits.items():
        for part in (a, b):
            if part not in phones:
                raise InputFileError(path, f"split part {part!r} has no targets",
                                     field=f"phones.{name}.split")
    if SILENCE not in phones:
        raise InputFileError(path, "the table needs a 'sil' entry", field="phones")
    return ArticulationTable(phones=phones, splits=splits,
                             exponent=float(data.get("exponent", 1.0)),
                             bilabial_lead_s=float(data.get("bilabial_lead_s", 0.02)))


# --------------------------------------------------------------------------------------- style
@dataclass(frozen=True)
class Style:
    """How one person speaks (stored with the person; all dimensionless unless stated).

    amplitude: scales jaw and lip excursions (1 = average); speed: scales the dominance rates
    theta (higher = crisper, less coarticulation); asymmetry: -1..1, left/right imbalance of the
    lip actions (positive = the person's left side moves more); rounding: habitual rounding and
    protrusion added to every segment; jaw_bias: rad added to the jaw target of vowels;
    token_jitter: relative s.d. of the per-token target variation; timing_jitter_s: s.d. of the
    per-token shift of segment centres (s).
    """

    amplitude: float = 1.0
    speed: float = 1.0
    asymmetry: float = 0.0
    rounding: float = 0.0
    jaw_bias: float = 0.0
    token_jitter: float = 0.08
    timing_jitter_s: float = 0.008

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> Style:
        names = {f.name for f in fields(cls)}
        return cls(**{k: float(v) for k, v in d.items() if k in names})


def sample_style(rng: np.random.Generator) -> Style:
    """A plausible random speaking style."""
    return Style(
        amplitude=float(np.clip(rng.normal(1.0, 0.13), 0.75, 1.3)),
        speed=float(np.clip(rng.normal(1.0, 0.12), 0.75, 1.3)),
        asymmetry=float(np.clip(rng.normal(0.0, 0.15), -0.4, 0.4)),
        rounding=float(np.clip(abs(rng.normal(0.0, 0.08)), 0.0, 0.25)),
        jaw_bias=float(np.clip(rng.normal(0.0, 0.015), -0.03, 0.03)),
        token_jitter=float(rng.uniform(0.05, 0.11)),
        timing_jitter_s=float(rng.uniform(0.004, 0.012)),
    )


# ------------------------------------------------------------------------------------ segments
@dataclass(frozen=True)
class Segments:
    """Articulatory segments of one utterance: centres (K,) s, targets / alpha / theta (K, P)."""

    labels: list[str]
    centres: np.ndarray
    target: np.ndarray
    alpha: np.ndarray
    theta_before: np.ndarray
    theta_after: np.ndarray


def make_segments(phones: list[tuple[str, float, float]], table: ArticulationTable,
                  style: Style | None = None, *, seed: int = 0) -> Segments:
    """Segments (with per-token variation from ``seed``) for a phone list ``[(label, start, end)]``.

    Diphthongs split into two half-segments. Silence at the ends is represented by extra
    segments before and after, so the face starts and ends at rest.
    """
    style = style or Style()
    rng = np.random.default_rng(seed)
    labels: list[str] = []
    centres: list[float] = []
    specs: list[PhoneTargets] = []
    for label, start, end in phones:
        ph = normalise_phone(label)
        if end < start:
            raise ValueError(f"phone {label!r} ends ({end}) before it starts ({start})")
        if ph in table.splits:
            a, b = table.splits[ph]
            mid = 0.5 * (start + end)
            for part, (s, e) in ((a, (start, mid)), (b, (mid, end))):
                labels.append(ph)
                centres.append(0.5 * (s + e))
                specs.append(table.spec(part))
            continue
        spec = table.spec(ph)
        c = 0.5 * (start + end)
        if ph in BILABIALS:
            c -= table.bilabial_lead_s
        labels.append(ph)
        centres.append(c)
        specs.append(spec)
    if phones:
        t0, t1 = phones[0][1], phones[-1][2]
    else:
        t0 = t1 = 0.0
    sil = table.spec(SILENCE)
    labels = [SILENCE] + labels + [SILENCE]
    centres = [t0 - 0.25] + centres + [t1 + 0.25]
    specs = [sil] + specs + [sil]
    k = len(specs)
    target = np.array([s.target for s in specs], dtype=float)
    alpha = np.array([s.alpha for s in specs], dtype=float)
    tb = np.array([[s.theta_before] * len(PARAMETERS) for s in specs], dtype=float)
    ta = np.array([[s.theta_after] * len(PARAMETERS) for s in specs], dtype=float)
    # per-token variation (speech segments only, not the silences at the ends)
    jit = np.clip(rng.normal(1.0, style.token_jitter, size=(k, len(PARAMETERS))), 0.6, 1.4)
    speech = np.array([lab != SILENCE for lab in labels])
    ip = {p: i for i, p in enumerate(PARAMETERS)}
    lip_close = ip["lip_close"]
    varied = target * jit
    varied[:, lip_close] = target[:, lip_close]          # closure is categorical: lips do meet
    target = np.where(speech[:, None], varied, target)
    alpha = alpha * np.clip(rng.normal(1.0, 0.1, size=alpha.shape), 0.7, 1.3)
    centres_arr = np.asarray(centres, dtype=float)
    centres_arr[speech] += rng.normal(0.0, style.timing_jitter_s, size=int(speech.sum()))
    # person style
    amp_params = [ip[p] for p in ("jaw", "lip_press", "protrude", "round", "spread",
                                  "lip_tuck", "upper_raise")]
    target[:, amp_params] *= np.where(speech[:, None], style.amplitude, 1.0)
    target[speech, ip["round"]] += style.rounding
    target[speech, ip["protrude"]] += 0.7 * style.rounding
    vowel_like = speech & (target[:, ip["jaw"]] > 0.085)
    target[vowel_like, ip["jaw"]] += style.jaw_bias
    target[:, ip["jaw"]] = np.clip(target[:, ip["jaw"]], 0.0, 0.45)
    others = [i for i in range(len(PARAMETERS)) if i != ip["jaw"]]
    target[:, others] = np.clip(target[:, others], 0.0, 1.2)
    return Segments(labels=labels, centres=centres_arr, target=target, alpha=alpha,
                    theta_before=tb * style.speed, theta_after=ta * style.speed)


def parameter_curves(segments: Segments, times: np.ndarray, exponent: float = 1.0) -> np.ndarray:
    """(T, P) parameter values at ``times`` (T,) s: dominance-weighted targets (Cohen-Massaro)."""
    t = np.asarray(times, dtype=float)[None, :, None]                    # (1, T, 1)
    c = segments.centres[:, None, None]                                  # (K, 1, 1)
    dt = t - c                                                           # (K, T, 1)
    theta = np.where(dt < 0, segments.theta_before[:, None, :], segments.theta_after[:, None, :])
    dom = segments.alpha[:, None, :] * np.exp(-theta * np.abs(dt) ** exponent)   # (K, T, P)
    num = np.einsum("ktp,kp->tp", dom, segments.target)
    den = dom.sum(axis=0)
    return num / np.maximum(den, 1e-300)


def articulate(phones: list[tuple[str, float, float]], times: np.ndarray,
               table: ArticulationTable | None = None, style: Style | None = None, *,
               seed: int = 0) -> np.ndarray:
    """(T, P) articulatory parameters for a phone list sampled at ``times`` (T,) s."""
    table = table or load_articulation_table()
    seg = make_segments(phones, table, style, seed=seed)
    return parameter_curves(seg, times, table.exponent)


# ---------------------------------------------------------------------------------- head motion
def _rotation(pitch: float, yaw: float, roll: float) -> np.ndarray:
    cx, sx = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cz, sz = np.cos(roll), np.sin(roll)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return ry @ rx @ rz


def head_motion(times: np.ndarray, pivot: np.ndarray, *, seed: int = 0,
                rotation_deg: float = 1.5, translation_mm: float = 1.5) -> np.ndarray:
    """(T, 4, 4) small smooth rigid head motion (rotation about ``pivot`` (3,) mm, e.g. the top of
    the neck, plus translation). Each of the six degrees of freedom is a sum of three sinusoids of
    0.1-0.9 Hz with random phases, scaled so its s.d. is about ``rotation_deg`` / ``translation_mm``
    (roll half as much). Deterministic from ``seed``."""
    rng = np.random.default_rng(seed)
    t = np.asarray(times, dtype=float)
    dof = np.zeros((6, t.size))
    for i in range(6):
        f = rng.uniform(0.1, 0.9, size=3)
        ph = rng.uniform(0, 2 * np.pi, size=3)
        a = rng.uniform(0.5, 1.0, size=3)
        dof[i] = (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(0)
        dof[i] /= np.sqrt(0.5 * (a ** 2).sum())          # unit s.d. over a long time
    rot = np.deg2rad(rotation_deg) * dof[:3] * np.array([1.0, 1.0, 0.5])[:, None]
    trans = translation_mm * dof[3:]
    out = np.zeros((t.size, 4, 4))
    p = np.asarray(pivot, dtype=float)
    for k in range(t.size):
        r = _rotation(*rot[:, k])
        out[k, :3, :3] = r
        out[k, :3, 3] = p - r @ p + trans[:, k]
        out[k, 3, 3] = 1.0
    return out
