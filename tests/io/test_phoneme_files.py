"""Phoneme file readers/writers on real files (MFA TextGrids, espeak-ng/MBROLA .pho) and broken ones."""

from __future__ import annotations

import re

import pytest

from app.errors import InputFileError
from app.io import phoneme_files as pf
from app.io.audio import read_audio
from app.model.speech.phonemes import PHONE_SET, SILENCE
from app.model.speech.transcription import transcribe, viseme_inventory

MFA = ("acoustic_corpus", "cold_corpus", "cold_corpus3")


# ------------------------------------------------------------------------------- real files
@pytest.mark.parametrize("name", MFA)
def test_mfa_arpabet_textgrid(mfa_dir, name):
    tg = mfa_dir / f"{name}.TextGrid"
    track = pf.read_textgrid(tg)
    audio_s = read_audio(mfa_dir / f"{name}.wav", check=False).duration
    assert set(track.labels()) <= PHONE_SET
    assert len(track.speech_phones()) > 150
    assert track.end == pytest.approx(audio_s, abs=0.05)
    assert len(track.words) > 40
    # word times enclose phone times: every speech phone lies inside some word
    for p in track.speech_phones()[:50]:
        assert any(w.start - 1e-6 <= p.start and p.end <= w.end + 1e-6 for w in track.words)
    tr = transcribe(track)
    assert {v.viseme for v in tr.visemes} <= set(viseme_inventory())
    assert len({v.viseme for v in tr.visemes}) >= 15
    assert tr.tongue


def test_mfa_ipa_textgrid(mfa_dir):
    track = pf.read_textgrid(mfa_dir / "mfa_michael.TextGrid")
    assert [w.text for w in track.words] == ["montreal", "forced", "aligner"]
    labels = [p.label for p in track.speech_phones()]
    assert labels[:5] == ["M", "AA", "N", "T", "R"]       # m ɑ n tʲ ɹ
    assert "L" in labels and "AY" in labels                # ɫ, aj
    # ɒ is rounded: "forced" f ɒ ɹ s t is F AO R S T as in the CMU dictionary (lips rounded)
    forced = track.words[1]
    inside = [p.label for p in track.speech_phones()
              if forced.start - 1e-6 <= p.start and p.end <= forced.end + 1e-6]
    assert inside == ["F", "AO", "R", "S", "T"]


def test_pho_files_match_their_wavs(espeak_mbrola_dir):
    for pho in sorted(espeak_mbrola_dir.glob("s*.pho")):
        track = pf.read_pho(pho)
        wav_s = read_audio(pho.with_suffix(".wav"), check=False).duration
        assert abs(track.end - wav_s) < 0.01, pho.name   # timings are exact for the WAV
        assert set(track.labels()) <= PHONE_SET
    s01 = pf.read_pho(espeak_mbrola_dir / "s01.pho")
    # "The quick brown fox": D @ k w I k b r aU n
    assert s01.labels()[:10] == ["DH", "AH", "K", "W", "IH", "K", "B", "R", "AW", "N"]
    assert s01.phones[0].end == pytest.approx(0.065)


def test_espeak_x_mnemonics_match_the_pho(espeak_mbrola_dir):
    from app.model.speech.phonemes import espeak_label

    x = (espeak_mbrola_dir / "s01.espeak_x.txt").read_text().split()
    phones = [p for tok in x for p in espeak_label(tok)]
    pho = [p for p in pf.read_pho(espeak_mbrola_dir / "s01.pho").labels() if p != SILENCE]
    assert phones[:12] == pho[:12]


# ------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("suffix,writer,reader", [
    (".TextGrid", pf.write_textgrid, pf.read_textgrid),
    (".lab", pf.write_lab, pf.read_lab),
    (".tsv", pf.write_table, pf.read_table),
    (".csv", pf.write_table, pf.read_table),
    (".pho", pf.write_pho, pf.read_pho),
])
def test_round_trip(tmp_path, espeak_mbrola_dir, suffix, writer, reader):
    track = pf.read_pho(espeak_mbrola_dir / "s02.pho")
    out = writer(track, tmp_path / f"t{suffix}")
    back = reader(out)
    a, b = track.speech_phones(), back.speech_phones()
    assert [p.label for p in a] == [p.label for p in b]
    tol = 1e-3 if suffix == ".pho" else 1e-5
    assert all(abs(p.start - q.start) < tol and abs(p.end - q.end) < tol for p, q in zip(a, b))


def test_festival_lab(tmp_path):
    f = tmp_path / "f.lab"
    f.write_text("separator ;\nnfields 1\n#\n0.10 125 pau\n0.25 125 hh\n0.40 125 ax\n"
                 "0.55 125 l\n0.70 125 ow\n0.90 125 pau\n")
    track = pf.read_lab(f)
    assert track.labels() == ["SIL", "HH", "AH", "L", "OW", "SIL"]
    assert track.phones[1].start == pytest.approx(0.10)


def test_htk_lab_units(tmp_path):
    f = tmp_path / "h.lab"
    f.write_text("0 1500000 sil\n1500000 2500000 m\n2500000 4000000 aa1\n")
    track = pf.read_lab(f)
    assert track.labels() == ["SIL", "M", "AA"]
    assert track.end == pytest.approx(0.4)


def test_table_with_header_in_any_order(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("phone,xmin,xmax\nsil,0,0.2\nB,0.2,0.3\nIY1,0.3,0.5\n")
    assert pf.read_table(f).labels() == ["SIL", "B", "IY"]


def test_viseme_outputs(tmp_path, espeak_mbrola_dir):
    tr = transcribe(pf.read_pho(espeak_mbrola_dir / "s03.pho"))
    tsv = pf.write_visemes_tsv(tr, tmp_path / "v.tsv").read_text().splitlines()
    assert tsv[0].split("\t") == ["start", "end", "time", "viseme", "phoneme"]
    assert len(tsv) == 1 + len(tr.visemes) + len(tr.tongue)
    back = pf.read_transcription_json(pf.write_transcription_json(tr, tmp_path / "v.json"))
    assert back.visemes == tr.visemes


# ------------------------------------------------------------------------------- broken files
def _err(reader, path, *patterns):
    with pytest.raises(InputFileError) as e:
        reader(path)
    msg = str(e.value)
    assert str(path) in msg
    for p in patterns:
        assert p in msg, msg
    return e.value


def test_unknown_phone_names_line(tmp_path):
    f = tmp_path / "u.tsv"
    f.write_text("0\t0.1\tAA\n0.1\t0.2\tXX9\n")
    err = _err(pf.read_table, f, "unknown phone label 'XX9'")
    assert err.line == 2


def test_overlapping_and_unsorted_rows(tmp_path):
    f = tmp_path / "o.lab"
    f.write_text("0 2000000 aa\n1000000 3000000 b\n")
    assert _err(pf.read_lab, f, "overlaps").line == 2
    g = tmp_path / "s.tsv"
    g.write_text("start\tend\tphone\n0.5\t0.6\tAA\n0.1\t0.2\tB\n0.6\t0.7\tK\n")
    assert _err(pf.read_table, g, "not sorted").line == 3


def test_truncated_files(tmp_path, mfa_dir):
    f = tmp_path / "t.pho"
    f.write_text("_\t50\nh\t60\n@\n")
    assert _err(pf.read_pho, f, "no duration").line == 3
    g = tmp_path / "t.tsv"
    g.write_text("0\t0.1\tAA\n0.1\t0.2\n")
    assert _err(pf.read_table, g, "columns").line == 2
    tg = tmp_path / "t.TextGrid"
    full = (mfa_dir / "acoustic_corpus.TextGrid").read_text()
    tg.write_text(full[:1500])                      # cut inside the phones tier
    _err(pf.read_textgrid, tg, "truncated")
    tg.write_text(full[:200])                       # cut inside the header
    _err(pf.read_textgrid, tg, "TextGrid")


def test_empty_tier_and_only_silence(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("phones", [], 0, 1.0))
    p = tmp_path / "e.TextGrid"
    tg.save(str(p), format="long_textgrid", includeBlankSpaces=True)
    _err(pf.read_textgrid, p, "empty")
    q = tmp_path / "sil.tsv"
    q.write_text("0\t0.5\tsil\n0.5\t1.0\tsp\n")
    _err(pf.read_table, q, "only silence")
    r = tmp_path / "none.pho"
    r.write_text("; nothing\n\n")
    _err(pf.read_pho, r, "no phones")


def test_transcript_is_not_a_label_file(mfa_dir):
    _err(pf.read_lab, mfa_dir / "acoustic_corpus.lab", "transcript")


def test_textgrid_without_phone_tier(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("words", [(0, 0.5, "hi")], 0, 1.0))
    tg.addTier(textgrid.IntervalTier("other", [(0, 0.5, "x")], 0, 1.0))
    p = tmp_path / "w.TextGrid"
    tg.save(str(p), format="long_textgrid", includeBlankSpaces=True)
    _err(pf.read_textgrid, p, "no phone tier", "words")


def test_unknown_extension(tmp_path):
    f = tmp_path / "x.xyz"
    f.write_text("")
    _err(pf.read_phonemes, f, "unknown phoneme file type")


def _tg_lines(mfa_dir):
    """acoustic_corpus.TextGrid (short text format) as lines, and the index of the first phone
    interval's xmin line."""
    lines = (mfa_dir / "acoustic_corpus.TextGrid").read_text().splitlines()
    return lines, lines.index('"phones"') + 4


def test_textgrid_nan_time_names_the_interval_once(tmp_path, mfa_dir):
    lines, base = _tg_lines(mfa_dir)
    lines[base + 3 * 5] = "nan"                     # xmin of phone interval 6
    p = tmp_path / "nan.TextGrid"
    p.write_text("\n".join(lines) + "\n")
    msg = str(_err(pf.read_textgrid, p, "tier 'phones' interval 6", "finite", "fix"))
    assert msg.count("s)") == 1, msg                # the times are given once, not twice


def test_textgrid_overlap_names_both_intervals(tmp_path, mfa_dir):
    lines, base = _tg_lines(mfa_dir)
    lines[base + 3 * 5 + 1] = str(float(lines[base + 3 * 5 + 1]) + 0.05)   # xmax of interval 6
    p = tmp_path / "overlap.TextGrid"
    p.write_text("\n".join(lines) + "\n")
    msg = str(_err(pf.read_textgrid, p, "overlap", "fix"))
    assert len(re.findall(r"\d+\.\d{3}-\d+\.\d{3} s", msg)) == 2, msg
    assert "\n" not in msg


def test_unknown_label_in_an_arpabet_textgrid(tmp_path, mfa_dir):
    lines, base = _tg_lines(mfa_dir)
    k = next(i for i in range(base, len(lines)) if lines[i].startswith('"') and lines[i] != '""')
    lines[k] = '"QX"'
    p = tmp_path / "u.TextGrid"
    p.write_text("\n".join(lines) + "\n")
    msg = str(_err(pf.read_textgrid, p, "unknown phone label 'QX'", "neither ARPAbet nor IPA",
                   "interval"))
    assert "(ipa)" not in msg


def test_word_tier_problem_names_the_word_tier(tmp_path, mfa_dir):
    lines, _ = _tg_lines(mfa_dir)
    wbase = lines.index('"words"') + 4
    lines[wbase + 3 * 2] = "nan"                    # xmin of word interval 3 ("is")
    p = tmp_path / "w.TextGrid"
    p.write_text("\n".join(lines) + "\n")
    msg = str(_err(pf.read_textgrid, p, "tier 'words' interval 3", "'is'", "finite"))
    assert "phones" not in msg


@pytest.mark.parametrize("reader", [pf.read_textgrid, pf.read_lab, pf.read_table, pf.read_pho])
def test_empty_and_binary_files(tmp_path, reader):
    empty = tmp_path / "empty.x"
    empty.write_bytes(b"")
    _err(reader, empty, "empty")
    png = tmp_path / "picture.x"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    _err(reader, png, "PNG image")
    blob = tmp_path / "blob.x"
    blob.write_bytes(bytes(range(256)) * 4)           # not text, no known signature
    msg = str(_err(reader, blob))
    assert "\n" not in msg and len(msg) < 300


def test_nan_and_bad_numbers_in_label_files(tmp_path):
    f = tmp_path / "n.lab"
    f.write_text("0 1000000 sil\nnan 2000000 aa\n")
    err = _err(pf.read_lab, f, "start time 'nan'")
    assert err.line == 2 and "transcript" not in str(err)
    g = tmp_path / "n.tsv"
    g.write_text("0\t0.1\tAA\n0.1\tinf\tB\n")
    assert _err(pf.read_table, g, "end time 'inf'").line == 2


def test_overlap_message_names_the_phone_and_what_to_do(tmp_path):
    f = tmp_path / "o.tsv"
    f.write_text("start\tend\tphone\n0\t0.1\tAA\n0.05\t0.2\tB\n")
    err = _err(pf.read_table, f, "'B'", "overlaps the previous phone", "fix")
    assert err.line == 3


def test_a_file_of_another_format_is_named(tmp_path, mfa_dir, espeak_mbrola_dir):
    tg = mfa_dir / "cold_corpus.TextGrid"
    for reader in (pf.read_table, pf.read_pho, pf.read_lab):
        _err(reader, tg, "this is a Praat TextGrid", "--textgrid")
    _err(pf.read_textgrid, espeak_mbrola_dir / "s01.pho", "not a Praat TextGrid", "ooTextFile")
    _err(pf.read_textgrid, espeak_mbrola_dir / "s01.wav", "RIFF")
    b = tmp_path / "bin.TextGrid"
    b.write_bytes(b"ooBinaryFile\x08TextGrid" + bytes(64))
    _err(pf.read_textgrid, b, "binary Praat TextGrid", "text file")
