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
:mod:`app.model.studio.actions`): jaw, lip_close, lip_press, protrude, round, spread, lip_tuck,
upper_raise, tongue_tip, tongue_back.

The targets are data: ``resources/library/articulation.json``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from app.errors import InputFileError

PARAMETERS: tuple[str, ...] = ("jaw", "lip_close", "lip_press", "protrude", "round", "spread",
                               "lip_tuck", "upper_raise", "tongue_tip", "tongue_back")
SILENCE = "sil"
BILABIALS = frozenset({"P", "B", "M"})
DEFAULT_TIME_CONSTANT_S = 0.02
ROUNDING_TOKEN_SD = 0.12       # relative s.d. of the per-take strength of rounding/protrusion
FRONTING_CONTEXT = frozenset({"T", "D", "S", "Z", "N", "L", "TH", "DH", "Y", "IY", "IH", "EY",
                              "EH", "AE"})


def rounding_strength(labels: list[str], durations: list[float]) -> np.ndarray:
    """(K,) strength factor of the rounding and protrusion of each segment from its context:
    a token's duration (s) relative to 0.12 s (short, unstressed tokens are reduced; 0.25 at
    40 ms or less, up to 1.3) times 0.7 for each neighbour that is a coronal consonant or a
    front vowel (:data:`FRONTING_CONTEXT`: the tongue fronts the vowel and the lips spread)."""
    k = len(labels)
    out = np.ones(k)
    for i in range(k):
        d = durations[i]
        out[i] = float(np.clip(0.25 + 0.75 * (d - 0.04) / 0.08, 0.25, 1.3)) if d > 0 else 1.0
        for j in (i - 1, i + 1):
            if 0 <= j < k and labels[j] in FRONTING_CONTEXT and labels[j] != labels[i]:
                out[i] *= 0.7
    return out

_RESOURCE = Path(__file__).resolve().parents[3] / "resources" / "library" / "articulation.json"


def normalise_phone(label: str) -> str:
    """ARPAbet label without stress digits, upper case; silences (``""``, ``sp``, ``sil``,
    ``SIL``, ``<sil>``, ``pau``) become ``"sil"``."""
    lab = label.strip().strip("<>").rstrip("012")
    if lab.lower() in ("", "sil", "sp", "spn", "pau", "silence", "_"):
        return SILENCE
    return lab.upper()


@dataclass(frozen=True)
class PhoneTargets:
    """One phone's articulatory spec: ``target``, ``alpha`` (P,) arrays, theta before/after
    (1/s), ``hold``: the share of the phone's half duration over which its dominance stays at
    full strength on either side of its centre (a held gesture, e.g. a lip closure)."""

    target: np.ndarray
    alpha: np.ndarray
    theta_before: float
    theta_after: float
    hold: float = 0.0


@dataclass(frozen=True)
class ArticulationTable:
    """Per-phone targets and dominance parameters (see module docstring)."""

    phones: dict[str, PhoneTargets]
    splits: dict[str, tuple[str, str]]
    exponent: float
    bilabial_lead_s: float
    time_constants: np.ndarray = field(
        default_factory=lambda: np.full(len(PARAMETERS), DEFAULT_TIME_CONSTANT_S))
    command_lead: np.ndarray | float = 2.0
    internal_rate_hz: float = 500.0
    contact_goal: float = 0.0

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
            hold = float(spec.get("hold", 0.0))
        except (TypeError, ValueError) as err:
            raise InputFileError(path, f"non-numeric value: {err}", field=where) from err
        if np.any(alp <= 0) or tb <= 0 or ta <= 0:
            raise InputFileError(path, "alpha and theta must be positive", field=where)
        if not 0.0 <= hold <= 1.0:
            raise InputFileError(path, "hold must be between 0 and 1", field=where + ".hold")
        phones[name] = PhoneTargets(tgt, alp, tb, ta, hold)
    for name, (a, b) in splits.items():
        for part in (a, b):
            if part not in phones:
                raise InputFileError(path, f"split part {part!r} has no targets",
                                     field=f"phones.{name}.split")
    if SILENCE not in phones:
        raise InputFileError(path, "the table needs a 'sil' entry", field="phones")
    dyn = data.get("dynamics", {})
    if not isinstance(dyn, dict):
        raise InputFileError(path, "expected an object", field="dynamics")
    tcs = dyn.get("time_constant_s", {})
    unknown = set(tcs) - set(PARAMETERS) if isinstance(tcs, dict) else {"?"}
    if unknown:
        raise InputFileError(path, f"unknown parameter(s) {sorted(unknown)}",
                             field="dynamics.time_constant_s")
    try:
        tau = np.array([float(tcs.get(p, DEFAULT_TIME_CONSTANT_S)) for p in PARAMETERS])
        lead_all = float(dyn.get("command_lead", 2.0))
        by_par = dyn.get("command_lead_by_parameter", {})
        if not isinstance(by_par, dict) or set(by_par) - set(PARAMETERS):
            raise InputFileError(path, "expected an object of parameter names",
                                 field="dynamics.command_lead_by_parameter")
        lead = np.array([float(by_par.get(p, lead_all)) for p in PARAMETERS])
        rate = float(dyn.get("internal_rate_hz", 500.0))
        goal = float(dyn.get("contact_goal", 0.0))
    except (TypeError, ValueError) as err:
        raise InputFileError(path, f"non-numeric value: {err}", field="dynamics") from err
    if np.any(tau <= 0) or np.any(tau > 0.5):
        raise InputFileError(path, "time constants must be between 0 and 0.5 s",
                             field="dynamics.time_constant_s")
    if np.any(lead < 0) or np.any(lead > 5) or not 100 <= rate <= 5000:
        raise InputFileError(path, "command_lead must be 0-5 time constants and "
                             "internal_rate_hz 100-5000", field="dynamics")
    return ArticulationTable(phones=phones, splits=splits,
                             exponent=float(data.get("exponent", 1.0)),
                             bilabial_lead_s=float(data.get("bilabial_lead_s", 0.02)),
                             time_constants=tau, command_lead=lead, internal_rate_hz=rate,
                             contact_goal=goal)


# --------------------------------------------------------------------------------------- style
@dataclass(frozen=True)
class Style:
    """How one person speaks (stored with the person; all dimensionless unless stated).

    amplitude: scales jaw and lip excursions (1 = average); speed: scales the dominance rates
    theta and divides the articulators' time constants (higher = crisper, less
    coarticulation); asymmetry: -1..1, left/right imbalance of the lip actions (positive = the
    person's left side moves more); rounding: habitual rounding and protrusion added to every
    segment; jaw_bias: rad added to the jaw target of vowels; token_jitter: relative s.d. of
    the per-token target variation; timing_jitter_s: s.d. of the per-token shift of segment
    centres (s); jaw_amplitude, rounding_amplitude, press_amplitude, spread_amplitude: further
    factors on the jaw targets, the rounding and protrusion targets, the lip compression and
    the lip spreading (how much a person uses the jaw, rounds, presses and spreads).
    """

    amplitude: float = 1.0
    speed: float = 1.0
    asymmetry: float = 0.0
    rounding: float = 0.0
    jaw_bias: float = 0.0
    token_jitter: float = 0.08
    timing_jitter_s: float = 0.008
    jaw_amplitude: float = 1.0
    rounding_amplitude: float = 1.0
    press_amplitude: float = 1.0
    spread_amplitude: float = 1.0

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> Style:
        names = {f.name for f in fields(cls)}
        return cls(**{k: float(v) for k, v in d.items() if k in names})


#: Style traits that may follow the face: trait -> (mean, s.d., lower, upper bound). The face
#: predictor of each is in :data:`FACE_PREDICTORS`.
STYLE_TRAITS: dict[str, tuple[float, float, float, float]] = {
    "jaw_amplitude": (1.05, 0.35, 0.65, 1.75),
    "rounding_amplitude": (1.0, 0.3, 0.4, 1.7),
    "press_amplitude": (1.0, 0.2, 0.6, 1.4),
    "spread_amplitude": (1.0, 0.2, 0.6, 1.4),
}
#: trait -> the face measures (of :func:`app.model.studio.library.face_measures`) whose standardised
#: sum predicts it: a long lower face and a wide jaw open the jaw more, thick lips protrude and
#: press more, a wide mouth spreads more.
FACE_PREDICTORS: dict[str, tuple[str, ...]] = {
    "jaw_amplitude": ("lower_face_length", "jaw_width"),
    "rounding_amplitude": ("lip_thickness",),
    "press_amplitude": ("lip_thickness",),
    "spread_amplitude": ("mouth_width",),
}


def sample_style(rng: np.random.Generator, face: dict[str, float] | None = None,
                 face_share: float = 0.0) -> Style:
    """A plausible random speaking style.

    ``face``: standardised predictors (z-scores in the population) per trait of
    :data:`STYLE_TRAITS`; ``face_share`` (0..1) of each such trait's variance follows the face,
    the rest is individual: ``z = sqrt(share) * z_face + sqrt(1 - share) * z_individual``.
    Share 0 (or no ``face``) draws every trait independently of the face.
    """
    if not 0.0 <= face_share <= 1.0:
        raise ValueError(f"face share must be between 0 and 1, not {face_share}")
    base = dict(
        amplitude=float(np.clip(rng.normal(1.0, 0.13), 0.75, 1.3)),
        speed=float(np.clip(rng.normal(1.0, 0.12), 0.75, 1.3)),
        asymmetry=float(np.clip(rng.normal(0.0, 0.15), -0.4, 0.4)),
        rounding=float(np.clip(abs(rng.normal(0.0, 0.05)), 0.0, 0.15)),
        jaw_bias=float(np.clip(rng.normal(0.0, 0.01), -0.02, 0.02)),
        token_jitter=float(rng.uniform(0.05, 0.11)),
        timing_jitter_s=float(rng.uniform(0.004, 0.012)),
    )
    face = face or {}
    for trait, (mean, sd, lo, hi) in STYLE_TRAITS.items():
        z = float(rng.normal())
        if trait in face:
            z = np.sqrt(face_share) * float(face[trait]) + np.sqrt(1.0 - face_share) * z
        base[trait] = float(np.clip(mean + sd * z, lo, hi))
    return Style(**base)


# ------------------------------------------------------------------------------------ segments
@dataclass(frozen=True)
class Segments:
    """Articulatory segments of one utterance: centres (K,) s, targets / alpha / theta (K, P),
    hold (K,) s: half-width of the plateau of each segment's dominance."""

    labels: list[str]
    centres: np.ndarray
    target: np.ndarray
    alpha: np.ndarray
    theta_before: np.ndarray
    theta_after: np.ndarray
    hold: np.ndarray | None = None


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
    holds: list[float] = []
    durs: list[float] = []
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
                holds.append(table.spec(part).hold * 0.5 * (e - s))
                durs.append(end - start)
            continue
        spec = table.spec(ph)
        c = 0.5 * (start + end)
        if ph in BILABIALS:
            c -= table.bilabial_lead_s
        labels.append(ph)
        centres.append(c)
        specs.append(spec)
        holds.append(spec.hold * 0.5 * (end - start))
        durs.append(end - start)
    if phones:
        t0, t1 = phones[0][1], phones[-1][2]
    else:
        t0 = t1 = 0.0
    sil = table.spec(SILENCE)
    labels = [SILENCE] + labels + [SILENCE]
    centres = [t0 - 0.25] + centres + [t1 + 0.25]
    specs = [sil] + specs + [sil]
    hold = np.array([0.0] + holds + [0.0])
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
    # per token, rounding is strong or weak: short (unstressed) tokens and tokens next to
    # coronals or front vowels round less (sometimes hardly at all), plus a little per take
    rnd = [ip["round"], ip["protrude"]]
    gain = rounding_strength(labels, [0.0] + durs + [0.0]) \
        * np.clip(rng.normal(1.0, ROUNDING_TOKEN_SD, size=k), 0.6, 1.4)
    target[:, rnd] *= np.where(speech, gain * style.rounding_amplitude, 1.0)[:, None]
    target[:, ip["jaw"]] *= np.where(speech, style.jaw_amplitude, 1.0)
    target[:, ip["lip_press"]] *= np.where(speech, style.press_amplitude, 1.0)
    target[:, ip["spread"]] *= np.where(speech, style.spread_amplitude, 1.0)
    target[speech, ip["round"]] += style.rounding
    target[speech, ip["protrude"]] += 0.7 * style.rounding
    vowel_like = speech & (target[:, ip["jaw"]] > 0.06)
    target[vowel_like, ip["jaw"]] += style.jaw_bias
    target[:, ip["jaw"]] = np.clip(target[:, ip["jaw"]], 0.0, 0.45)
    others = [i for i in range(len(PARAMETERS)) if i != ip["jaw"]]
    target[:, others] = np.clip(target[:, others], 0.0, 2.5)
    return Segments(labels=labels, centres=centres_arr, target=target, alpha=alpha,
                    theta_before=tb * style.speed, theta_after=ta * style.speed, hold=hold)


def parameter_curves(segments: Segments, times: np.ndarray, exponent: float = 1.0,
                     columns: np.ndarray | None = None) -> np.ndarray:
    """(T, P) parameter values at ``times`` (T,) s: dominance-weighted targets (Cohen-Massaro;
    a segment's dominance is flat within ``hold`` of its centre). ``columns``: only these
    parameter indices, (T, len(columns))."""
    cols = np.arange(segments.target.shape[1]) if columns is None else np.asarray(columns)
    t = np.asarray(times, dtype=float)[None, :, None]                    # (1, T, 1)
    c = segments.centres[:, None, None]                                  # (K, 1, 1)
    dt = t - c                                                           # (K, T, 1)
    theta = np.where(dt < 0, segments.theta_before[:, None, cols],
                     segments.theta_after[:, None, cols])
    dist = np.abs(dt)
    if segments.hold is not None:
        dist = np.clip(dist - segments.hold[:, None, None], 0.0, None)
    dom = segments.alpha[:, None, cols] * np.exp(-theta * dist ** exponent)      # (K, T, C)
    num = np.einsum("ktp,kp->tp", dom, segments.target[:, cols])
    den = dom.sum(axis=0)
    return num / np.maximum(den, 1e-300)


def second_order_response(command: np.ndarray, rate_hz: float,
                          time_constants: np.ndarray) -> np.ndarray:
    """(N, P) positions of critically damped articulators driven by ``command`` (N, P), sampled
    at ``rate_hz`` from rest at the first command value: ``x'' = (u - x) / tau**2 - 2 x' / tau``
    with one time constant ``tau`` (s) per parameter (``time_constants`` (P,)). Computed exactly
    as two first-order lags in series (the same system), each discretised with the command held
    over a sample."""
    u = np.asarray(command, dtype=float)
    a = np.exp(-1.0 / (rate_hz * np.asarray(time_constants, dtype=float)))      # (P,)
    out = np.empty_like(u)
    for p in range(u.shape[1]):
        y = u[:, p]
        for _ in range(2):       # y[n] = a y[n-1] + (1 - a) u[n-1], from rest at u[0]
            y = lfilter([0.0, 1.0 - a[p]], [1.0, -a[p]], y, zi=[y[0]])[0]
        out[:, p] = y
    return out


def articulate(phones: list[tuple[str, float, float]], times: np.ndarray,
               table: ArticulationTable | None = None, style: Style | None = None, *,
               seed: int = 0) -> np.ndarray:
    """(T, P) articulatory parameters for a phone list sampled at ``times`` (T,) s.

    The dominance-weighted targets (:func:`parameter_curves`) are the *motor command*; each
    articulator follows it as a critically damped second-order system with its own time
    constant (``dynamics`` of the table, divided by the person's ``speed``), simulated on an
    internal grid of ``internal_rate_hz`` (multiples of its step, so every frame rate samples
    the same motion). The command runs ``command_lead`` time constants ahead, which is the lag
    of such a system behind a ramp: the movement arrives where the targets put it. Sampling the
    smooth motion at 25 or 100 frames/s needs no further filter (the articulators pass little
    above 8 Hz).
    """
    table = table or load_articulation_table()
    style = style or Style()
    seg = make_segments(phones, table, style, seed=seed)
    t = np.asarray(times, dtype=float)
    if t.size == 0:
        return np.zeros((0, len(PARAMETERS)))
    dt = 1.0 / table.internal_rate_hz
    tau = table.time_constants / max(style.speed, 1e-3)
    lead = table.command_lead * tau
    lo = min(float(t.min()), float(seg.centres.min())) - 0.3
    hi = max(float(t.max()), float(seg.centres.max())) + dt
    grid = np.arange(np.floor(lo / dt), np.ceil(hi / dt) + 1) * dt
    command = np.empty((grid.size, len(PARAMETERS)))
    for value in np.unique(lead):
        cols = np.nonzero(lead == value)[0]
        command[:, cols] = parameter_curves(seg, grid + value, table.exponent, cols)
    x = second_order_response(command, table.internal_rate_hz, tau)
    _reach_lip_contact(seg, table, grid, lead, tau, x)
    return np.stack([np.interp(t, grid, x[:, p]) for p in range(len(PARAMETERS))], axis=1)


def _reach_lip_contact(seg: Segments, table: ArticulationTable, grid: np.ndarray,
                       lead: np.ndarray, tau: np.ndarray, x: np.ndarray) -> None:
    """Bilabial closure is categorical: a speaker closes the lips even in a short or slow
    bilabial by pushing harder. Where the simulated ``lip_close`` (column of ``x`` (N, P) on
    ``grid``) does not reach ``table.contact_goal`` within a bilabial segment, that segment's
    target is raised in proportion (the response is linear in it) and the channel simulated
    again (in place)."""
    ic = PARAMETERS.index("lip_close")
    bil = [k for k, lab in enumerate(seg.labels) if lab in BILABIALS]
    if not bil or table.contact_goal <= 0:
        return
    hold = seg.hold if seg.hold is not None else np.zeros(len(seg.labels))
    for _ in range(3):
        changed = False
        for k in bil:
            c, h = seg.centres[k], hold[k]
            m = (grid >= c - h - 0.03) & (grid <= c + h + 0.05)
            peak = float(x[m, ic].max()) if m.any() else 0.0
            if 0 < peak < table.contact_goal:
                seg.target[k, ic] = min(seg.target[k, ic] * table.contact_goal / peak * 1.03,
                                        4.0)
                changed = True
        if not changed:
            return
        cmd = parameter_curves(seg, grid + lead[ic], table.exponent, np.array([ic]))
        x[:, ic] = second_order_response(cmd, table.internal_rate_hz, tau[ic:ic + 1])[:, 0]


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
