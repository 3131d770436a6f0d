"""Animate speaks with a chosen character (issue 25, item 5): the chooser lists the default
face, the project's characters (designed in Face Space, fitted in Remesh) and the library's
faces; the choice is per performance, undoable, saved, and the face speaks with its own
personalised visemes (the Viseme Set personalised to its Face Space weights)."""

from __future__ import annotations

import numpy as np
import pytest

TSV = ("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
       "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")


@pytest.fixture
def personalising(synthetic_model, monkeypatch):
    """The synthetic speech model with a Viseme Set whose personalised visemes depend on the
    weights (each reference person pulls the visemes its own way), recording each call."""
    from app.io import speech_model

    space, vis_set = speech_model.default_speech_model()
    base = vis_set.personalise(None)
    calls = []

    class _Set:
        persons = vis_set.persons

        def personalise(self, weights):
            calls.append(dict(weights))
            ids = sorted(weights)
            shift = sum((k + 1) * 0.4 * float(weights[i]) for k, i in enumerate(ids))
            return {n: type(v)(mean=v.mean + shift, cov=v.cov, n_samples=v.n_samples)
                    for n, v in base.items()}

    monkeypatch.setattr(speech_model, "default_speech_model",
                        lambda library=None, progress=None: (space, _Set()))
    return calls


@pytest.fixture
def window(make_window, tmp_path, monkeypatch, personalising):
    from app.io import speech_model
    from app.io.project.characters import save_character
    from app.model.face_space.character import Character, character_from_skin

    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    win = make_window(size=(1280, 800))
    lib = speech_model.default_library()
    refs = [p.id for p in lib.references]
    others = [p.id for p in lib.persons if not p.is_reference]
    # a designed face (with weights) and a fitted scan (without): as Face Space and Remesh store
    mix = 0.7 * lib.person(refs[0]).shape + 0.3 * lib.person(refs[1]).shape
    designed = character_from_skin(lib, mix, "anna")
    scan_t = lib.person_template(refs[2])
    save_character(win.project, designed)
    save_character(win.project, Character("scanned", scan_t, weights=None, source="remesh"))
    win.project.set_dirty(False)
    win.tabs.setCurrentWidget(win.tab_pages["Animate"])
    win.lib_ids = others or refs[-1:]
    return win


def _choose(qtbot, tab, data):
    combo = tab.character_combo
    i = combo.findData(data)
    assert i >= 0, [combo.itemData(k) for k in range(combo.count())]
    combo.setCurrentIndex(i)
    combo.activated.emit(i)
    qtbot.waitUntil(lambda: tab.rig is not None and tab._rig_character == data
                    and not tab._job.running, timeout=30_000)
    qtbot.waitUntil(lambda: tab.doc is not None and (tab.doc.character or "default") == data)


def test_choose_a_character_per_performance(window, qtbot, tmp_path, personalising):
    tab = window.tab_pages["Animate"]
    # the characters stored in the project appear in the chooser by themselves
    qtbot.waitUntil(lambda: tab.character_combo.findData("scanned") >= 0, timeout=5000)
    tsv = tmp_path / "ma.tsv"
    tsv.write_text(TSV)
    job = tab.generate(phonemes=str(tsv), show_dialog=False)
    qtbot.waitUntil(lambda: not job.running and tab.doc is not None, timeout=30_000)
    assert tab.character_combo.currentData() == "default"
    datas = [tab.character_combo.itemData(k) for k in range(tab.character_combo.count())]
    assert datas[:3] == ["default", "anna", "scanned"]
    assert window.lib_ids[0] in datas and "ref00" in datas          # the library's faces
    default_curves = np.array(tab.doc.curves)
    default_skin = tab.clip.character.vertices.copy()

    # the designed character: its face in the view, its personalised visemes in the curves
    n = window.undo_stack.count()
    _choose(qtbot, tab, "anna")
    assert window.undo_stack.count() == n + 1 and "anna" in window.undo_stack.undoText()
    assert tab.rig.character.name == "anna"
    assert window.viewer.template is tab.clip.character
    assert np.abs(tab.clip.character.vertices - default_skin).max() > 0.5       # mm
    from app.io.project.characters import load_character

    assert personalising[-1] == pytest.approx(load_character(window.project, "anna").weights)
    assert np.abs(tab.doc.curves - default_curves).max() > 0.05

    # the fitted scan has no weights: projected onto the reference persons, then personalised
    _choose(qtbot, tab, "scanned")
    w = personalising[-1]
    assert sum(w.values()) == pytest.approx(1.0, abs=1e-6) and len(w) >= 2
    # a library face
    _choose(qtbot, tab, window.lib_ids[0])
    assert tab.rig.character.name == window.lib_ids[0]

    # undo goes back through the choices; a second performance keeps its own
    window.undo_stack.undo()
    qtbot.waitUntil(lambda: tab._rig_character == "scanned" and not tab._job.running,
                    timeout=30_000)
    window.undo_stack.undo()
    qtbot.waitUntil(lambda: tab._rig_character == "anna" and not tab._job.running,
                    timeout=30_000)
    assert tab.character_combo.currentData() == "anna"
    job = tab.generate(phonemes=str(tsv), show_dialog=False)        # spoken by the chooser's
    qtbot.waitUntil(lambda: not job.running and tab.name == "take 2", timeout=30_000)
    assert tab.doc.character == "anna"
    _choose(qtbot, tab, "default")
    tab.open_performance("take 1")
    qtbot.waitUntil(lambda: tab._rig_character == "anna" and not tab._job.running,
                    timeout=30_000)
    assert tab.character_combo.currentData() == "anna"

    # saved with the project and remembered on reopen
    window.ask_save_path = lambda: str(tmp_path / "chars.vsproj")
    assert window.save_as()
    window.new_project()
    assert window.open_project(tmp_path / "chars.vsproj")
    qtbot.waitUntil(lambda: tab.doc is not None and not tab._job.running, timeout=30_000)
    assert tab.name == "take 1" and tab._rig_character == "anna"
    assert tab.character_combo.currentData() == "anna"
    assert window.viewer.template is tab.clip.character
    assert not window.errors, window.errors
