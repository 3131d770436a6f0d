"""The ``transcribe`` subcommand: each source to JSON/TSV, and one-line errors with exit code 2."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.model.speech.transcription import viseme_inventory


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
    # audio alone is recognised (tests/model/speech/test_recognise.py); a phone map goes with
    # phone files only, and that is said before any recognition starts
    assert main(["transcribe", "--audio", str(mfa_dir / "cold_corpus.wav"), "--phone-map",
                 str(bad)]) == 2
    assert "--phone-map goes with a phone file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["transcribe", "--pho", "a.pho", "--tsv", "b.tsv"])   # one source only


def test_transcribe_text_keeps_the_wav(tmp_path, capsys):
    from app.model.speech.align import espeak_available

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


def _broken_inputs(tmp, mfa_dir, mb_dir):
    """(argv, text the error must contain) for broken inputs of every source."""
    import numpy as np
    import soundfile as sf

    full = (mfa_dir / "acoustic_corpus.TextGrid").read_text()
    lines = full.splitlines()
    base = lines.index('"phones"') + 4

    def tg(name, edit):
        ls = list(lines)
        edit(ls)
        p = tmp / name
        p.write_text("\n".join(ls) + "\n")
        return str(p)

    def put(name, data):
        p = tmp / name
        p.write_bytes(data if isinstance(data, bytes) else data.encode())
        return str(p)

    def setline(k, v):
        def f(ls):
            ls[k] = v
        return f

    silent = tmp / "silent.wav"
    sf.write(silent, np.zeros(16000, np.float32), 16000)
    png = put("picture.TextGrid", b"\x89PNG\r\n\x1a\n" + bytes(100))
    s03 = str(mb_dir / "s03.wav")
    return [
        (["--textgrid", put("cut.TextGrid", full[:3000])], "truncated"),
        (["--textgrid", tg("unk.TextGrid", setline(base + 5, '"QX"'))], "QX"),
        (["--textgrid", tg("nan.TextGrid", setline(base + 15, "nan"))], "interval 6"),
        (["--textgrid", tg("ovl.TextGrid", setline(base + 16, "1.39"))], "overlap"),
        (["--textgrid", put("empty.TextGrid", b"")], "empty"),
        (["--textgrid", png], "PNG"),
        (["--tsv", put("u.tsv", "0\t0.1\tAA\n0.1\t0.2\tXQ\n")], "u.tsv:2"),
        (["--tsv", put("s.tsv", "0.5\t0.6\tAA\n0.1\t0.2\tB\n")], "not sorted"),
        (["--tsv", put("o.tsv", "0\t0.1\tAA\n0.05\t0.2\tB\n")], "overlaps"),
        (["--tsv", put("n.tsv", "0\t0.1\tAA\nnan\t0.2\tB\n")], "n.tsv:2"),
        (["--lab", put("e.lab", "")], "empty"),
        (["--pho", put("t.pho", "_\t50\nh\t60\n@\n")], "t.pho:3"),
        (["--pho", png], "PNG"),
        (["--audio", str(silent), "--transcript", str(mb_dir / "s03.txt")], "silent"),
        (["--audio", put("e.wav", b""), "--transcript", str(mb_dir / "s03.txt")], "empty"),
        (["--audio", s03, "--transcript", put("ru.txt", "Быстрая лиса\n")], "Cyrillic"),
        (["--audio", s03, "--transcript", png], "PNG"),
        (["--audio", s03, "--transcript", put("e.txt", "")], "no words"),
    ]


def test_every_broken_input_is_one_line_with_exit_2(tmp_path, mfa_dir, espeak_mbrola_dir,
                                                    capsys):
    for argv, must in _broken_inputs(tmp_path, mfa_dir, espeak_mbrola_dir):
        rc = main(["transcribe", *argv, "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        err = [ln for ln in err if not ln.startswith("align ")]   # progress lines
        assert rc == 2, (argv, err)
        assert len(err) == 1 and err[0].startswith("viseme-studio: error: "), (argv, err)
        named = [a for a in argv if "/" in a]
        assert any(a in err[0] for a in named), (argv, err)        # names the file
        assert must in err[0], (argv, err)
        assert "Traceback" not in err[0]
