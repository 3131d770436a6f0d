"""A user's phone map: phone labels outside ARPAbet and IPA -> ARPAbet phones or a viseme.

``--phone-map FILE.tsv`` lets a German, Mandarin or any other phone set animate without editing
the program's resources. One mapping a line, ``label<TAB>target`` (or separated by spaces when
the line has no tab); ``#`` starts a comment line; an optional header ``label<TAB>target`` is
skipped. The target is

* one or more ARPAbet phones, space separated (stress digits and the aliases of
  ``resources/speech/arpabet_aliases.tsv`` allowed): ``pf	P F``, ``aU	AW``, ``ts	T S``;
* a viseme name of ``resources/speech/visemes.json`` or a consonant class: ``y:
  vowel_close_rounded``, ``pf	labiodental`` (it stands for the viseme's first member phone;
  a consonant's lips still come from the vowel context);
* ``SIL`` (or ``neutral``, or nothing after the tab): a pause.

The map is looked up before the built-in tables, so it can also change how an ARPAbet or IPA
label is read. Every problem is an :class:`~app.errors.InputFileError` naming the file and line.
"""

from __future__ import annotations

from pathlib import Path

from app.errors import InputFileError
from app.model.speech.phonemes import MAX_LABEL_LEN, SILENCE, arpabet_label
from app.model.speech.transcription import phone_for_viseme

#: The most mappings a phone map may hold (a phone set has tens to a few hundred).
MAX_ENTRIES = 10000


def parse_target(target: str) -> tuple[str, ...] | None:
    """A phone map's right-hand side -> internal phones, or None if it is neither ARPAbet nor
    a viseme name."""
    t = target.strip()
    if not t or t.upper() == SILENCE:
        return (SILENCE,)
    one = phone_for_viseme(t)
    if one is not None:
        return (one,)
    phones: list[str] = []
    for tok in t.split():
        mapped = arpabet_label(tok)
        if mapped is None:
            return None
        phones.extend(mapped)
    return tuple(phones)


def read_phone_map(path: str | Path) -> dict[str, tuple[str, ...]]:
    """Read a phone map (see the module's docstring): label -> internal phones."""
    from app.guarded import iter_text_lines

    path = Path(path)
    if path.is_dir():
        raise InputFileError(path, "this is a folder, not a phone map (label TAB ARPAbet or viseme)")
    out: dict[str, tuple[str, ...]] = {}
    seen_at: dict[str, int] = {}
    from app.io.phoneme_files import _head_problem

    what = "a phone map (label TAB ARPAbet or viseme)"
    for number, ln in iter_text_lines(path, what, max_bytes=4 * 1024 * 1024,
                                      check_head=lambda head: _head_problem(head, what)):
        line = ln.rstrip("\r\n")
        if not line.strip() or line.lstrip().startswith("#") and "\t" not in line:
            continue
        if "\t" in line:
            label, _, target = line.partition("\t")
        else:
            label, _, target = line.strip().partition(" ")
        label = label.strip()
        if not out and not seen_at and label.lower() in ("label", "phone", "symbol") and \
                target.strip().lower() in ("target", "arpabet", "viseme", "phones"):
            continue  # header
        if not label:
            raise InputFileError(path, f"no label before the target {target.strip()!r}: write "
                                       f"'label<TAB>ARPAbet phones or viseme'", line=number)
        if len(label) > MAX_LABEL_LEN:
            raise InputFileError(path, f"a label of {len(label)} characters (at most "
                                       f"{MAX_LABEL_LEN}): this is not a phone label", line=number)
        phones = parse_target(target)
        if phones is None:
            raise InputFileError(path, f"{label!r} maps to {target.strip()!r}: neither ARPAbet "
                                       f"phones nor a viseme name (e.g. 'AA', 'T S', "
                                       f"'vowel_close_rounded', 'SIL')", line=number)
        if label in seen_at and out[label] != phones:
            raise InputFileError(path, f"{label!r} is mapped twice (line {seen_at[label]}: "
                                       f"{' '.join(out[label])}; here: {' '.join(phones)}): keep "
                                       f"one", line=number)
        out[label] = phones
        seen_at.setdefault(label, number)
        if len(out) > MAX_ENTRIES:
            raise InputFileError(path, f"more than {MAX_ENTRIES} mappings: this is not a phone "
                                       f"map", line=number)
    if not out:
        raise InputFileError(path, "the phone map has no mappings: write one 'label<TAB>ARPAbet "
                                   "phones or viseme' a line")
    return out
