"""Targets per phoneme, and per phoneme in its context, beside the 20 visemes (issue 20).

The paper attracts the trajectory by one point per viseme. Twenty visemes pool phones that a
viewer sees apart: AA and AH share ``vowel_open`` (AA's target became 69 % of AA's own mean),
and the lingual class holds /s/ (jaw high) as well as /k/ and /l/ (jaw where the vowels leave
it). So the synthesis attracts each viseme instance by the most specific target the data
support, backing off:

1. the phoneme in its context: ``"AA|labial_other"``, the unit phone (a diphthong's part is its
   monophthong: AY = AA + IH) with the classes of the phones before and after it
   (:data:`NEIGHBOUR_CLASSES`), when every reference person has at least
   :data:`MIN_CONTEXT_TOKENS` tokens of it;
2. the phoneme: ``"AA"``, with at least :data:`MIN_PHONE_TOKENS` tokens per person;
3. the viseme of the instance (the paper's point).

Beside the context, a token's *duration* decides how far it gets (short, unstressed tokens fall
short of their target: Lindblom's undershoot): each phone's tokens are split at the median
duration of that phone over all the reference persons (``"AA>0.16"``: tokens of more than
0.16 s, ``"AA<0.16"`` the others; the threshold is in the key, so that the synthesis can sort
an instance the same way). The order of preference is context with duration
(``"AA|labial_other>0.16"``), duration, context, phoneme, viseme. Without the duration split a
target per phoneme averages long and short tokens, and the face moves over a smaller range
than the speakers (the 5-95 % span of protrusion 0.72x, aperture 0.84x).

Each target is, like a viseme, the mean of the Viseme Space coordinates of the frames in the
middle third of each token, with its own covariance (shrunk towards the person's pooled
within-token covariance), which the spline's attraction uses. The 20 visemes stay what the
animator sees and edits on the timeline: an instance keeps its viseme name; only the point it
pulls towards is the finer one, and an animator's change of viseme uses that viseme's point.

Units: Viseme Space coordinates (SD).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

MIN_PHONE_TOKENS = 2
MIN_CONTEXT_TOKENS = 4
PRIOR_FRAMES = 4.0
COV_FLOOR = 1e-3
SEP = "|"

_VOWEL_CLASS = {"AA": "open", "AE": "open", "AH": "open", "AO": "open", "AW": "open",
                "AY": "open", "EH": "open", "UW": "round", "UH": "round", "OW": "round",
                "OY": "round", "ER": "round", "IY": "close", "IH": "close", "EY": "close"}
_LABIAL = frozenset({"P", "B", "M", "F", "V", "W"})
NEIGHBOUR_CLASSES = ("sil", "open", "round", "close", "labial", "other")


def neighbour_class(phone: str) -> str:
    """The coarse class of a neighbouring phone: silence, open / rounded / close vowel, labial
    consonant (p b m f v w) or another consonant."""
    p = str(phone).upper().rstrip("012")
    if p in ("", "SIL", "SP"):
        return "sil"
    if p in _VOWEL_CLASS:
        return _VOWEL_CLASS[p]
    return "labial" if p in _LABIAL else "other"


def unit_phone(phone: str, viseme: str) -> str | None:
    """The phone whose target an instance (or frame) of ``viseme`` from ``phone`` takes: the
    phone itself, for a diphthong the part whose viseme is ``viseme``; None for silence."""
    from app.model.speech.transcription import phone_rules

    rules = phone_rules()
    p = str(phone).upper().rstrip("012")
    r = rules.get(p)
    if r is None or r.kind == "silence" or viseme == "neutral":
        return None
    if r.kind == "diphthong":
        for part, _ in r.parts:
            if rules[part].cls == viseme:
                return part
        return None                 # a frame the bilabial lead gave to the next viseme
    return p


def context_key(unit: str, left: str, right: str) -> str:
    return f"{unit}{SEP}{neighbour_class(left)}_{neighbour_class(right)}"


def duration_key(key: str, duration: float, threshold: float) -> str:
    """``key`` with the token's duration class at ``threshold`` s (in the key)."""
    return f"{key}{'>' if duration > threshold else '<'}{threshold:.2f}"


def _base(key: str) -> str:
    """The phone or context key without its duration class."""
    for c in "<>":
        if c in key:
            return key[:key.index(c)]
    return key


def duration_thresholds(persons: Sequence, fps: float = 25.0) -> dict[str, float]:
    """unit phone -> the median duration (s, to 0.01 s) of its tokens over the persons'
    frames (``.phones``, ``.visemes``, ``.takes``, ``.fps``)."""
    durs: dict[str, list[float]] = {}
    for d in persons:
        rate = float(getattr(d, "fps", fps) or fps)
        for unit, _, s, e, _ in _tokens(list(d.phones), list(d.visemes), d.takes):
            if unit is not None:
                durs.setdefault(unit, []).append((e - s) / rate)
    return {u: round(float(np.median(v)), 2) for u, v in durs.items()}


def _edge(phone: str, side: int) -> str:
    """The part of a diphthong that touches a neighbour (``side`` -1: its end, 0: its start)."""
    from app.model.speech.transcription import phone_rules

    r = phone_rules().get(str(phone).upper().rstrip("012"))
    return r.parts[side][0] if r is not None and r.kind == "diphthong" else phone


def _tokens(phones: Sequence[str], visemes: Sequence[str], takes: np.ndarray):
    """Runs of one phone within one take, a diphthong split into its parts by the frames'
    visemes: ``[(unit phone or None, phone, start, end, take)]``."""
    from app.model.speech.transcription import phone_rules

    rules = phone_rules()
    diph = {p for p, r in rules.items() if r.kind == "diphthong"}
    out = []
    n = len(phones)
    start = 0
    tk = np.asarray(takes)
    for i in range(1, n + 1):
        if i == n or phones[i] != phones[start] or tk[i] != tk[start] or \
                (phones[i] in diph and visemes[i] != visemes[start]):
            mid = (start + i - 1) // 2
            out.append((unit_phone(phones[start], visemes[mid]), phones[start], start, i, tk[start]))
            start = i
    return out


def target_points(coords: np.ndarray, phones: Sequence[str], visemes: Sequence[str],
                  takes: np.ndarray, *, prior_frames: float = PRIOR_FRAMES,
                  thresholds: dict[str, float] | None = None, fps: float = 25.0) -> dict:
    """One person's targets ``key -> (mean (d,), cov (d, d), frames, tokens)`` from the (T, d)
    coordinates of its frames, with their phone and viseme labels and takes; ``thresholds``
    (unit phone -> s, :func:`duration_thresholds`) adds the duration classes."""
    c = np.asarray(coords, dtype=np.float64)
    toks = _tokens(list(phones), list(visemes), takes)
    groups: dict[str, list[np.ndarray]] = {}
    for k, (unit, _, s, e, take) in enumerate(toks):
        if unit is None:
            continue
        length = e - s
        centre = s + 0.5 * (length - 1)
        half = max(0.5, (length - 1) / 6.0)
        idx = np.array([j for j in range(s, e) if abs(j - centre) <= half + 1e-9])
        left = _edge(toks[k - 1][1], -1) if k > 0 and toks[k - 1][4] == take else "SIL"
        right = _edge(toks[k + 1][1], 0) if k + 1 < len(toks) and toks[k + 1][4] == take \
            else "SIL"
        ctx = context_key(unit, left, right)
        groups.setdefault(unit, []).append(idx)
        groups.setdefault(ctx, []).append(idx)
        if thresholds and unit in thresholds:
            dur = length / float(fps)
            groups.setdefault(duration_key(unit, dur, thresholds[unit]), []).append(idx)
            groups.setdefault(duration_key(ctx, dur, thresholds[unit]), []).append(idx)
    keep = {key: toks_ for key, toks_ in groups.items()
            if len(toks_) >= (MIN_CONTEXT_TOKENS if SEP in key else MIN_PHONE_TOKENS)}
    if not keep:
        return {}
    d = c.shape[1]
    phone_keys = [k for k in keep if SEP not in k and _base(k) == k]
    dev = [c[np.concatenate(keep[k])] - c[np.concatenate(keep[k])].mean(0) for k in phone_keys]
    dev = np.concatenate(dev) if dev else np.zeros((0, d))
    pooled = dev.T @ dev / max(len(dev) - len(phone_keys), 1)
    out = {}
    for key, idx_list in keep.items():
        x = c[np.concatenate(idx_list)]
        m = len(x)
        if m < 2:
            continue
        s = (x - x.mean(0)).T @ (x - x.mean(0)) / m
        cov = (m * s + prior_frames * pooled) / (m + prior_frames) + COV_FLOOR * np.eye(d)
        out[key] = (x.mean(axis=0), cov, m, len(idx_list))
    return out


def instance_keys(instances: Sequence, thresholds: dict[str, float] | None = None
                  ) -> list[list[str]]:
    """For each viseme instance (``.viseme``, ``.phoneme``, ``.start``, ``.end``) the target
    keys to try, most specific first (context with duration, duration, context, phone; the
    duration classes when ``thresholds`` has the phone); the caller falls back on the viseme."""
    units = [unit_phone(v.phoneme, v.viseme) if v.phoneme else None for v in instances]
    phones = [v.phoneme if u is not None else "SIL" for v, u in zip(instances, units)]
    out = []
    for k, u in enumerate(units):
        if u is None:
            out.append([])
            continue
        # the neighbour of a diphthong part is the other part's monophthong
        left = units[k - 1] if k > 0 and units[k - 1] else (phones[k - 1] if k > 0 else "SIL")
        right = units[k + 1] if k + 1 < len(units) and units[k + 1] else \
            (phones[k + 1] if k + 1 < len(units) else "SIL")
        if k > 0 and instances[k].start - instances[k - 1].end > 1e-6:
            left = "SIL"                                   # a gap before it is a pause
        if k + 1 < len(units) and instances[k + 1].start - instances[k].end > 1e-6:
            right = "SIL"
        ctx = context_key(u, left, right)
        if thresholds and u in thresholds:
            dur = float(instances[k].end - instances[k].start)
            out.append([duration_key(ctx, dur, thresholds[u]), duration_key(u, dur, thresholds[u]),
                        ctx, u])
        else:
            out.append([ctx, u])
    return out


def thresholds_of(keys) -> dict[str, float]:
    """unit phone -> duration threshold (s), read back from target keys (``"AA>0.16"``)."""
    out = {}
    for k in keys:
        for c in "<>":
            if c in k and SEP not in k:
                out[k[:k.index(c)]] = float(k[k.index(c) + 1:])
    return out
