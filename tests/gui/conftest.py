"""GUI test set-up: a real X server is needed (the suite runs under xvfb-run).

Widget tests are skipped with a reason when no display is available, so the model tests still run
on a bare terminal. Screenshots go to ``test-artifacts/screenshots/`` (kept out of git).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "screenshots"


def pytest_collection_modifyitems(config, items):
    if os.environ.get("DISPLAY"):
        return
    skip = pytest.mark.skip(reason="no X display: run the GUI tests under xvfb-run "
                                   "(bash scripts/test.sh)")
    for item in items:
        if "tests/gui" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _isolated_settings(tmp_path, monkeypatch):
    """Keep QSettings and recent files inside the test's tmp folder (autosaves: tests/conftest.py);
    no sound unless a test asks for it (tests/gui/test_sound.py starts its own audio server)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("VISEME_STUDIO_NO_SOUND", "1")


@pytest.fixture
def screenshot_dir() -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS


@pytest.fixture
def make_window(qtbot, tmp_path):
    """A factory of main windows for tests: ``make_window(size=(w, h))`` returns a shown
    :class:`MainWindow` with its own settings file in the test's tmp folder, errors collected in
    ``win.errors`` instead of dialogs, and unsaved-work prompts answered with Discard."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QMessageBox

    from app.views.main_window import MainWindow

    def make(size: tuple[int, int] | None = None) -> MainWindow:
        win = MainWindow(settings=QSettings(str(tmp_path / "settings.ini"), QSettings.IniFormat))
        win.errors = []
        win.show_error = lambda title, msg: win.errors.append((title, msg))
        win.ask_save_changes = lambda: QMessageBox.Discard
        qtbot.addWidget(win)
        if size is not None:
            win.resize(*size)
        win.show()
        qtbot.waitExposed(win)
        return win

    return make


@pytest.fixture
def synthetic_model(monkeypatch, template):
    """The synthetic speech model of the engine tests in place of the default one (built in
    milliseconds, so a test does not wait for the minute-long build on a fresh machine)."""
    from app.io import speech_model
    from app.io.library_io import build_default_library
    from app.model.face_space.character import Character
    from tests.synthetic_speech import synthetic_speech

    space, vis = synthetic_speech(template)

    class _Set:
        persons = {"ref00": {k: type(v)(mean=v.mean * 0.5, cov=v.cov, n_samples=v.n_samples)
                             for k, v in vis.items()}}

        def personalise(self, weights):
            return vis

    small = build_default_library(small=True)
    refs = [p.id for p in small.references]
    monkeypatch.setattr(speech_model, "default_speech_model",
                        lambda library=None, progress=None: (space, _Set()))
    monkeypatch.setattr(speech_model, "default_library", lambda: small)
    monkeypatch.setattr(speech_model, "default_character", lambda library=None: Character(
        "default", template, weights={r: 1.0 / len(refs) for r in refs}))
    return space


@pytest.fixture(scope="session")
def small_space():
    """A small Face Space (10 faces of the built-in template, 32 px textures), built once."""
    from app.io.template_io import load_builtin_template
    from app.model.face_space.space import build_face_space, population_from_library
    from app.model.studio.library import build_library

    lib = build_library(load_builtin_template(), n_faces=10, n_reference=4,
                        texture_size=(32, 32))
    return build_face_space(population_from_library(lib, texture_size=32))


def open_head_viewer(qapp, template):
    """A shown 640 x 560 3D viewer with ``template`` in it, closed afterwards (for fixtures)."""
    from app.views.viewer import HeadViewer

    v = HeadViewer()
    v.resize(640, 560)
    v.show()
    qapp.processEvents()
    v.set_template(template)
    yield v
    v.close()
    v.deleteLater()
