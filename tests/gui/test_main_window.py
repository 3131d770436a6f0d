"""The main window driven as a user would: template shown, views, parts, undo, save/open, errors."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QMessageBox

from app.io.template_io import load_builtin_template
from app.views.main_window import TAB_TITLES, MainWindow


def _non_blank(img: np.ndarray) -> float:
    """Share of pixels that differ from the most common (background) colour."""
    flat = img.reshape(-1, img.shape[-1])[:, :3].astype(int)
    bg = np.median(flat, axis=0)
    return float(np.mean(np.abs(flat - bg).sum(axis=1) > 30))


@pytest.fixture
def window(make_window):
    return make_window()


def test_window_shows_template_and_tabs(window, qtbot, screenshot_dir):
    assert [window.tabs.tabText(i) for i in range(window.tabs.count())] == list(TAB_TITLES)
    t = window.viewer.template
    assert t is not None and t.n_vertices > 2000
    assert "skin vertices" in window._template_label.text()
    for view in ("front", "three_quarter", "side"):
        window.viewer.set_view(view)
        img = window.viewer.screenshot(screenshot_dir / f"main_window_{view}.png")
        assert _non_blank(img) > 0.05, f"{view} view looks blank"
    # whole window, menus and tabs included
    window.grab().save(str(screenshot_dir / "main_window.png"))
    assert (screenshot_dir / "main_window.png").stat().st_size > 10_000


def test_toggles_change_the_picture(window):
    v = window.viewer
    v.set_view("front")
    base = v.screenshot(None).astype(int)
    v.act_wire.setChecked(True)
    wire = v.screenshot(None).astype(int)
    assert np.abs(wire - base).mean() > 0.5, "wireframe toggle changed nothing"
    v.act_wire.setChecked(False)
    v.act_fp.setChecked(True)
    v.act_labels.setChecked(True)
    fp = v.screenshot(None).astype(int)
    assert np.abs(fp - base).mean() > 0.2, "feature points did not appear"
    v.act_fp.setChecked(False)
    v.act_labels.setChecked(False)
    v.jaw_slider.setValue(200)  # 20 degrees
    jaw = v.screenshot(None).astype(int)
    assert np.abs(jaw - base).mean() > 0.2, "opening the jaw changed nothing"
    v.jaw_slider.setValue(0)
    again = v.screenshot(None).astype(int)
    assert np.abs(again - base).mean() < 0.5


def test_part_toggles(window):
    v = window.viewer
    names = list(v._part_actions)
    assert {"eyeball_l", "eyeball_r"} <= set(names) or len(names) >= 5
    v.set_view("front")
    base = v.screenshot(None).astype(int)
    for act in v._part_actions.values():
        act.setChecked(False)
    hidden = v.screenshot(None).astype(int)
    assert np.abs(hidden - base).mean() > 0.05, "hiding all parts changed nothing"


def test_template_change_is_undoable(window, ict_dir):
    path = str(ict_dir / "ict_face_model_light.npz")
    assert window.set_template_path(path)
    assert window.viewer.template.n_vertices > 10000  # ICT skin (face, head, neck)
    assert window.isWindowModified()
    img = window.viewer.screenshot(None)
    assert _non_blank(img) > 0.05
    window.undo_stack.undo()
    assert window.current_template_path() == "builtin"
    assert window.viewer.template.n_vertices < 5000
    window.undo_stack.redo()
    assert window.current_template_path() == path


def test_save_and_reopen(window, tmp_path):
    target = tmp_path / "demo.vsproj"
    window.project.set_value("note", "hello")
    window.ask_save_path = lambda: str(tmp_path / "demo")
    assert window.save_as()
    assert target.is_dir() and not window.isWindowModified()
    assert window.recent_paths()[0] == str(target)
    assert window.new_project()
    assert window.project.get_value("note", None) is None
    assert window.open_project(target)
    assert window.project.get_value("note") == "hello"
    assert window.errors == []


@pytest.mark.parametrize("kind", ["missing", "foreign", "truncated"])
def test_bad_project_keeps_current(window, tmp_path, kind):
    window.project.set_value("keep", 42)
    bad = tmp_path / "bad.vsproj"
    if kind == "foreign":
        bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    elif kind == "truncated":
        bad.mkdir()
        (bad / "project.json").write_text('{"schema_version": 1, "values": {"a"')
    assert not window.open_project(bad)
    assert window.errors and str(bad) in window.errors[-1][1]
    assert window.project.get_value("keep") == 42


def test_quit_with_unsaved_work_asks(window, qtbot):
    window.project.set_value("x", 1)
    asked = []

    def _cancel():
        asked.append(True)
        return QMessageBox.Cancel

    window.ask_save_changes = _cancel
    window.close()
    assert asked and window.isVisible(), "cancel must keep the window open"
    window.ask_save_changes = lambda: QMessageBox.Discard
    window.close()
    assert not window.isVisible()


def test_builtin_template_loads_for_viewer():
    t = load_builtin_template()
    assert t.units == "mm"


def test_autosave_and_recovery_after_crash(window, qtbot, tmp_path):
    """Unsaved work of a never-saved project comes back in a new window after a 'crash'."""
    window.project.set_value("work", [1, 2, 3])
    window.autosave()
    # the 'crashed' window is dropped without the quit prompt; a new one starts
    settings = QSettings(str(tmp_path / "settings2.ini"), QSettings.IniFormat)
    win2 = MainWindow(settings=settings)
    qtbot.addWidget(win2)
    win2.ask_recover = lambda path, recovery: True
    win2.ask_save_changes = lambda: QMessageBox.Discard
    assert win2.offer_startup_recovery()
    assert win2.project.get_value("work") == [1, 2, 3]
    assert win2.isWindowModified()
    # discarding on quit removes the autosave: nothing is offered next time
    win2.close()
    win3 = MainWindow(settings=settings)
    qtbot.addWidget(win3)
    win3.ask_recover = lambda path, recovery: True
    assert not win3.offer_startup_recovery()


def test_saved_project_offers_newer_autosave(window, tmp_path):
    target = tmp_path / "p.vsproj"
    window.ask_save_path = lambda: str(target)
    window.project.set_value("v", 1)
    assert window.save_as()
    window.project.set_value("v", 2)
    window.autosave()
    assert window.new_project()  # discards (fixture answers Discard) -> autosave removed
    assert window.open_project(target)
    assert window.project.get_value("v") == 1
    window.project.set_value("v", 3)
    window.autosave()
    window.project.discard_autosave  # noqa: B018 - the API exists
    asked = []
    window.ask_recover = lambda path, recovery: asked.append(recovery) or True
    # reopen the same project from another window: the newer autosave is offered
    win2 = MainWindow(settings=window.settings)
    win2.ask_recover = window.ask_recover
    win2.show_error = window.show_error
    assert win2.open_project(target)
    assert asked and win2.project.get_value("v") == 3
    win2.ask_save_changes = lambda: QMessageBox.Discard
    win2.close()
