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
    """Keep QSettings and recent files inside the test's tmp folder (autosaves: tests/conftest.py)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))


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
