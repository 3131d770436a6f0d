"""The ``transcribe`` subcommand: each source to JSON/TSV, and one-line errors with exit code 2."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.model.transcription import viseme_inventory


def test_transcribe_pho_to_json_and_tsv(tmp_path, espeak_mbrola_dir, capsys):
    out, tsv = tmp_path / "v.json", tmp_path / "v.tsv"
    rc = main(["transcribe", "--pho", str(espeak_mbrola_dir / "s05.pho"), "--out", str(out),
               "--tsv-out", str(tsv), "--phones-out", str(tmp_path / "p.TextGrid")])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "phonemes (" in printed and "visemes (" in printed and "tongue (" in printed
    data = json.loads(out.read_text())
    assert data["format"] == "viseme-studio.transcription"
    assert {v[0] for v in data["visemes"]} <= set(viseme_inventory())
    assert len(tsv.read_text().splitlines()) == 1 + len(data["visemes"]) + len(data["tongue"])
    rc = main(["transcribe", "--textgrid", str(tmp_path / "p.TextGrid"), "--quiet"])
    assert rc == 0


def test_transcribe_textgrid_and_errors(mfa_dir, tmp_path, capsys):
    assert main(["transcribe", "--textgrid", str(mfa_dir / "cold_corpus.TextGrid"),
                 "--bilabial-lead", "0.05", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["transcribe", "--lab", str(mfa_dir / "cold_corpus.lab")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("viseme-studio: error:") and "cold_corpus.lab:1" in err[0]
    bad = tmp_path / "bad.tsv"
    bad.write_text("0\t0.1\tAA\n0.05\t0.2\tB\n")
    assert main(["transcribe", "--tsv", str(bad)]) == 2
    assert "bad.tsv:2: " in capsys.readouterr().err
    assert main(["transcribe", "--audio", str(mfa_dir / "cold_corpus.wav")]) == 2
    assert "--transcript" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["transcribe", "--pho", "a.pho", "--tsv", "b.tsv"])   # one source only


def test_transcribe_text_keeps_the_wav(tmp_path, capsys):
    from app.io.align import espeak_available

    if not espeak_available():
        pytest.skip("espeak-ng not installed")
    wav, out = tmp_path / "speech.wav", tmp_path / "v.json"
    assert main(["transcribe", "--text", "Bob bought blue balloons.", "--wav-out", str(wav),
                 "--out", str(out)]) == 0
    assert wav.is_file()
    data = json.loads(out.read_text())
    assert data["meta"]["audio"] == str(wav)
    names = [v[0] for v in data["visemes"]]
    assert names.count("bilabial_rounded") + names.count("bilabial_widened") >= 3   # b b b
    assert "speech written to" in capsys.readouterr().err
