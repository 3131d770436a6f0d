"""Phoneme files to and from :class:`~app.model.speech.phonemes.PhonemeTrack`.

Formats (reader / writer):

* Praat TextGrid (Montreal Forced Aligner output: a ``words`` and a ``phones`` tier, ARPAbet with
  stress digits or IPA) -- :func:`read_textgrid` / :func:`write_textgrid`, via praatio;
* HTK label files (``start end label``, times in 100 ns units, or seconds) and Festival label
  files (header, ``#``, then ``end colour label``) -- :func:`read_lab` / :func:`write_lab`;
* TSV/CSV tables ``start, end, phone`` (seconds; optional header naming the columns) --
  :func:`read_table` / :func:`write_table`;
* espeak-ng / MBROLA ``.pho`` (one phoneme a line: name, duration in ms, pitch points) --
  :func:`read_pho` / :func:`write_pho`.

:func:`read_phonemes` picks the reader from the file name. Every problem is an
:class:`~app.errors.InputFileError` naming the file, the line (or tier and interval) and what is
wrong. Writers are atomic (temporary file in the same folder, then replace).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import tempfile
from array import array
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.speech.phonemes import (
    MAX_LABEL_LEN,
    MAX_TIME,
    SILENCE,
    PhonemeTrack,
    TrackError,
    UnknownPhone,
    Word,
    arpabet_label,
    guess_alphabet,
    is_placeholder,
    iter_expanded,
)

HTK_UNIT = 1e-7


# ----------------------------------------------------------------------------------- helpers
def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 text to ``path`` through a temporary file in the same folder (only a regular
    file or nothing is replaced, see :func:`app.io.atomic.check_target`)."""
    from app.io import atomic

    path = Path(path)
    if not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    atomic.atomic_write_text(path, text)
    return path


_MAGIC = ((b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"GIF8", "a GIF image"),
          (b"RIFF", "a RIFF file (WAV audio?)"), (b"fLaC", "FLAC audio"), (b"OggS", "Ogg audio"),
          (b"ID3", "MP3 audio"), (b"%PDF", "a PDF document"), (b"PK\x03\x04", "a ZIP archive"),
          (b"\x93NUMPY", "a NumPy array"))


def _binary_problem(raw: bytes, what: str) -> str | None:
    """Why ``raw`` cannot be a ``what`` text file (empty, a known binary format), or None."""
    if not raw.strip():
        return f"the file is empty{' (0 bytes)' if not raw else ''}: expected {what}"
    for magic, name in _MAGIC:
        if raw.startswith(magic):
            return f"this is {name}, not {what}: pick the right file"
    return None


#: The largest phoneme file read (bytes); a one-hour track is about 1 MB.
MAX_FILE_BYTES = 64 * 1024 * 1024
#: The longest cell (characters) of a time column; longer is not a time.
_MAX_NUMBER_LEN = 40


def _read_raw(path: Path, what: str) -> bytes:
    """The bytes of a regular file of at most MAX_FILE_BYTES (InputFileError otherwise)."""
    from app.guarded import read_regular_bytes

    if path.is_dir():
        raise InputFileError(path, f"this is a folder, not {what}")
    return read_regular_bytes(path, what, max_bytes=MAX_FILE_BYTES)


def _read_text(path: Path, what: str = "a text file") -> str:
    """The whole text of a small file (JSON); line formats use :func:`_lines` instead."""
    raw = _read_raw(path, what)
    problem = _head_problem(raw, what) or _binary_problem(raw, what)
    if problem:
        raise InputFileError(path, problem)
    enc = "utf-16" if raw.startswith((b"\xff\xfe", b"\xfe\xff")) else "utf-8-sig"
    try:
        return raw.decode(enc)
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1 if enc != "utf-16" else None
        raise InputFileError(path, f"not UTF-8 text (byte {err.start}): a binary file, or "
                                   f"text in another encoding; save it as UTF-8",
                             line=line) from None


def _head_problem(head: bytes, what: str) -> str | None:
    """Why a file starting with ``head`` is not a ``what`` (a TextGrid, a known binary)."""
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return f"this is {name}, not {what}: pick the right file"
    enc = "utf-16" if head.startswith((b"\xff\xfe", b"\xfe\xff")) else "utf-8"
    text = head[:600].decode(enc, errors="replace")
    if "ooTextFile" in text[:200] and "TextGrid" in text[:300]:
        return f"this is a Praat TextGrid, not {what}: read it as a TextGrid (transcribe --textgrid)"
    return None


def _lines(path: Path, what: str):
    """(line number, text) of a line-based file, streamed (a 50 MB label file is never held
    whole, nor split into a list of lines)."""
    from app.guarded import iter_text_lines

    if path.is_dir():
        raise InputFileError(path, f"this is a folder, not {what}")
    return iter_text_lines(path, what, max_bytes=MAX_FILE_BYTES,
                           check_head=lambda head: _head_problem(head, what))


class _Items:
    """(label, start s, end s) items read from a file and the line each came from, stored
    compactly: labels shared (they repeat), times and line numbers in arrays."""

    def __init__(self):
        self.labels: list[str] = []
        self.starts = array("d")
        self.ends = array("d")
        self.where = array("q")
        self._known: dict[str, str] = {}

    def append(self, label: str, start: float, end: float, line: int) -> None:
        self.labels.append(self._known.setdefault(label, label))
        self.starts.append(start)
        self.ends.append(end)
        self.where.append(line)

    def scale(self, factor: float) -> None:
        for a in (self.starts, self.ends):
            np.frombuffer(a, dtype=np.float64)[:] *= factor

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, i: int) -> tuple[str, float, float]:
        return self.labels[i], self.starts[i], self.ends[i]

    def __iter__(self):
        return zip(self.labels, self.starts, self.ends, strict=True)


def _unknown_label_problem(label: str, alphabet: str) -> str:
    from app.model.speech.phonemes import ipa_label

    if alphabet == "mbrola":
        return (f"unknown phone label {label!r}: not an MBROLA English (us1/us2/us3/en1) or "
                f"espeak-ng phoneme name; fix the label, add it to "
                f"resources/speech/mbrola_arpabet.tsv, or map it with --phone-map FILE.tsv")
    is_arpa, is_ipa = arpabet_label(label) is not None, ipa_label(label) is not None
    if alphabet == "ipa" and is_arpa:
        return (f"phone label {label!r} is ARPAbet but the other labels are IPA: use one "
                f"alphabet for the whole tier")
    if alphabet == "arpabet" and is_ipa:
        return (f"phone label {label!r} is IPA but the other labels are ARPAbet: use one "
                f"alphabet for the whole tier")
    return (f"unknown phone label {label!r}: neither ARPAbet nor IPA; fix the label, or add it "
            f"to resources/speech/arpabet_aliases.tsv or ipa_arpabet.tsv, or map it with "
            f"--phone-map FILE.tsv (label TAB ARPAbet or viseme)")


def _overrides(path: Path, labels, alphabet: str, phone_map: dict | None
               ) -> tuple[dict[str, tuple[str, ...]], str | None]:
    """Label -> phones taken before the alphabet's tables: the user's ``phone_map``, and the
    placeholder and punctuation labels (:func:`~app.model.speech.phonemes.is_placeholder`) read
    as pauses. Returns them and the one warning line naming the file, each placeholder and how
    often it occurs (None without placeholders)."""
    from collections import Counter

    from app.model.speech.phonemes import is_placeholder, mbrola_label

    over = dict(phone_map or {})
    counts = Counter(labels)
    found = {}
    for lab, n in counts.items():
        if lab in over or lab.strip() in over:
            over.setdefault(lab, over[lab.strip()])
            continue
        if alphabet == "mbrola" and mbrola_label(lab) is not None:
            continue                                   # MBROLA's own "_", "#", "{", "@" ...
        if is_placeholder(lab):
            found[lab] = n
            over[lab] = (SILENCE,)
    if not found:
        return over, None
    parts = ", ".join(f"{lab!r} {n} time{'s' if n != 1 else ''}" for lab, n in
                      sorted(found.items(), key=lambda kv: -kv[1]))
    return over, (f"{path.name}: placeholder or punctuation labels read as pauses (not phones): "
                  f"{parts}")


def _build(path: Path, items, where, alphabet: str, words: list[Word] | None = None,
           source: str | None = None, word_where: list[str] | None = None,
           phone_map: dict | None = None) -> PhonemeTrack:
    """Items (a sequence of (label, start s, end s), e.g. :class:`_Items`) -> track; ``where[i]``
    tells the user where item i is ("interval 3", or a line number as an int); ``word_where[i]``
    the same for word i; ``phone_map``: the user's label -> phones (:mod:`app.io.phone_map`)."""

    def fail(place: str | int | None, problem: str):
        if isinstance(place, int):
            raise InputFileError(path, problem, line=place)
        if place is not None and place.startswith("line "):
            raise InputFileError(path, problem, line=int(place[5:]))
        raise InputFileError(path, f"{place}: {problem}" if place is not None else problem)

    if not items:
        fail(None, "no phones in the file (empty tier or table); pick the file with the phones")
    for i, (label, _, _) in enumerate(items):
        if len(label) > MAX_LABEL_LEN:
            fail(where[i], f"a phone label of {len(label)} characters (at most {MAX_LABEL_LEN}): "
                           f"this is not a phone label; fix the file")
    overrides, note = _overrides(path, (lab for lab, _, _ in items), alphabet, phone_map)
    phones, origin = [], array("q")  # origin[k]: the item phone k came from
    try:
        for ph, i in iter_expanded(items, alphabet, overrides):
            phones.append(ph)
            origin.append(i)
    except UnknownPhone as err:
        fail(where[err.index] if err.index is not None else None,
             _unknown_label_problem(err.label, alphabet))
    if not phones or all(p.label == SILENCE for p in phones):
        fail(None, "only silence: no speech phones in the file; pick the file (or tier) with "
                   "the phones")
    try:
        track = PhonemeTrack(phones, words=words or [], source=source or str(path))
        if note:
            track.warnings.append(note)
        return track
    except TrackError as err:
        if err.index is None:
            fail(None, err.problem)
        if err.what == "word":
            w = (words or [])[err.index]
            place = word_where[err.index] if word_where else f"word {err.index + 1}"
            fail(place, f"word {w.text!r}: {err.detail}")
        ph, idx = phones[err.index], origin[err.index]
        label = items[idx][0]
        times = "" if _place_has_times(where[idx]) else f" ({ph.start:.3f}-{ph.end:.3f} s)"
        fail(where[idx], f"phone {label!r}{times}: {err.detail}")


def _place_has_times(place: str | int) -> bool:
    return isinstance(place, str) and place.endswith(" s)")


def _num(path: Path, text: str, line: int, what: str) -> float:
    if len(text) > _MAX_NUMBER_LEN:
        raise InputFileError(path, f"{what} {text[:20]!r}... ({len(text)} characters) is not a "
                                   f"time: fix this line", line=line)
    try:
        v = float(text)
    except ValueError:
        raise InputFileError(path, f"{what} {text!r} is not a number: fix this line",
                             line=line) from None
    if v != v or v in (float("inf"), float("-inf")):
        raise InputFileError(path, f"{what} {text!r} is not finite: fix this line", line=line)
    return v


# ----------------------------------------------------------------------------------- TextGrid
def _pick_tier(path: Path, tg, tier: str | None):
    names = list(tg.tierNames)
    if tier is not None:
        if tier not in names:
            raise InputFileError(path, f"no tier {tier!r}; tiers: {', '.join(names)}")
        return tier
    cands = [n for n in names if "phone" in n.lower() or n.lower() in ("segments", "phonemes")]
    if not cands:
        interval = [n for n in names if type(tg.getTier(n)).__name__ == "IntervalTier"]
        if len(interval) == 1:
            return interval[0]
        raise InputFileError(path, f"no phone tier (looked for a tier named 'phones'); tiers: "
                                   f"{', '.join(names) or 'none'}")
    return cands[0]


def read_textgrid(path: str | Path, *, tier: str | None = None, alphabet: str = "auto",
                  phone_map: dict | None = None) -> PhonemeTrack:
    """Read the phone tier (and the words tier, if any) of a Praat TextGrid.

    ``tier``: the phone tier's name (default: the first tier whose name contains "phone").
    ``alphabet``: ``"arpabet"``, ``"ipa"`` or ``"auto"`` (ARPAbet if every label reads as
    ARPAbet, else IPA). Empty intervals and ``sil``/``sp``/``spn`` are silence.
    """
    from praatio import textgrid

    path = Path(path)
    raw = _read_raw(path, "a Praat TextGrid")
    problem = _binary_problem(raw, "a Praat TextGrid")
    if problem:
        raise InputFileError(path, problem)
    if raw.startswith(b"ooBinaryFile"):
        raise InputFileError(path, "a binary Praat TextGrid: save it from Praat as a text file "
                                   "(Save as text file...)")
    if b"\x00" in raw[:4096] and not raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise InputFileError(path, "a binary file, not a Praat TextGrid (text): pick the right file")
    head = raw[:400].decode("utf-16" if raw.startswith((b"\xff\xfe", b"\xfe\xff")) else "utf-8",
                            errors="replace")
    if "ooTextFile" not in head:
        raise InputFileError(path, "not a Praat TextGrid: it lacks the 'File type = \"ooTextFile\"' "
                                   "header; pick the TextGrid, or read this file with the reader "
                                   "of its format")
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # praatio prints its bound fixes
            tg = textgrid.openTextgrid(str(path), includeEmptyIntervals=True)
    except Exception as err:  # praatio raises many kinds; all mean "not a readable TextGrid"
        raise InputFileError(path, _praatio_problem(err)) from err
    name = _pick_tier(path, tg, tier)
    t = tg.getTier(name)
    if type(t).__name__ != "IntervalTier":
        raise InputFileError(path, f"tier {name!r} is a point tier; phones need an interval tier")
    entries = list(t.entries)
    items = [(e.label.strip(), float(e.start), float(e.end)) for e in entries]
    where = [f"tier {name!r} interval {i + 1} ({e.start:.3f}-{e.end:.3f} s)"
             for i, e in enumerate(entries)]
    if not any(lab for lab, _, _ in items):
        raise InputFileError(path, f"tier {name!r} is empty (no labelled intervals): pick the "
                                   f"tier with the phones (--tier) or re-run the aligner")
    # Praat interval tiers tile [xmin, xmax]. Real aligners sometimes stop the last interval
    # short of the tier's end; Praat reads such files, and so do we: the rest is silence.
    notes: list[str] = []
    tier_end = float(getattr(t, "maxTimestamp", items[-1][2]))
    declared = _declared_interval_counts(raw).get(name)
    if declared is not None and declared > len(entries):
        raise InputFileError(path, f"tier {name!r}: holds {len(entries)} of the {declared} "
                                   f"intervals it declares: the file is truncated; re-export it "
                                   f"from Praat or the aligner")
    if items[-1][2] < tier_end - 1e-3 and tier_end <= MAX_TIME:
        notes.append(f"{path.name}: tier {name!r}: the intervals stop at {items[-1][2]:.3f} s but "
                     f"the tier runs to {tier_end:.3f} s; the rest is read as silence")
        items.append(("", items[-1][2], tier_end))
        where.append(f"tier {name!r} end ({items[-2][2]:.3f}-{tier_end:.3f} s)")
    if alphabet == "auto":
        alphabet = guess_alphabet([lab for lab, _, _ in items if lab not in (phone_map or {})])
    words: list[Word] = []
    word_where: list[str] = []
    wnames = [n for n in tg.tierNames if "word" in n.lower()]
    if wnames:
        wt = tg.getTier(wnames[0])
        for k, e in enumerate(getattr(wt, "entries", [])):
            lab = e.label.strip()
            if lab and arpabet_label(lab) != (SILENCE,) and not is_placeholder(lab):
                words.append(Word(lab, float(e.start), float(e.end)))
                word_where.append(f"tier {wnames[0]!r} interval {k + 1} "
                                  f"({e.start:.3f}-{e.end:.3f} s)")
    track = _build(path, items, where, alphabet, words, word_where=word_where,
                   phone_map=phone_map)
    track.warnings.extend(notes)
    return track


_TG_TOKEN = re.compile(r'"(?:[^"]|"")*"|[-+]?\d[\d.eE+-]*')
_TG_INDEX = re.compile(r"\[\s*\d+\s*\]")


def _declared_interval_counts(raw: bytes) -> dict[str, int]:
    """Tier name -> the number of intervals the TextGrid's header of that tier declares (both
    the long and the short text format: after "IntervalTier" come name, xmin, xmax, count)."""
    enc = "utf-16" if raw.startswith((b"\xff\xfe", b"\xfe\xff")) else "utf-8"
    text = _TG_INDEX.sub(" ", raw.decode(enc, errors="replace"))
    out: dict[str, int] = {}
    tokens = _TG_TOKEN.findall(text)
    for k, tok in enumerate(tokens):
        if tok == '"IntervalTier"' and k + 4 < len(tokens):
            name, count = tokens[k + 1], tokens[k + 4]
            if name.startswith('"') and count.isdigit() and len(count) <= 12:
                out.setdefault(name[1:-1].replace('""', '"'), int(count))
    return out


def _praatio_problem(err: Exception) -> str:
    """praatio's exception -> one line saying what is wrong with the TextGrid and what to do."""
    text = str(err).strip()
    m = re.search(r"overlap in time:\s*\(([^,]+), ([^,]+), ([^)]*)\) and \(([^,]+), ([^,]+), "
                  r"([^)]*)\)", text)
    if m:
        try:
            a, b, c, d = (float(m.group(k)) for k in (1, 2, 4, 5))
        except ValueError:
            pass
        else:
            return (f"intervals overlap: {m.group(3).strip()!r} ({a:.3f}-{b:.3f} s) and "
                    f"{m.group(6).strip()!r} ({c:.3f}-{d:.3f} s); each interval must end where "
                    f"the next begins: fix the times (in Praat) or re-export the TextGrid")
    if isinstance(err, UnicodeDecodeError):
        return "not a text file (neither UTF-8 nor UTF-16): not a TextGrid"
    first = text.splitlines()[0] if text else type(err).__name__
    if isinstance(err, IndexError | StopIteration):
        first = "the file ends early"
    return (f"not a readable TextGrid (truncated or malformed: {first[:160]}); re-export it "
            f"from Praat or the aligner")


def write_textgrid(track: PhonemeTrack, path: str | Path) -> Path:
    """Write a TextGrid with a ``words`` tier (if the track has words) and a ``phones`` tier."""
    from praatio import textgrid

    path = Path(path)
    end = max(track.end, track.words[-1].end if track.words else 0.0)
    tg = textgrid.Textgrid()
    if track.words:
        tg.addTier(textgrid.IntervalTier("words", [(w.start, w.end, w.text) for w in track.words],
                                         0.0, end))
    ph = [(p.start, p.end, p.label) for p in track.phones if p.label != SILENCE]
    tg.addTier(textgrid.IntervalTier("phones", ph, 0.0, end))
    from app.io.atomic import check_target

    check_target(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent or ".")
    os.close(fd)
    try:
        tg.save(tmp, format="long_textgrid", includeBlankSpaces=True)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


# ----------------------------------------------------------------------------------- HTK / Festival
_NUMERIC = re.compile(r"[-+]?([\d.]+(e[-+]?\d+)?|nan|inf(inity)?)", re.I)


def read_lab(path: str | Path, *, alphabet: str = "auto", phone_map: dict | None = None
             ) -> PhonemeTrack:
    """Read an HTK (``start end label``) or Festival (``end colour label`` after ``#``) label
    file. HTK times are integers in 100 ns units; decimal times are read as seconds. The file
    is streamed: memory grows with the phones read, not with the file's text."""
    path = Path(path)
    items = _Items()
    festival = False
    header_problem: InputFileError | None = None  # a bad line before the first row: a
    # Festival header if a "#" line follows, else the error to report
    integer, max_end, t = True, 0, 0.0
    for number, ln in _lines(path, "an HTK or Festival label file"):
        cells = ln.split()
        if festival:
            if not cells:
                continue
            if len(cells) < 3:
                raise InputFileError(path, f"expected 'end-time colour label', got "
                                           f"{ln.strip()!r} (truncated line?)", line=number)
            end = _num(path, cells[0], number, "end time")
            items.append(cells[2], t, end, number)
            t = end
            continue
        if ln.strip() == "#" and not len(items):
            festival, header_problem = True, None
            continue
        if not cells or ln.lstrip().startswith(("#", "//")):
            continue
        if cells[0] == "///":  # HTK multiple-level separator: keep the first level
            break
        try:
            start, end = _htk_times(path, cells, ln, number)
        except InputFileError as err:
            if len(items):
                raise
            header_problem = header_problem or err
            continue
        if header_problem is not None:
            raise header_problem
        if integer:
            if cells[0].isdigit() and cells[1].isdigit():
                max_end = max(max_end, int(cells[1]))
            else:
                integer = False
        items.append(cells[2], start, end, number)
    if header_problem is not None:
        raise header_problem
    if integer and len(items) and max_end > 10000:
        items.scale(HTK_UNIT)
    return _build(path, items, items.where, alphabet, phone_map=phone_map)


def _htk_times(path: Path, cells: list[str], ln: str, number: int) -> tuple[float, float]:
    """(start, end) of an HTK row (in the file's units), or InputFileError."""
    if len(cells) < 3:
        raise InputFileError(path, f"expected 'start end label', got {ln.strip()!r}"
                                   + (" (a transcript, not a label file?)"
                                      if len(cells) >= 1 and not re.match(r"^[\d.]+$", cells[0])
                                      else " (truncated line?)"), line=number)
    for k, what in ((0, "start time"), (1, "end time")):
        if len(cells[k]) > _MAX_NUMBER_LEN:
            raise InputFileError(path, f"{what} {cells[k][:20]!r}... ({len(cells[k])} "
                                       f"characters) is not a time: fix this line", line=number)
    if not _NUMERIC.fullmatch(cells[0]) and not _NUMERIC.fullmatch(cells[1]):
        raise InputFileError(path, f"{cells[0]!r} is not a time: this looks like a "
                                   f"transcript, not a label file (align it with its audio "
                                   f"instead)", line=number)
    return (_num(path, cells[0], number, "start time"), _num(path, cells[1], number, "end time"))


def write_lab(track: PhonemeTrack, path: str | Path, *, style: str = "htk") -> Path:
    """Write an HTK (100 ns units) or Festival (``style="festival"``) label file."""
    if style == "htk":
        text = "".join(f"{round(p.start / HTK_UNIT)} {round(p.end / HTK_UNIT)} {p.label}\n"
                       for p in track.phones)
    elif style == "festival":
        text = "separator ;\nnfields 1\n#\n" + "".join(
            f"{p.end:.6f} 125 {'pau' if p.label == SILENCE else p.label.lower()}\n"
            for p in track.phones)
    else:
        raise ValueError(f"unknown label style {style!r}")
    return atomic_write_text(path, text)


# ----------------------------------------------------------------------------------- TSV / CSV
_START = ("start", "begin", "xmin", "tmin", "onset", "start_s", "start_time")
_END = ("end", "stop", "xmax", "tmax", "offset", "end_s", "end_time")
_LABEL = ("phone", "phoneme", "label", "text", "segment", "symbol")


def read_table(path: str | Path, *, alphabet: str = "auto", phone_map: dict | None = None
               ) -> PhonemeTrack:
    """Read a TSV/CSV table of (start, end, phone) in seconds; a header row may name the
    columns (start/begin/xmin, end/stop/xmax, phone/label/text) in any order. Streamed."""
    path = Path(path)
    items = _Items()
    delim: str | None = None
    cols: tuple[int, int, int] | None = None
    for number, ln in _lines(path, "a TSV/CSV table of start, end, phone"):
        if not ln.strip() or ln.startswith("#"):
            continue
        if cols is None:  # the first row: the delimiter, and a header or not
            delim = "\t" if "\t" in ln else "," if "," in ln else ";" if ";" in ln else None
        try:
            cells = next(csv.reader(io.StringIO(ln), delimiter=delim)) if delim else ln.split()
        except (csv.Error, StopIteration) as err:
            raise InputFileError(path, f"not a table row ({err}): fix this line",
                                 line=number) from None
        cells = [c.strip() for c in cells]
        if cols is None:
            cols = (0, 1, 2)
            head = [c.lower() for c in cells]
            if not re.fullmatch(r"-?[\d.eE+-]+", head[0] if head else ""):
                try:
                    cols = (next(i for i, c in enumerate(head) if c in _START),
                            next(i for i, c in enumerate(head) if c in _END),
                            next(i for i, c in enumerate(head) if c in _LABEL))
                except StopIteration:
                    raise InputFileError(path, f"header {cells} must name a start, an end and a "
                                               f"phone column", line=number) from None
                continue
        if len(cells) <= max(cols):
            raise InputFileError(path, f"expected {max(cols) + 1} columns, got {len(cells)} "
                                       f"(truncated row?)", line=number)
        items.append(cells[cols[2]], _num(path, cells[cols[0]], number, "start time"),
                     _num(path, cells[cols[1]], number, "end time"), number)
    if cols is None:
        raise InputFileError(path, "empty table: no rows; expected start, end, phone rows")
    return _build(path, items, items.where, alphabet, phone_map=phone_map)


def write_table(track: PhonemeTrack, path: str | Path) -> Path:
    """Write ``start end phone`` (seconds) with a header; comma-separated for ``.csv``."""
    path = Path(path)
    sep = "," if path.suffix.lower() == ".csv" else "\t"
    text = f"start{sep}end{sep}phone\n" + "".join(
        f"{p.start:.6f}{sep}{p.end:.6f}{sep}{p.label}\n" for p in track.phones)
    return atomic_write_text(path, text)


# ----------------------------------------------------------------------------------- MBROLA .pho
def read_pho(path: str | Path, *, phone_map: dict | None = None) -> PhonemeTrack:
    """Read an MBROLA ``.pho`` file (espeak-ng ``--pho`` output): phoneme name, duration in ms,
    then optional (position %, pitch Hz) pairs; ``;`` starts a comment. Names are MBROLA English
    voice names (``resources/speech/mbrola_arpabet.tsv``), else espeak-ng mnemonics, else
    ARPAbet."""
    path = Path(path)
    items = _Items()
    t = 0.0
    for number, ln in _lines(path, "an MBROLA .pho file"):
        i = number - 1
        body = ln.split(";", 1)[0].strip()
        if not body:
            continue
        cells = body.split()
        if len(cells) < 2:
            raise InputFileError(path, f"phoneme {cells[0]!r} has no duration (truncated "
                                       f"line?)", line=i + 1)
        dur = _num(path, cells[1], i + 1, "duration (ms)")
        if dur < 0:
            raise InputFileError(path, f"negative duration {dur} ms", line=i + 1)
        if len(cells) > 2 and (len(cells) - 2) % 2:
            raise InputFileError(path, "pitch points must come in (position, Hz) pairs",
                                 line=i + 1)
        if dur == 0:
            continue
        items.append(cells[0], t, t + dur / 1000.0, number)
        t += dur / 1000.0
    return _build(path, items, items.where, "mbrola", phone_map=phone_map)


def write_pho(track: PhonemeTrack, path: str | Path) -> Path:
    """Write an MBROLA ``.pho`` with ARPAbet-mapped MBROLA us1 names (pitch points omitted)."""
    from app.model.speech.phonemes import label_table

    reverse: dict[str, str] = {}
    for name, phones in label_table("mbrola").items():
        if len(phones) == 1 and phones[0] not in reverse:
            reverse[phones[0]] = name
    out, t = ["; written by viseme-studio\n"], 0.0
    for p in track.phones:
        if p.start > t + 1e-6:
            out.append(f"_ {round((p.start - t) * 1000)}\n")
        out.append(f"{reverse.get(p.label, '_')} {round(p.duration * 1000)}\n")
        t = p.end
    return atomic_write_text(path, "".join(out))


# ----------------------------------------------------------------------------------- dispatch
READERS = {".textgrid": read_textgrid, ".lab": read_lab, ".htk": read_lab, ".rec": read_lab,
           ".tsv": read_table, ".csv": read_table, ".txt": read_table, ".pho": read_pho}


def read_phonemes(path: str | Path, kind: str | None = None, *, phone_map: dict | None = None
                  ) -> PhonemeTrack:
    """Read any supported phoneme file; ``kind`` overrides the extension
    (``"textgrid"``, ``"lab"``, ``"tsv"``, ``"pho"``); ``phone_map``: label -> phones of
    :func:`app.io.phone_map.read_phone_map`, looked up before the built-in tables."""
    path = Path(path)
    key = f".{kind.lower()}" if kind else path.suffix.lower()
    if key not in READERS:
        raise InputFileError(path, f"unknown phoneme file type {key!r}; use one of "
                                   f"{', '.join(sorted(READERS))}")
    return READERS[key](path, phone_map=phone_map)


def write_visemes_tsv(transcription, path: str | Path) -> Path:
    """``start end time viseme phoneme`` rows, then the tongue intervals as ``tongue`` rows."""
    rows = ["start\tend\ttime\tviseme\tphoneme\n"]
    rows += [f"{v.start:.6f}\t{v.end:.6f}\t{v.time:.6f}\t{v.viseme}\t{v.phoneme}\n"
             for v in transcription.visemes]
    rows += [f"{s:.6f}\t{e:.6f}\t{0.5 * (s + e):.6f}\ttongue\t\n" for s, e in transcription.tongue]
    return atomic_write_text(path, "".join(rows))


def write_transcription_json(transcription, path: str | Path) -> Path:
    return atomic_write_text(path, json.dumps(transcription.to_json(), indent=1) + "\n")


def read_transcription_json(path: str | Path):
    from app.errors import UserError
    from app.guarded import parse_json
    from app.model.speech.transcription import Transcription

    path = Path(path)
    data = parse_json(_read_text(path, "a viseme-studio transcription (JSON)"), path)
    try:
        return Transcription.from_json(data)
    except UserError as err:
        raise InputFileError(path, str(err)) from err
