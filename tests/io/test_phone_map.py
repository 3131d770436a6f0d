"""Phone files from other aligners: placeholder and punctuation labels, and ``--phone-map``."""

from __future__ import annotations

import pytest

from app.errors import InputFileError
from app.io import phoneme_files as pf
from app.io.phone_map import read_phone_map
from app.model.speech.phonemes import SILENCE, is_placeholder
from app.model.speech.transcription import phone_for_viseme, transcribe

TEXTGRID = """File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0
xmax = {end}
tiers? <exists>
size = 1
item []:
    item [1]:
        class = "IntervalTier"
        name = "phones"
        xmin = 0
        xmax = {end}
        intervals: size = {n}
{intervals}"""


def _textgrid(path, labels, step=0.1):
    rows = "".join(f"        intervals [{i + 1}]:\n            xmin = {i * step:.3f}\n"
                   f"            xmax = {(i + 1) * step:.3f}\n            text = \"{lab}\"\n"
                   for i, lab in enumerate(labels))
    path.write_text(TEXTGRID.format(end=f"{len(labels) * step:.3f}", n=len(labels),
                                    intervals=rows), encoding="utf-8")
    return path


def test_is_placeholder():
    for lab in ("#", "_", "...", "<p>", "<unk>", "spn", "SPN", "[noise]", "{lg}", "?!", "--"):
        assert is_placeholder(lab), lab
    for lab in ("", "sil", "sp", "SIL", "pau", "h#", "AA1", "ʔ", "ə", "tʲ", "y:", "@"):
        assert not is_placeholder(lab), lab


def test_punctuation_pauses_in_a_textgrid_warn_once(tmp_path):
    """A TextGrid from another aligner, ARPAbet with '#', '...' and '<p>' pauses: read, with
    one warning line naming the file, each label and how often it occurs."""
    tg = _textgrid(tmp_path / "other.TextGrid",
                   ["#", "HH", "AH0", "...", "L", "OW1", "<p>", "W", "ER1", "L", "D", "#"])
    track = pf.read_textgrid(tg)
    assert track.labels() == ["SIL", "HH", "AH", "SIL", "L", "OW", "SIL", "W", "ER", "L", "D",
                              "SIL"]
    assert track.warnings == ["other.TextGrid: placeholder or punctuation labels read as pauses "
                              "(not phones): '#' 2 times, '...' 1 time, '<p>' 1 time"]
    visemes = transcribe(track).visemes
    assert visemes[0].viseme == "neutral" and visemes[-1].viseme == "neutral"


def test_placeholders_in_lab_and_tsv_and_mbrola_pauses(tmp_path):
    lab = tmp_path / "a.lab"
    lab.write_text("0 1000000 <unk>\n1000000 2000000 m\n2000000 3000000 aa\n"
                   "3000000 4000000 spn\n4000000 5000000 <unk>\n")
    track = pf.read_lab(lab)
    assert track.labels() == ["SIL", "M", "AA", "SIL"]
    assert track.warnings == ["a.lab: placeholder or punctuation labels read as pauses (not "
                              "phones): '<unk>' 2 times, 'spn' 1 time"]
    pho = tmp_path / "a.pho"
    pho.write_text("_ 100\nm 80\nA: 120\n_ 100\n")        # MBROLA's own pause: no warning
    assert pf.read_pho(pho).warnings == []


def test_unknown_real_label_is_still_an_error(tmp_path):
    tg = _textgrid(tmp_path / "bad.TextGrid", ["#", "QX", "HH", "..."])
    with pytest.raises(InputFileError, match=r"bad.TextGrid: tier 'phones' interval 2 .*"
                                             r"unknown phone label 'QX'.*--phone-map"):
        pf.read_textgrid(tg)


def test_only_placeholders_is_no_speech(tmp_path):
    tg = _textgrid(tmp_path / "empty.TextGrid", ["#", "...", "<p>"])
    with pytest.raises(InputFileError, match="only silence"):
        pf.read_textgrid(tg)


GERMAN = ("start\tend\tlabel\n0.00\t0.20\t<p:>\n0.20\t0.30\tts\n0.30\t0.45\ty:\n"
          "0.45\t0.55\tC\n0.55\t0.75\taU\n0.75\t0.85\tpf\n0.85\t1.00\t<p:>\n")
GERMAN_MAP = ("# German SAMPA -> ARPAbet or viseme\nlabel\ttarget\nts\tT S\n"
              "y:\tvowel_close_rounded\nC\tSH\naU\tAW\npf\tlabiodental\n<p:>\tSIL\n")


def test_phone_map_reads_a_german_table(tmp_path):
    tsv = tmp_path / "de.tsv"
    tsv.write_text(GERMAN, encoding="utf-8")
    with pytest.raises(InputFileError, match=r"de.tsv:4: unknown phone label 'y:'"):
        pf.read_table(tsv)
    mp = tmp_path / "de_map.tsv"
    mp.write_text(GERMAN_MAP, encoding="utf-8")
    table = read_phone_map(mp)
    assert table["ts"] == ("T", "S") and table["y:"] == ("UW",) and table["pf"] == ("F",)
    track = pf.read_table(tsv, phone_map=table)
    assert track.labels() == ["SIL", "T", "S", "UW", "SH", "AW", "F", "SIL"]
    assert track.warnings == []                        # mapped labels are no placeholders
    names = [v.viseme for v in transcribe(track).visemes]
    assert "vowel_close_rounded" in names and any(n.startswith("labiodental") for n in names)
    assert pf.read_phonemes(tsv, phone_map=table).labels() == track.labels()


def test_phone_map_overrides_builtin_labels(tmp_path):
    tsv = tmp_path / "x.tsv"
    tsv.write_text("0\t0.1\tAA\n0.1\t0.2\tM\n", encoding="utf-8")
    assert pf.read_table(tsv, phone_map={"AA": ("IY",)}).labels() == ["IY", "M"]


@pytest.mark.parametrize("text, message", [
    ("ts\tT S\nx\tQQ\n", r"map.tsv:2: 'x' maps to 'QQ': neither ARPAbet phones nor a viseme"),
    ("ts\tT S\nts\tCH\n", r"map.tsv:2: 'ts' is mapped twice \(line 1: T S; here: CH\)"),
    ("\tAA\n", r"map.tsv:1: no label before the target 'AA'"),
    ("# only a comment\n", r"map.tsv: the phone map has no mappings"),
])
def test_phone_map_errors(tmp_path, text, message):
    mp = tmp_path / "map.tsv"
    mp.write_text(text, encoding="utf-8")
    with pytest.raises(InputFileError, match=message):
        read_phone_map(mp)


def test_phone_map_missing_and_binary(tmp_path):
    with pytest.raises(InputFileError, match="nothing.tsv"):
        read_phone_map(tmp_path / "nothing.tsv")
    png = tmp_path / "map.tsv"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(InputFileError, match="a PNG image"):
        read_phone_map(png)


def test_phone_for_viseme():
    assert phone_for_viseme("bilabial_rounded") == "P"
    assert phone_for_viseme("vowel_open") == "AA"
    assert phone_for_viseme("neutral") == SILENCE
    assert phone_for_viseme("nothing") is None


def test_rereading_a_phone_file_uses_its_phone_map(tmp_path):
    from types import SimpleNamespace

    from app.io.performance_rig import reread_transcription

    tsv, mp = tmp_path / "de.tsv", tmp_path / "de_map.tsv"
    tsv.write_text(GERMAN, encoding="utf-8")
    mp.write_text(GERMAN_MAP, encoding="utf-8")
    first = transcribe(pf.read_table(tsv, phone_map=read_phone_map(mp)))
    doc = SimpleNamespace(source={"kind": "tsv", "path": str(tsv), "phone_map": str(mp)},
                          transcription=first)
    tsv.write_text(GERMAN.replace("aU", "ts"), encoding="utf-8")     # corrected: no AW now
    again = reread_transcription(doc)
    assert "AW" in first.phonemes.labels() and "AW" not in again.phonemes.labels()
