"""Hostile phoneme files and transcription JSON: one clear error, never a traceback, a hang or
nonsense accepted (each case found by benchmarks/fuzz_readers.py, reduced to a minimal input)."""

from __future__ import annotations

import json
import time

import pytest

from app.errors import InputFileError, UserError
from app.io import phoneme_files as pf
from app.model.speech.phonemes import Phone, PhonemeTrack
from app.model.speech.transcription import Transcription, transcribe


def _err(reader, path, *patterns) -> InputFileError:
    with pytest.raises(InputFileError) as e:
        reader(path)
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 700, msg
    for p in patterns:
        assert p in msg, msg
    return e.value


def test_htk_time_of_5000_digits(tmp_path):
    f = tmp_path / "a.lab"
    f.write_text("0 1000000 sil\n1000000 " + "9" * 5000 + " aa\n")
    assert _err(pf.read_lab, f, "is not a time").line == 2


@pytest.mark.parametrize("reader, suffix, text", [
    (pf.read_lab, ".lab", "0 1000000 sil\n1000000 1e305 aa\n"),
    (pf.read_lab, ".lab", "0.0 0.1 sil\n0.1 90000 aa\n"),
    (pf.read_table, ".tsv", "start\tend\tphone\n0\t0.1\tAA\n0.1\t1.8e19\tB\n"),
    (pf.read_pho, ".pho", "_ 50\na 1e300\n"),
    (pf.read_pho, ".pho", "_ 50\na 90000000\n"),
])
def test_times_beyond_24_hours(tmp_path, reader, suffix, text):
    f = tmp_path / f"t{suffix}"
    f.write_text(text)
    _err(reader, f, "24 hours")


def test_textgrid_times_beyond_24_hours(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("phones", [(0, 0.5, "AA"), (0.5, 1e308, "B")], 0, 1e308))
    p = tmp_path / "far.TextGrid"
    tg.save(str(p), format="long_textgrid", includeBlankSpaces=True)
    _err(pf.read_textgrid, p, "24 hours")


def test_one_huge_label_is_not_100k_phones(tmp_path):
    f = tmp_path / "a.lab"
    f.write_text("0 1000000 " + "p" * 100_000 + "\n")
    t0 = time.perf_counter()
    _err(pf.read_lab, f, "a phone label of 100000 characters")
    assert time.perf_counter() - t0 < 2.0


def test_csv_field_larger_than_the_field_limit(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("start,end,phone\n0,0.1,\"" + "A" * 200_000 + "\"\n")
    assert _err(pf.read_table, f, "not a table row").line == 2


def test_nul_byte_in_a_csv_row(tmp_path):
    f = tmp_path / "t.csv"
    f.write_bytes(b"start,end,phone\n0,0.1,A\x00A\n")
    _err(pf.read_table, f)


def test_special_files_are_refused_at_once(tmp_path):
    import os

    fifo = tmp_path / "x.lab"
    os.mkfifo(fifo)
    _err(pf.read_lab, fifo, "named pipe")
    link = tmp_path / "z.TextGrid"
    link.symlink_to("/dev/zero")
    _err(pf.read_textgrid, link, "a device")


def test_tier_name_with_a_newline_gives_one_line(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("words\nevil", [(0, 0.5, "AA")], 0, 0.5))
    p = tmp_path / "nl.TextGrid"
    tg.save(str(p), format="long_textgrid", includeBlankSpaces=True)
    with pytest.raises(InputFileError) as e:
        pf.read_textgrid(p, tier="missing\ntier")
    assert "\n" not in str(e.value)


def test_aligner_textgrid_ending_short_of_the_tier_loads_with_a_warning(tmp_path):
    """A real forced aligner's file: the last interval ends 80 ms before the tier's xmax."""
    text = ('File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 1.58\n'
            'tiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n        class = "IntervalTier"\n'
            '        name = "phones"\n        xmin = 0\n        xmax = 1.58\n'
            '        intervals: size = 3\n'
            '        intervals [1]:\n            xmin = 0\n            xmax = 0.5\n'
            '            text = "sil"\n'
            '        intervals [2]:\n            xmin = 0.5\n            xmax = 1.0\n'
            '            text = "AA1"\n'
            '        intervals [3]:\n            xmin = 1.0\n            xmax = 1.5\n'
            '            text = "B"\n')
    p = tmp_path / "mfa.TextGrid"
    p.write_text(text)
    track = pf.read_textgrid(p)
    assert track.labels() == ["SIL", "AA", "B", "SIL"] and track.end == pytest.approx(1.58)
    assert len(track.warnings) == 1 and "read as silence" in track.warnings[0]
    # a file cut inside the tier (fewer intervals than declared) is still refused
    p.write_text(text.replace("intervals: size = 3", "intervals: size = 5"))
    _err(pf.read_textgrid, p, "truncated")


def test_lip_context_search_is_linear_in_runs_of_consonants(tmp_path):
    """20 000 consonants in a row (a 291 KiB TSV took 55 s before): well under a second."""
    n = 20_000
    rows = "".join(f"{0.1 + i * 0.05:.3f}\t{0.1 + (i + 1) * 0.05:.3f}\t{'STK'[i % 3]}\n"
                   for i in range(n))
    f = tmp_path / "c.tsv"
    f.write_text("start\tend\tphone\n0\t0.1\tAA\n" + rows)
    track = pf.read_table(f)
    t0 = time.perf_counter()
    tr = transcribe(track)
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.5, f"{elapsed:.2f} s"
    assert all(v.viseme.endswith("_widened") for v in tr.visemes[1:200])  # AA's lips carry on


def _lips_reference(units, i, rules):
    """The rule as first written (quadratic in runs of consonants), to compare against."""
    def kind(j):
        return rules[units[j].phone].kind

    n = len(units)
    if i > 0 and kind(i - 1) == "vowel":
        return rules[units[i - 1].phone].lips
    if i + 1 < n and kind(i + 1) == "vowel":
        return rules[units[i + 1].phone].lips
    for step in (-1, 1):
        j = i + step
        while 0 <= j < n and kind(j) != "silence":
            if kind(j) == "vowel":
                return rules[units[j].phone].lips
            j += step
    return rules[units[i].phone].lips


def test_consonant_lips_rules_unchanged():
    import numpy as np

    from app.model.speech.transcription import _consonant_lips, _units, phone_rules

    rules = phone_rules()
    labels = sorted(rules)
    rng = np.random.default_rng(7)
    for _ in range(200):
        seq = list(rng.choice(labels, size=int(rng.integers(1, 30))))
        t = PhonemeTrack([Phone(lab, i * 0.1, (i + 1) * 0.1) for i, lab in enumerate(seq)])
        units = _units(t, rules)
        fast = _consonant_lips(units, rules)
        for i, u in enumerate(units):
            if rules[u.phone].kind == "consonant":
                assert fast[i] == _lips_reference(units, i, rules), (seq, i)


# ------------------------------------------------------------------------------ transcription
def _transcription_doc() -> dict:
    t = PhonemeTrack([Phone("SIL", 0, 0.2), Phone("P", 0.2, 0.3), Phone("AA", 0.3, 0.5),
                      Phone("L", 0.5, 0.6), Phone("SIL", 0.6, 0.8)])
    return transcribe(t).to_json()


@pytest.mark.parametrize("edit, problem", [
    (lambda d: d["tongue"].__setitem__(0, [0.6, 0.5]), "ends before it starts"),
    (lambda d: d["tongue"].__setitem__(0, [float("nan"), 0.6]), "finite"),
    (lambda d: d["visemes"][1].__setitem__(2, float("inf")), "finite"),
    (lambda d: d["visemes"][1].__setitem__(2, 1e300), "finite"),
    (lambda d: d.update(bilabial_lead=float("nan")), "bilabial_lead"),
    (lambda d: d.update(min_pause=-1), "min_pause"),
    (lambda d: d.pop("tongue"), "'tongue' must be"),
    (lambda d: d.update(visemes=[["neutral", 0]]), "expected [viseme"),
    (lambda d: d.update(visemes=[[1, 2, 3, 4]]), "expected [viseme"),
    (lambda d: d.update(version=10 ** 30), "not supported"),
    (lambda d: d.update(version="1"), "not supported"),
    (lambda d: d["phonemes"].update(phones=[["AA", "0", 1]]), "phones[0]"),
    (lambda d: d["phonemes"].update(phones={"a": 1}), "'phones' must be a list"),
    (lambda d: d.pop("phonemes"), "no 'phonemes'"),
    (lambda d: d.update(meta=[1]), "'meta' must be"),
])
def test_transcription_from_json_validates(edit, problem):
    doc = _transcription_doc()
    edit(doc)
    with pytest.raises(UserError, match=None) as e:
        Transcription.from_json(doc)
    assert problem in str(e.value), str(e.value)


@pytest.mark.parametrize("text, problem", [
    ('{"format": "viseme-studio.transcription", "visemes": ' + "[" * 100_000, "nested"),
    ('{"format": "viseme-studio.transcription", "version": ' + "1" * 5000 + "}", "digits"),
])
def test_transcription_json_nesting_and_digits(tmp_path, text, problem):
    p = tmp_path / "t.json"
    p.write_text(text)
    _err(pf.read_transcription_json, p, problem)


def test_transcription_json_round_trip(tmp_path):
    doc = _transcription_doc()
    p = tmp_path / "t.json"
    p.write_text(json.dumps(doc))
    assert pf.read_transcription_json(p).to_json() == doc


def test_textgrid_declaring_a_5000_digit_interval_count(tmp_path):
    p = tmp_path / "n.TextGrid"
    p.write_text('File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 1\n'
                 'tiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n'
                 '        class = "IntervalTier"\n        name = "phones"\n        xmin = 0\n'
                 '        xmax = 1\n        intervals: size = ' + "1" * 5000 + '\n'
                 '        intervals [1]:\n            xmin = 0\n            xmax = 1\n'
                 '            text = "AA"\n')
    assert pf.read_textgrid(p).labels() == ["AA"]  # praatio reads the intervals it finds
