"""``viseme-studio animate`` end to end on a phoneme file, with a synthetic speech model."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from app.cli import main


@pytest.fixture
def fake_model(monkeypatch, template):
    from app.io import speech_model
    from tests.synthetic_speech import synthetic_speech

    space, vis = synthetic_speech(template)

    class _Set:
        def personalise(self, weights):
            assert abs(sum(weights.values()) - 1) < 1e-6
            return vis

    monkeypatch.setattr(speech_model, "default_speech_model",
                        lambda library=None, progress=None: (space, _Set()))
    # a small library and a plain default face keep the test fast (no texture to derive)
    from app.io.library_io import build_default_library
    from app.model.face_space.character import Character

    small = build_default_library(small=True)
    refs = [p.id for p in small.references]
    monkeypatch.setattr(speech_model, "default_library", lambda: small)
    monkeypatch.setattr(speech_model, "default_character", lambda library=None: Character(
        "default", template, weights={r: 1.0 / len(refs) for r in refs}))
    return space


@pytest.fixture
def tsv(tmp_path):
    p = tmp_path / "ma.tsv"
    p.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
                 "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
    return p


def test_animate_writes_a_glb_and_stores_the_performance(tmp_path, tsv, fake_model, capsys):
    from app.io.project.document import Project
    from app.io.project.performances import list_performances, load_performance

    proj = tmp_path / "p.vsproj"
    Project.new("p").save(proj)
    out = tmp_path / "out" / "ma.glb"
    rc = main(["animate", "--tsv", str(tsv), "--out", str(out), "--fps", "30",
               "--emotion", "joy:0.7@0.1-0.9", "--project", str(proj), "--save-as", "take 1"])
    assert rc == 0, capsys.readouterr().err
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"glTF"
    printed = capsys.readouterr().out
    assert "31 frames at 30 fps" in printed and "default" in printed
    doc = load_performance(Project.load(proj), "take 1")
    assert list_performances(Project.load(proj)) == ["take 1"]
    assert doc.emotions[0].name == "joy" and doc.curves.shape == (31, 16)
    assert np.isfinite(doc.curves).all()


@pytest.mark.parametrize("extra, message", [
    (["--emotion", "glee@0-1"], "unknown emotion 'glee'"),
    (["--emotion", "joy@5-6"], "after the speech ends"),
    (["--save-as", "x"], "--save-as needs --project"),
    (["--character", "nobody"], "no character 'nobody'"),
    (["--fps", "0"], "frame rate"),
])
def test_animate_bad_input_exits_2(tmp_path, tsv, fake_model, capsys, extra, message):
    out = tmp_path / "x.glb"
    assert main(["animate", "--tsv", str(tsv), "--out", str(out), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_list_emotions_and_missing_arguments(capsys):
    assert main(["animate", "--list-emotions"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 30 and out[0].startswith("joy_slight")
    assert main(["animate", "--text", "hello"]) == 2
    assert "--out is required" in capsys.readouterr().err
    assert main(["animate", "--out", "x.glb"]) == 2
    assert "give a phoneme source" in capsys.readouterr().err


def test_animate_refuses_short_audio_and_bad_tracks(tmp_path, tsv, fake_model, capsys):
    from app.io.audio import write_wav

    wav = tmp_path / "short.wav"
    write_wav(wav, np.zeros(8000, np.float32), 16000)
    assert main(["animate", "--tsv", str(tsv), "--with-audio", str(wav),
                 "--out", str(tmp_path / "x.glb")]) == 2
    assert "the audio lasts 0.50 s" in capsys.readouterr().err
    bad = tmp_path / "bad.tsv"
    bad.write_text("start\tend\tphone\n0.0\t0.3\tAA\n0.2\t0.4\tM\n")
    assert main(["animate", "--tsv", str(bad), "--out", str(tmp_path / "y.glb")]) == 2
    assert "overlaps" in capsys.readouterr().err


def test_animate_unwritable_output_and_missing_weights(tmp_path, tsv, fake_model, capsys,
                                                       monkeypatch, template):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    assert main(["animate", "--tsv", str(tsv), "--out", str(blocker / "x.glb")]) == 2
    assert "file" in capsys.readouterr().err
    from app.io import speech_model
    from app.model.face_space.character import Character

    monkeypatch.setattr(speech_model, "default_character",
                        lambda library=None: Character("plain", template, weights=None))
    assert main(["animate", "--tsv", str(tsv), "--out", str(tmp_path / "y.glb")]) == 2
    assert "has no Face Space weights" in capsys.readouterr().err
    assert not (tmp_path / "y.glb").exists()


def test_animate_uses_the_projects_viseme_space(tmp_path, tsv, fake_model, template, capsys):
    """A project with its own Viseme Space animates with it, not with the built-in model."""
    from app.io.project.document import Project
    from app.io.project.performances import load_performance
    from app.io.project.viseme_space import save_viseme_space
    from app.model.speech.transcription import viseme_inventory
    from app.model.viseme_space.space import VisemePoint, VisemeSet, VisemeSpace

    comp = np.zeros((16, template.n_vertices, 3))
    comp[0, :, 1] = 0.5                       # one mode: the whole face up 0.5 mm per unit
    comp = comp + 1e-6 * np.random.default_rng(0).normal(size=comp.shape)
    space = VisemeSpace(components=comp, mean=np.zeros((template.n_vertices, 3)),
                        names=tuple(f"c{j}" for j in range(16)), pca_components=comp,
                        pca_sd=np.ones(16), explained=np.full(16, 1 / 16), rotation=np.eye(16))
    pts = {v: VisemePoint(np.full(16, 2.0), np.eye(16), 5) for v in viseme_inventory()}
    vis = VisemeSet({"ref00": pts, "ref01": pts, "ref02": pts, "ref03": pts})
    project = Project.new("p")
    save_viseme_space(project, space, vis, np.stack([template.vertices] * 4))
    path = project.save(tmp_path / "p.vsproj")
    rc = main(["animate", "--tsv", str(tsv), "--out", str(tmp_path / "a.glb"),
               "--project", str(path), "--save-as", "own"])
    assert rc == 0, capsys.readouterr().err
    doc = load_performance(Project.load(path), "own")
    from app.model.animation.animate import natural_gains

    # every viseme sits at 2.0; the rest face at 0 (mean 0): the natural gains scale about it,
    # the jaw gain along the one mode that moves the chin, the lips' gain the others (no mode
    # parts the inner lips, so the opening gain has no axis here)
    lips, jaw, _ = natural_gains()
    assert np.allclose(doc.curves[:, 0], 2.0 * jaw, atol=1e-4)
    assert np.allclose(doc.curves[:, 1:], 2.0 * lips, atol=1e-4)


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed")
def test_animate_from_audio_alone_writes_an_mp4(tmp_path, fake_model, capsys):
    """A fresh clone's case: a WAV and nothing else (the test speaks it with espeak-ng)."""
    from app.model.speech.align import synthesize

    wav = synthesize("Bob bought blue balloons for mom.", tmp_path / "x.wav")
    out, words = tmp_path / "x.mp4", tmp_path / "words.txt"
    rc = main(["animate", "--audio", str(wav), "--out", str(out), "--fps", "12",
               "--words-out", str(words)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert out.stat().st_size > 1000 and out.read_bytes()[4:8] == b"ftyp"
    assert "audio only: words recognised by pocketsphinx" in err
    said = words.read_text(encoding="utf-8").split()
    assert said and "recognised words (correct them" in err and " ".join(said) in err


def test_animate_phone_map_and_option_errors(tmp_path, fake_model, capsys):
    tsv = tmp_path / "de.tsv"
    tsv.write_text("0\t0.2\t<p:>\n0.2\t0.4\tpf\n0.4\t0.6\ty:\n0.6\t0.8\t#\n", encoding="utf-8")
    assert main(["animate", "--tsv", str(tsv), "--out", str(tmp_path / "x.csv")]) == 2
    assert "de.tsv:3: unknown phone label 'y:'" in capsys.readouterr().err
    mp = tmp_path / "de_map.tsv"
    mp.write_text("pf\tP F\ny:\tvowel_close_rounded\n", encoding="utf-8")
    assert main(["animate", "--tsv", str(tsv), "--phone-map", str(mp),
                 "--out", str(tmp_path / "x.csv")]) == 0
    err = capsys.readouterr().err
    assert "de.tsv: placeholder or punctuation labels read as pauses (not phones): '<p:>' 1 " \
           "time, '#' 1 time" in err
    assert main(["animate", "--text", "hi", "--phone-map", str(mp),
                 "--out", str(tmp_path / "y.csv")]) == 2
    assert "--phone-map goes with a phone file" in capsys.readouterr().err
    assert main(["animate", "--tsv", str(tsv), "--words-out", str(tmp_path / "w.txt"),
                 "--out", str(tmp_path / "y.csv")]) == 2
    assert "--words-out goes with --audio without --transcript" in capsys.readouterr().err


def test_animate_articulation_is_checked_and_stored(tmp_path, tsv, fake_model, capsys):
    """Issue 20: --articulation 0.5..1.5 scales the motion and is kept in the performance."""
    from app.io.project.document import Project
    from app.io.project.performances import load_performance

    assert main(["animate", "--tsv", str(tsv), "--out", str(tmp_path / "x.csv"),
                 "--articulation", "2"]) == 2
    assert "--articulation must be from 0.5 to 1.5" in capsys.readouterr().err
    proj = tmp_path / "p.vsproj"
    Project.new("p").save(proj)
    for name, s in (("one", "1"), ("strong", "1.5")):
        assert main(["animate", "--tsv", str(tsv), "--out", str(tmp_path / f"{name}.glb"),
                     "--project", str(proj), "--save-as", name, "--articulation", s]) == 0
    p = Project.load(proj)
    one, strong = load_performance(p, "one"), load_performance(p, "strong")
    assert one.articulation == 1.0 and strong.articulation == 1.5
    assert np.ptp(strong.curves, axis=0).max() == pytest.approx(
        1.5 * np.ptp(one.curves, axis=0).max(), rel=1e-6)
