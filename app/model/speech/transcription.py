"""The Transcription tool (SPEC step 7, paper section VI): time-stamped phonemes -> visemes.

The viseme inventory and the phoneme -> class table are data (``resources/speech/visemes.json``
and ``phoneme_classes.tsv``). The rules, in order:

1. Each phone becomes one unit; a diphthong becomes two monophthong units that share its
   interval in the proportions of the table (AY = AA 0.6 + IH 0.4). Silences and the gaps between
   phones become ``neutral``; neighbouring neutral units merge.
2. A vowel unit maps straight to its vowel viseme.
3. A consonant takes the lip variant (``_rounded`` / ``_widened``) of its class from the vowel
   context, inside its phrase (the run of units between two silences): the preceding unit if it
   is a vowel; else the following unit if it is a vowel; else (a consonant between consonants)
   the nearest preceding vowel; else the nearest following vowel; else the class's default lips.
4. Bilabial anticipation: the lips close before the sound, so the viseme of ``P B M`` starts
   ``bilabial_lead`` seconds earlier (its end stays at the acoustic release). The previous unit
   ends there instead; it never loses more than half of its duration, and times never go below
   the track start.
5. The tongue track: the intervals of ``L N D T`` (the table's ``tongue`` column), touching
   intervals merged, at their acoustic times.

Optionally (``min_pause`` > 0) an inner silence shorter than ``min_pause`` -- the 30-70 ms gaps
forced aligners leave between words -- is not a pause: the unit before it holds through it and
the lip context runs across it.

Pure Python; a one-hour track (~45 000 phones) transcribes in well under a second.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache

from app.errors import UserError
from app.model.speech.phonemes import (
    MAX_TIME,
    RESOURCES,
    SILENCE,
    TIME_EPS,
    PhonemeTrack,
    TrackError,
)

NEUTRAL = "neutral"
LIPS = ("rounded", "widened")


@dataclass(frozen=True)
class VisemeInstance:
    """One viseme on the time line. ``viseme``: one of :func:`viseme_inventory`; ``start`` and
    ``end`` in seconds (after bilabial anticipation); ``phoneme``: the ARPAbet phone it came from
    (a diphthong's two parts both name the diphthong; ``""`` for silence)."""

    viseme: str
    start: float
    end: float
    phoneme: str

    @property
    def time(self) -> float:
        """The key time used by the animation tool: the centre of the interval (s)."""
        return 0.5 * (self.start + self.end)

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class PhoneRule:
    """One row of ``phoneme_classes.tsv``."""

    phone: str
    kind: str                                  # consonant | vowel | diphthong | silence
    cls: str                                   # consonant class or vowel viseme name
    lips: str                                  # rounded | widened | neutral | ""
    parts: tuple[tuple[str, float], ...] = ()  # diphthongs: (monophthong, share)
    tongue: bool = False
    bilabial: bool = False


@lru_cache(maxsize=1)
def _inventory_rows() -> tuple[dict, ...]:
    data = json.loads((RESOURCES / "visemes.json").read_text(encoding="utf-8"))
    rows = tuple(data["visemes"])
    names = [r["name"] for r in rows]
    if len(names) != 20 or len(set(names)) != 20 or NEUTRAL not in names:
        raise ValueError("resources/speech/visemes.json must list 20 distinct visemes incl. neutral")
    return rows


def viseme_inventory() -> list[str]:
    """The 20 viseme names in table order (12 consonant, 7 vowel, neutral)."""
    return [r["name"] for r in _inventory_rows()]


def viseme_table() -> list[dict]:
    """The inventory rows: name, kind, class, lips, description."""
    return [dict(r) for r in _inventory_rows()]


@lru_cache(maxsize=1)
def phone_rules() -> dict[str, PhoneRule]:
    """The phoneme -> class table, validated against the inventory."""
    inventory = set(viseme_inventory())
    rules: dict[str, PhoneRule] = {}
    header = None
    for raw in (RESOURCES / "phoneme_classes.tsv").read_text(encoding="utf-8").splitlines():
        if not raw.strip() or raw.startswith("#"):
            continue
        cells = raw.split("\t")
        if header is None:
            header = cells
            continue
        row = dict(zip(header, cells + [""] * (len(header) - len(cells))))
        parts = tuple((p.split(":")[0], float(p.split(":")[1])) for p in row["parts"].split())
        rules[row["phone"]] = PhoneRule(row["phone"], row["kind"], row["class"], row["lips"],
                                        parts, row["tongue"] == "1", row["bilabial"] == "1")
    for r in rules.values():
        if r.kind == "consonant":
            missing = {f"{r.cls}_{lip}" for lip in LIPS} - inventory
            if missing or r.lips not in LIPS:
                raise ValueError(f"phoneme_classes.tsv: {r.phone}: visemes {missing} not in inventory")
        elif r.kind in ("vowel", "silence"):
            if r.cls not in inventory:
                raise ValueError(f"phoneme_classes.tsv: {r.phone}: {r.cls} not in inventory")
        elif r.kind == "diphthong":
            if abs(sum(s for _, s in r.parts) - 1) > 1e-6 or len(r.parts) != 2:
                raise ValueError(f"phoneme_classes.tsv: {r.phone}: parts must be two and sum to 1")
        else:
            raise ValueError(f"phoneme_classes.tsv: {r.phone}: unknown kind {r.kind!r}")
    for r in rules.values():
        for p, _ in r.parts:
            if rules.get(p) is None or rules[p].kind != "vowel":
                raise ValueError(f"phoneme_classes.tsv: {r.phone}: part {p} is not a vowel")
    return rules


def tongue_phones() -> frozenset[str]:
    """The phones that raise the tongue tip (the tongue cue set)."""
    return frozenset(p for p, r in phone_rules().items() if r.tongue)


@dataclass
class Transcription:
    """The time-stamped viseme list plus the tongue track, and the phonemes they came from.

    ``visemes``: sorted, contiguous where the phones were; ``tongue``: (start, end) seconds where
    the tongue tip rises."""

    visemes: list[VisemeInstance]
    tongue: list[tuple[float, float]]
    phonemes: PhonemeTrack
    bilabial_lead: float = 0.03
    meta: dict = field(default_factory=dict)
    min_pause: float = 0.0

    def to_json(self) -> dict:
        return {
            "format": "viseme-studio.transcription",
            "version": 1,
            "bilabial_lead": self.bilabial_lead,
            "min_pause": self.min_pause,
            "visemes": [[v.viseme, v.start, v.end, v.phoneme]
                        for v in self.visemes],
            "tongue": [[s, e] for s, e in self.tongue],
            "phonemes": self.phonemes.to_json(),
            "meta": self.meta,
        }

    @classmethod
    def from_json(cls, data: dict) -> Transcription:
        """The inverse of :meth:`to_json`, validating every field: :class:`UserError` naming it.

        Viseme and tongue intervals must be finite, non-negative, at most
        :data:`~app.model.speech.phonemes.MAX_TIME`, end after they start and be sorted; the bilabial
        lead and the minimum pause must lie in the ranges :func:`transcribe` accepts.
        """
        if not isinstance(data, dict) or data.get("format") != "viseme-studio.transcription":
            raise UserError("not a viseme-studio transcription (missing format tag)")
        version = data.get("version", 0)
        if type(version) is not int or version != 1:
            raise UserError(f"transcription version {version!r:.20} is not supported")
        names = set(viseme_inventory())

        def interval(what: str, i: int, s, e) -> tuple[float, float]:
            if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in (s, e)):
                raise UserError(f"{what} {i + 1}: times must be numbers (seconds)")
            s, e = float(s), float(e)
            if not (math.isfinite(s) and math.isfinite(e) and 0 <= s and e <= MAX_TIME):
                raise UserError(f"{what} {i + 1}: times must be finite, not negative and at most "
                                f"{MAX_TIME:.0f} s")
            if not e > s:
                raise UserError(f"{what} {i + 1}: ends before it starts")
            return s, e

        raw_visemes, raw_tongue = data.get("visemes"), data.get("tongue")
        if not isinstance(raw_visemes, list) or not isinstance(raw_tongue, list):
            raise UserError("broken transcription: 'visemes' and 'tongue' must be lists")
        visemes = []
        for i, row in enumerate(raw_visemes):
            if not (isinstance(row, list) and len(row) == 4 and isinstance(row[0], str)
                    and isinstance(row[3], str) and len(row[3]) <= 16):
                raise UserError(f"viseme {i + 1}: expected [viseme, start, end, phoneme]")
            name, s, e, ph = row
            if name not in names:
                raise TrackError(f"viseme {i + 1}: unknown viseme {name[:40]!r}", i)
            s, e = interval("viseme", i, s, e)
            if visemes and s < visemes[-1].start - TIME_EPS:
                raise UserError(f"visemes not sorted at {s:.3f} s (viseme {i + 1})")
            visemes.append(VisemeInstance(name, s, e, ph))
        tongue = []
        for i, row in enumerate(raw_tongue):
            if not (isinstance(row, list) and len(row) == 2):
                raise UserError(f"tongue interval {i + 1}: expected [start, end]")
            s, e = interval("tongue interval", i, *row)
            if tongue and s < tongue[-1][1] - TIME_EPS:
                raise UserError(f"tongue interval {i + 1}: overlaps the previous one or is not "
                                f"sorted")
            tongue.append((s, e))
        lead = data.get("bilabial_lead", 0.03)
        pause = data.get("min_pause", 0.0)
        for key, v, hi in (("bilabial_lead", lead, 0.5), ("min_pause", pause, 1.0)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= v <= hi:
                raise UserError(f"{key} must be a number of seconds in [0, {hi}], not "
                                f"{str(v)[:30]}")
        meta = data.get("meta", {})
        if not isinstance(meta, dict):
            raise UserError("broken transcription: 'meta' must be an object")
        if "phonemes" not in data:
            raise UserError("broken transcription: no 'phonemes'")
        return cls(visemes, tongue, PhonemeTrack.from_json(data["phonemes"]), float(lead),
                   dict(meta), float(pause))


@dataclass
class _Unit:
    phone: str      # the monophthong, consonant or SIL that decides the viseme
    origin: str     # the track's phone ("" for silence)
    start: float
    end: float


def _units(track: PhonemeTrack, rules: dict[str, PhoneRule], min_pause: float = 0.0
           ) -> list[_Unit]:
    units: list[_Unit] = []

    def add(phone: str, origin: str, start: float, end: float) -> None:
        if phone == SILENCE and units and units[-1].phone == SILENCE:
            units[-1].end = end
        else:
            units.append(_Unit(phone, origin, start, end))

    prev_end = None
    for p in track.phones:
        if prev_end is not None and p.start > prev_end + TIME_EPS:
            add(SILENCE, "", prev_end, p.start)
        rule = rules[p.label]
        if rule.kind == "diphthong":
            t = p.start
            for k, (mono, share) in enumerate(rule.parts):
                e = p.end if k == len(rule.parts) - 1 else t + share * p.duration
                add(mono, p.label, t, e)
                t = e
        elif rule.kind == "silence":
            add(SILENCE, "", p.start, p.end)
        else:
            add(p.label, p.label, p.start, p.end)
        prev_end = p.end
    if min_pause > 0:   # inner silences shorter than min_pause: the unit before holds through
        kept: list[_Unit] = []
        for i, u in enumerate(units):
            if (u.phone == SILENCE and 0 < i < len(units) - 1
                    and u.end - u.start < min_pause - TIME_EPS):
                kept[-1].end = u.end
            else:
                kept.append(u)
        units = kept
    return units


def _consonant_lips(units: list[_Unit], rules: dict[str, PhoneRule]) -> list[str | None]:
    """The lip variant of every consonant unit (None for the others), in linear time.

    A consonant takes the lips of the unit before it if that is a vowel; else of the unit after
    it if that is a vowel; else of the nearest preceding vowel of its phrase; else of the nearest
    following one; else its class's default.
    """
    n = len(units)
    kinds = [rules[u.phone].kind for u in units]
    lips = [rules[u.phone].lips for u in units]
    prev_vowel: list[int | None] = [None] * n   # nearest vowel before i inside the phrase
    last = None
    for i in range(n):
        prev_vowel[i] = last
        if kinds[i] == "silence":
            last = None
        elif kinds[i] == "vowel":
            last = i
    next_vowel: list[int | None] = [None] * n   # nearest vowel after i inside the phrase
    last = None
    for i in range(n - 1, -1, -1):
        next_vowel[i] = last
        if kinds[i] == "silence":
            last = None
        elif kinds[i] == "vowel":
            last = i
    out: list[str | None] = [None] * n
    for i in range(n):
        if kinds[i] != "consonant":
            continue
        if i > 0 and kinds[i - 1] == "vowel":
            out[i] = lips[i - 1]
        elif i + 1 < n and kinds[i + 1] == "vowel":
            out[i] = lips[i + 1]
        elif prev_vowel[i] is not None:
            out[i] = lips[prev_vowel[i]]
        elif next_vowel[i] is not None:
            out[i] = lips[next_vowel[i]]
        else:
            out[i] = lips[i]
    return out


def transcribe(track: PhonemeTrack, *, bilabial_lead: float = 0.03,
               min_pause: float = 0.0) -> Transcription:
    """Turn a phoneme track into time-stamped visemes and the tongue track.

    ``bilabial_lead``: seconds by which P B M visemes start before their sound (0 disables).
    ``min_pause``: inner silences shorter than this (s) are not pauses (0: every silence is).
    """
    if not bilabial_lead >= 0 or bilabial_lead > 0.5:
        raise UserError(f"bilabial lead must be between 0 and 0.5 s, not {bilabial_lead}")
    if not 0 <= min_pause <= 1.0:
        raise UserError(f"minimum pause must be between 0 and 1 s, not {min_pause}")
    rules = phone_rules()
    units = _units(track, rules, min_pause)
    consonant_lips = _consonant_lips(units, rules)
    names: list[str] = []
    for i, u in enumerate(units):
        rule = rules[u.phone]
        if rule.kind == "silence":
            names.append(NEUTRAL)
        elif rule.kind == "vowel":
            names.append(rule.cls)
        else:
            names.append(f"{rule.cls}_{consonant_lips[i]}")
    starts = [u.start for u in units]
    ends = [u.end for u in units]
    if bilabial_lead > 0:
        for i, u in enumerate(units):
            if not rules[u.phone].bilabial:
                continue
            if i == 0:
                lead = min(bilabial_lead, max(0.0, starts[0] - track.start))
                starts[0] -= lead
                continue
            lead = min(bilabial_lead, 0.5 * (starts[i] - starts[i - 1]))
            if abs(ends[i - 1] - starts[i]) <= TIME_EPS:   # contiguous: the previous one ends early
                starts[i] -= lead
                ends[i - 1] = starts[i]
            else:                                          # a gap before: grow into it
                starts[i] -= min(lead, starts[i] - ends[i - 1])
    visemes = [VisemeInstance(n, s, e, u.origin) for n, s, e, u in zip(names, starts, ends, units)]
    tongue: list[tuple[float, float]] = []
    tset = tongue_phones()
    for p in track.phones:
        if p.label in tset:
            if tongue and abs(tongue[-1][1] - p.start) <= TIME_EPS:
                tongue[-1] = (tongue[-1][0], p.end)
            else:
                tongue.append((p.start, p.end))
    return Transcription(visemes, tongue, track, bilabial_lead, min_pause=min_pause)


def frame_visemes(transcription: Transcription, times) -> list[str]:
    """The viseme at each of ``times`` (s): the instance covering it, ``neutral`` elsewhere."""
    import bisect

    vis = transcription.visemes
    starts = [v.start for v in vis]
    out = []
    for t in times:
        k = bisect.bisect_right(starts, t) - 1
        out.append(vis[k].viseme if k >= 0 and t < vis[k].end else NEUTRAL)
    return out


def viseme_agreement(reference: Transcription, other: Transcription, fps: float = 100.0,
                     end: float | None = None) -> float:
    """The share of frames (at ``fps``, from 0 to ``end``, default the later of the two ends)
    whose viseme is the same in both transcriptions."""
    end = max(reference.phonemes.end, other.phonemes.end) if end is None else end
    n = max(1, int(end * fps))
    times = [(i + 0.5) / fps for i in range(n)]
    a, b = frame_visemes(reference, times), frame_visemes(other, times)
    return sum(x == y for x, y in zip(a, b)) / n


def phone_for_viseme(name: str) -> str | None:
    """The internal phone that stands for viseme (or consonant class) ``name``: its first member
    phone (``bilabial_widened`` and ``bilabial`` -> P, ``vowel_open`` -> AA, ``neutral`` ->
    SIL), or None for an unknown name. A consonant's rounded or widened lips still come from
    the vowel context (rule 3), as for every consonant."""
    key = name.strip().lower()
    if key == NEUTRAL:
        return "SIL"
    for rule in phone_rules().values():
        if rule.kind == "vowel" and rule.cls == key:
            return rule.phone
        if rule.kind == "consonant" and key in (rule.cls, f"{rule.cls}_rounded",
                                                f"{rule.cls}_widened"):
            return rule.phone
    return None
