"""The internal phoneme track: time-stamped ARPAbet phones (stress dropped), optionally with words.

Every phoneme source (TextGrid, HTK/Festival labels, TSV, MBROLA ``.pho``, forced alignment,
speech synthesis) ends up as one :class:`PhonemeTrack`. Its phone set is the 39 CMU ARPAbet
phones without stress digits plus ``SIL`` for silence, pauses and noise. Foreign labels are
mapped to it by the tables in ``resources/speech/`` (IPA, espeak-ng mnemonics, MBROLA names,
extended ARPAbet aliases); :func:`to_arpabet` does the mapping.

Times are seconds. A track is sorted and free of overlaps; gaps between phones are allowed and
mean silence. Construction validates and raises :class:`TrackError`, which carries the index of
the offending phone so that file readers can translate it to a line number.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

from app.errors import UserError

RESOURCES = Path(__file__).resolve().parents[3] / "resources" / "speech"

#: The 39 CMU ARPAbet phones, without stress.
ARPABET: tuple[str, ...] = (
    "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH",
    "IH", "IY", "JH", "K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH",
    "UH", "UW", "V", "W", "Y", "Z", "ZH",
)
SILENCE = "SIL"
#: Every label a :class:`Phone` may carry.
PHONE_SET: frozenset[str] = frozenset(ARPABET) | {SILENCE}

#: Interval end points closer than this (s) count as touching.
TIME_EPS = 1e-6
#: The longest time a track may reach (s): 24 hours. Later times are a broken file, not speech.
MAX_TIME = 24 * 3600.0
#: The longest phone label (characters) a reader accepts; longer is a broken file.
MAX_LABEL_LEN = 64


class TrackError(UserError):
    """A phoneme track that breaks the rules (unknown phone, unsorted, overlapping, empty).

    ``index`` is the position of the offending phone (or word) in the list handed in, or None.
    ``detail`` is the problem without the "phone 3 (0.100-0.200 s)" prefix, with what to do, for
    file readers that name the place themselves; ``other`` is the index of the phone it clashes
    with (the previous one, for overlaps and order), or None; ``what``: ``"phone"`` or
    ``"word"``, the list ``index`` points into.
    """

    def __init__(self, problem: str, index: int | None = None, *, detail: str | None = None,
                 other: int | None = None, what: str = "phone"):
        self.problem = problem
        self.index = index
        self.what = what
        self.detail = detail if detail is not None else problem
        self.other = other
        super().__init__(problem)


class UnknownPhone(UserError):
    """A label that no table maps to the internal phone set."""

    def __init__(self, label: str, alphabet: str):
        self.label = label
        self.alphabet = alphabet
        self.index: int | None = None
        super().__init__(f"unknown {alphabet} phone {label!r}")


@dataclass(frozen=True, slots=True)
class Phone:
    """One phone: ``label`` in :data:`PHONE_SET`, from ``start`` to ``end`` seconds."""

    label: str
    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True, slots=True)
class Word:
    """One word of the transcript, from ``start`` to ``end`` seconds."""

    text: str
    start: float
    end: float


def _check_intervals(items, what: str) -> None:
    def fail(i: int, detail: str, other: int | None = None):
        it = items[i]
        where = (f"{what} {i + 1} ({it.start:.3f}-{it.end:.3f} s)"
                 if isinstance(it.start, int | float) and isinstance(it.end, int | float)
                 else f"{what} {i + 1}")
        raise TrackError(f"{where}: {detail}", i, detail=detail, other=other, what=what)

    prev_end = None
    for i, it in enumerate(items):
        if not (isinstance(it.start, int | float) and isinstance(it.end, int | float)):
            fail(i, "times must be numbers (seconds)")
        if it.start != it.start or it.end != it.end or it.start < -TIME_EPS \
                or abs(it.start) == float("inf") or abs(it.end) == float("inf"):
            fail(i, "times must be finite and not negative: fix this interval's times")
        if it.end > MAX_TIME:
            fail(i, f"ends after {MAX_TIME / 3600:.0f} hours ({it.end:.6g} s): the times are "
                    f"broken (or not in seconds); fix them")
        if it.end <= it.start + TIME_EPS:
            fail(i, "ends before it starts (or has no duration): fix its end time or remove it")
        if prev_end is not None and it.start < prev_end - TIME_EPS:
            prev = items[i - 1]
            if it.start < prev.start - TIME_EPS:
                fail(i, f"starts before the previous {what} ({prev.start:.3f} s): the intervals "
                        f"are not sorted; sort them by start time", i - 1)
            fail(i, f"overlaps the previous {what} ({prev.start:.3f}-{prev.end:.3f} s): each "
                    f"{what} must start at or after the end of the previous one; fix the times",
                 i - 1)
        prev_end = it.end


@dataclass
class PhonemeTrack:
    """Time-stamped phones, sorted and not overlapping.

    ``phones``: list of :class:`Phone`; ``words``: optional list of :class:`Word` (sorted, not
    overlapping; their times need not coincide with phone boundaries); ``source``: free text
    naming where the track came from (a file, "pocketsphinx", "espeak-ng"). Times are finite,
    non-negative and at most :data:`MAX_TIME`; each interval ends after it starts.
    """

    phones: list[Phone]
    words: list[Word] = field(default_factory=list)
    source: str = ""
    #: problems worth telling the user that did not stop the reading (one line each)
    warnings: list[str] = field(default_factory=list, compare=False)

    def __post_init__(self):
        self.phones = list(self.phones)
        self.words = list(self.words)
        if not self.phones:
            raise TrackError("the phoneme track is empty (no phones)")
        for i, p in enumerate(self.phones):
            if p.label not in PHONE_SET:
                detail = (f"{p.label!r} is not an internal phone (ARPAbet without stress, or "
                          f"SIL)")
                raise TrackError(f"phone {i + 1} ({p.start:.3f} s): {detail}", i, detail=detail)
        _check_intervals(self.phones, "phone")
        _check_intervals(self.words, "word")

    @property
    def start(self) -> float:
        return self.phones[0].start

    @property
    def end(self) -> float:
        return self.phones[-1].end

    @property
    def duration(self) -> float:
        return self.end - self.start

    def labels(self) -> list[str]:
        return [p.label for p in self.phones]

    def speech_phones(self) -> list[Phone]:
        """The phones that are not silence."""
        return [p for p in self.phones if p.label != SILENCE]

    def to_json(self) -> dict:
        return {
            "source": self.source,
            "phones": [[p.label, p.start, p.end] for p in self.phones],
            "words": [[w.text, w.start, w.end] for w in self.words],
        }

    @classmethod
    def from_json(cls, data: dict) -> PhonemeTrack:
        """The inverse of :meth:`to_json`; :class:`TrackError` naming the entry that is wrong."""
        if not isinstance(data, dict):
            raise TrackError("not a phoneme track: expected an object with 'phones'")
        if not isinstance(data.get("phones"), list):
            raise TrackError("not a phoneme track: 'phones' must be a list of [label, start, "
                             "end]")
        words_raw = data.get("words", [])
        if not isinstance(words_raw, list):
            raise TrackError("not a phoneme track: 'words' must be a list of [text, start, end]")
        source = data.get("source", "")
        if not isinstance(source, str):
            raise TrackError("not a phoneme track: 'source' must be a string")
        phones = [Phone(*_triple(e, i, "phones")) for i, e in enumerate(data["phones"])]
        words = [Word(*_triple(e, i, "words")) for i, e in enumerate(words_raw)]
        return cls(phones, words=words, source=source[:1000])


def _triple(e, i: int, what: str) -> tuple[str, float, float]:
    """One ``[label, start, end]`` entry of a track's JSON, checked."""
    if (not isinstance(e, list) or len(e) != 3 or not isinstance(e[0], str)
            or len(e[0]) > MAX_LABEL_LEN
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in e[1:])):
        raise TrackError(f"not a phoneme track: {what}[{i}] must be [label, start s, end s] "
                         f"(a short string and two numbers)", i,
                         what="word" if what == "words" else "phone")
    try:
        return e[0], float(e[1]), float(e[2])
    except OverflowError:
        raise TrackError(f"not a phoneme track: {what}[{i}]: a time is too large", i) from None


# --------------------------------------------------------------------------------- label tables
def _read_table(name: str) -> dict[str, tuple[str, ...]]:
    """Read ``resources/speech/<name>``: symbol TAB phones (space separated, may be empty)."""
    table: dict[str, tuple[str, ...]] = {}
    for raw in (RESOURCES / name).read_text(encoding="utf-8").splitlines():
        if not raw.strip() or raw.startswith("#") and "\t" not in raw:
            continue
        sym, _, rhs = raw.partition("\t")
        phones = tuple(rhs.split())
        bad = [p for p in phones if p not in PHONE_SET]
        if bad:  # a broken resource is a programming error, not a user error
            raise ValueError(f"{name}: {sym!r} maps to unknown phones {bad}")
        table[sym] = phones
    return table


@cache
def label_table(alphabet: str) -> dict[str, tuple[str, ...]]:
    """The mapping table of one alphabet: ``"arpabet"`` (aliases), ``"ipa"``, ``"espeak"``,
    ``"mbrola"``. Symbol -> tuple of internal phones (empty tuple: no phone of its own)."""
    files = {"arpabet": "arpabet_aliases.tsv", "ipa": "ipa_arpabet.tsv",
             "espeak": "espeak_arpabet.tsv", "mbrola": "mbrola_arpabet.tsv"}
    if alphabet not in files:
        raise ValueError(f"unknown alphabet {alphabet!r}; use one of {sorted(files)}")
    return _read_table(files[alphabet])


_STRESS = re.compile(r"^([A-Za-z]+)[012]$")
# stress, length, tie bars, syllabic, palatalised, labialised, aspirated, nasalised, unreleased ...
_IPA_DROP = dict.fromkeys(map(ord, "ˈˌːˑ\u0361\u035c\u0329\u030d\u0303\u031a\u02b2\u02b7\u02b0\u02e0\u02de\u0325\u032a\u0306.‿"))
_ESPEAK_DROP = dict.fromkeys(map(ord, "',;%=_!:|"))


_KEYS_BY_LENGTH: dict[int, tuple[dict, dict[int, frozenset[str]]]] = {}


def _keys_by_length(table: dict[str, tuple[str, ...]]) -> dict[int, frozenset[str]]:
    """The table's non-empty symbols grouped by length, longest first (cached per table)."""
    hit = _KEYS_BY_LENGTH.get(id(table))
    if hit is not None and hit[0] is table:
        return hit[1]
    by_len: dict[int, set[str]] = {}
    for k in table:
        if k:
            by_len.setdefault(len(k), set()).add(k)
    keys = {n: frozenset(v) for n, v in sorted(by_len.items(), reverse=True)}
    _KEYS_BY_LENGTH[id(table)] = (table, keys)
    return keys


def _longest_match(text: str, table: dict[str, tuple[str, ...]]) -> tuple[str, ...] | None:
    """Greedy longest-prefix segmentation of ``text`` into table symbols (None if impossible);
    linear in ``len(text)`` times the number of distinct symbol lengths."""
    if len(text) > MAX_LABEL_LEN:
        return None
    keys = _keys_by_length(table)
    out: list[str] = []
    i = 0
    while i < len(text):
        for n, ks in keys.items():
            if text[i:i + n] in ks:
                out.extend(table[text[i:i + n]])
                i += n
                break
        else:
            return None
    return tuple(out)


def arpabet_label(label: str) -> tuple[str, ...] | None:
    """ARPAbet (stress digits allowed, any case, aliases such as AX or sp) -> internal phones."""
    s = label.strip()
    m = _STRESS.match(s)
    if m:
        s = m.group(1)
    up = s.upper()
    if up in PHONE_SET:
        return (up,)
    aliases = label_table("arpabet")
    if up in aliases:
        return aliases[up]
    if s == "":
        return (SILENCE,)
    return None


def ipa_label(label: str) -> tuple[str, ...] | None:
    """An IPA phone or IPA string -> internal phones, or None if it cannot be read."""
    table = label_table("ipa")
    s = label.strip()
    if s in table:
        return table[s]
    stripped = s.translate(_IPA_DROP)
    if stripped in table:
        return table[stripped]
    if not stripped:
        return None
    return _longest_match(stripped, table)


def espeak_label(label: str) -> tuple[str, ...] | None:
    """An espeak-ng mnemonic (or an unseparated mnemonic string like ``"p'i:t#3"``) -> phones."""
    table = label_table("espeak")
    s = label.strip()
    if s in table:
        return table[s]
    # keep ':' inside known symbols ("i:", "3:"); remove stress and pause marks
    cleaned = re.sub(r"_[!:]*|[',;%=|]", "", s)
    if cleaned in table:
        return table[cleaned]
    if not cleaned:
        return ()
    return _longest_match(cleaned, table)


def mbrola_label(label: str) -> tuple[str, ...] | None:
    """An MBROLA phoneme name (English voices) -> phones; falls back on espeak and ARPAbet."""
    table = label_table("mbrola")
    s = label.strip()
    if s in table:
        return table[s]
    return espeak_label(s) if espeak_label(s) is not None else arpabet_label(s)


@lru_cache(maxsize=1)
def _silence_labels() -> frozenset[str]:
    return frozenset([""] + [k for k, v in label_table("arpabet").items() if v == (SILENCE,)])


_READERS = {"arpabet": arpabet_label, "ipa": ipa_label, "espeak": espeak_label,
            "mbrola": mbrola_label}


def to_arpabet(label: str, alphabet: str = "auto") -> tuple[str, ...]:
    """Map one label to internal phones (a tuple; empty for sounds without a viseme of their own,
    such as the glottal stop). ``alphabet``: ``"arpabet"``, ``"ipa"``, ``"espeak"``,
    ``"mbrola"`` or ``"auto"`` (ARPAbet first, then IPA). Raises :class:`UnknownPhone` (also
    for a label longer than :data:`MAX_LABEL_LEN`)."""
    if len(label) > MAX_LABEL_LEN:
        raise UnknownPhone(label[:MAX_LABEL_LEN] + "...", "ARPAbet/IPA" if alphabet == "auto"
                           else alphabet)
    if label.strip().upper() in _silence_labels():
        return (SILENCE,)
    if alphabet == "auto":
        out = arpabet_label(label)
        if out is None:
            out = ipa_label(label)
    else:
        if alphabet not in _READERS:
            raise ValueError(f"unknown alphabet {alphabet!r}")
        out = _READERS[alphabet](label)
    if out is None:
        raise UnknownPhone(label, "ARPAbet/IPA" if alphabet == "auto" else alphabet)
    return out


#: Labels that stand for a pause or an unknown stretch, not a phone (other aligners' and
#: annotators' placeholders); labels made only of punctuation count too (``#``, ``_``, ``...``).
PLACEHOLDERS: frozenset[str] = frozenset({
    "spn", "<unk>", "unk", "<p>", "<eps>", "<spn>", "<noise>", "<nsn>", "<v-noise>", "<vocnoise>",
    "[noise]", "[laughter]", "[laugh]", "[unk]", "<laugh>", "<breath>", "<cough>", "{lg}",
    "{ns}", "{br}", "+spn+", "+nsn+", "+breath+", "+cough+", "+laugh+", "xxx", "null", "nil",
})
#: Silence labels that are no placeholder (read as silence without a warning).
_PLAIN_SILENCE = frozenset({"sil", "sp", "pau", "h#", "<sil>", "<sp>", "silence"})


def is_placeholder(label: str) -> bool:
    """True for a label that is a pause or unknown placeholder rather than a phone: one of
    :data:`PLACEHOLDERS`, a bracketed annotation (``<...>``, ``[...]``, ``{...}``) or only
    punctuation and symbols (except the SAMPA / MBROLA phones ``@`` and ``{``). The empty label and plain silence labels (``sil``, ``sp``, ``pau``,
    ``h#`` ...) are silence, not placeholders."""
    s = label.strip()
    if not s or s.lower() in _PLAIN_SILENCE:
        return False
    if s.lower() in PLACEHOLDERS or re.fullmatch(r"<[^<>]*>|\[[^\[\]]*\]|\{[^{}]*\}", s):
        return True
    if any(ch.isalnum() for ch in s):
        return False
    # SAMPA / MBROLA phones written in punctuation (``@`` schwa, ``{`` ae) are real phones
    return label_table("mbrola").get(s, (SILENCE,)) in ((SILENCE,), ())


def guess_alphabet(labels: list[str]) -> str:
    """``"arpabet"`` if every label reads as ARPAbet (or silence), else ``"ipa"``; placeholders
    (:func:`is_placeholder`) do not count."""
    return "arpabet" if all(arpabet_label(lab) is not None for lab in labels
                            if not is_placeholder(lab)) else "ipa"


def expand_labels(items: list[tuple[str, float, float]], alphabet: str = "auto"
                  ) -> list[tuple[Phone, int]]:
    """Map (label, start, end) items to internal phones.

    A label that maps to several phones (``"EL"`` -> AH L) has its interval split evenly; one
    that maps to none (the glottal stop) gives its time to the previous phone (the next one if it
    is first). Consecutive silences merge. Returns (phone, index of the item it came from).
    Raises :class:`UnknownPhone` with ``.index`` set to the offending item.
    """
    return list(iter_expanded(items, alphabet))


def iter_expanded(items: Iterable[tuple[str, float, float]], alphabet: str = "auto",
                  overrides: dict[str, tuple[str, ...]] | None = None
                  ) -> Iterator[tuple[Phone, int]]:
    """:func:`expand_labels` one phone at a time (for long tracks read from files: no list of
    all items nor of all results is needed). ``overrides``: label -> internal phones, taken
    before the alphabet's tables (a user's phone map, placeholders read as silence)."""
    last: tuple[Phone, int] | None = None  # held back: the next item may extend it
    pending_start: float | None = None
    # labels repeat: map each distinct one once
    mapped: dict[str, tuple[str, ...]] = dict(overrides or {})
    for i, (label, start, end) in enumerate(items):
        phones = mapped.get(label)
        if phones is None:
            try:
                phones = mapped[label] = to_arpabet(label, alphabet)
            except UnknownPhone as err:
                err.index = i
                raise
        if pending_start is not None:
            start = pending_start
            pending_start = None
        if not phones:
            if last is not None and abs(last[0].end - start) <= TIME_EPS:
                last = (Phone(last[0].label, last[0].start, end), last[1])
            else:
                pending_start = start
            continue
        step = (end - start) / len(phones)
        for k, lab in enumerate(phones):
            s = start + k * step
            e = end if k == len(phones) - 1 else start + (k + 1) * step
            if (lab == SILENCE and last is not None and last[0].label == SILENCE
                    and abs(last[0].end - s) <= TIME_EPS):
                last = (Phone(SILENCE, last[0].start, e), last[1])
            else:
                if last is not None:
                    yield last
                last = (Phone(lab, s, e), i)
    if last is not None:
        yield last


# --------------------------------------------------------------------------------- comparison
def match_phones(reference: list[Phone], hypothesis: list[Phone]) -> list[tuple[int, int]]:
    """Pair the phones of two tracks by a minimum-edit alignment of their label sequences
    (substitutions pair, insertions and deletions do not). Returns (ref index, hyp index)."""
    a = [p.label for p in reference]
    b = [p.label for p in hypothesis]
    n, m = len(a), len(b)
    cost = [[0] * (m + 1) for _ in range(n + 1)]
    for i in range(n + 1):
        cost[i][0] = i
    for j in range(m + 1):
        cost[0][j] = j
    for i in range(1, n + 1):
        ai, row, prev = a[i - 1], cost[i], cost[i - 1]
        for j in range(1, m + 1):
            row[j] = min(prev[j] + 1, row[j - 1] + 1, prev[j - 1] + (ai != b[j - 1]))
    pairs = []
    i, j = n, m
    while i > 0 and j > 0:
        if cost[i][j] == cost[i - 1][j - 1] + (a[i - 1] != b[j - 1]):
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif cost[i][j] == cost[i - 1][j] + 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def boundary_differences(reference: PhonemeTrack, hypothesis: PhonemeTrack) -> dict:
    """Compare the phone boundaries of two tracks of the same speech (silence ignored).

    The speech phones are paired by :func:`match_phones`; every pair contributes the
    difference of its start times and of its end times. Returns ``differences`` ((k,) signed s,
    hypothesis minus reference, as a list), ``median_abs``, ``within_20ms``, ``within_50ms``
    (shares in [0, 1]), ``matched`` (pairs), ``reference_phones``, ``same_label`` (share of
    pairs with equal labels).
    """
    ref = reference.speech_phones()
    hyp = hypothesis.speech_phones()
    pairs = match_phones(ref, hyp)
    diffs = []
    for i, j in pairs:
        diffs.append(hyp[j].start - ref[i].start)
        diffs.append(hyp[j].end - ref[i].end)
    absd = sorted(abs(d) for d in diffs)
    k = len(absd)
    median = (absd[k // 2] if k % 2 else 0.5 * (absd[k // 2 - 1] + absd[k // 2])) if k else float("nan")
    return {
        "differences": diffs,
        "median_abs": median,
        "within_20ms": sum(d <= 0.020 + 1e-9 for d in absd) / k if k else 0.0,
        "within_50ms": sum(d <= 0.050 + 1e-9 for d in absd) / k if k else 0.0,
        "matched": len(pairs),
        "reference_phones": len(ref),
        "same_label": sum(ref[i].label == hyp[j].label for i, j in pairs) / max(1, len(pairs)),
    }
