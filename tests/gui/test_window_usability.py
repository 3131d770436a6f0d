"""Main-window defects a new user ran into: redo keys, project name after Save As, template
path that survives a move, --template vs the built-in head, dialogs, layout at 1024 x 700."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFileDialog, QToolButton

from app.io.template_io import save_template
from app.model.common.commands import SetValue
from app.views.main_window import TABS_MIN_WIDTH, MainWindow
from app.views.project_dialogs import browser_result
from app.views.undo import push


@pytest.fixture
def window(make_window):
    return make_window()


@pytest.fixture(scope="module")
def head_file(tmp_path_factory, template):
    """The built-in head saved under another name, as a user's own template file."""
    folder = tmp_path_factory.mktemp("assets")
    path = folder / "my_head.npz"
    save_template(dataclasses.replace(template, name="my head"), path)
    return path


def test_redo_by_keyboard(window, qtbot):
    redo_keys = [k.toString() for k in window.act_redo.shortcuts()]
    assert len(redo_keys) == len(set(redo_keys)), f"a redo key is listed twice: {redo_keys}"
    assert "Ctrl+Shift+Z" in redo_keys and "Ctrl+Y" in redo_keys
    push(window.undo_stack, SetValue(window.project, "note", "hello", text="Write a note"))
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=3000)
    qtbot.keyClick(window, Qt.Key_Z, Qt.ControlModifier)
    assert window.project.get_value("note") is None
    qtbot.keyClick(window, Qt.Key_Z, Qt.ControlModifier | Qt.ShiftModifier)
    assert window.project.get_value("note") == "hello", "Ctrl+Shift+Z did not redo"
    qtbot.keyClick(window, Qt.Key_Z, Qt.ControlModifier)
    qtbot.keyClick(window, Qt.Key_Y, Qt.ControlModifier)
    assert window.project.get_value("note") == "hello", "Ctrl+Y did not redo"


def test_save_as_names_the_project(window, tmp_path):
    window.project.set_value("note", "x")
    window.ask_save_path = lambda: str(tmp_path / "interview")
    assert window.save_as()
    assert window.project.name == "interview"
    assert window.windowTitle().startswith("interview")
    doc = json.loads((tmp_path / "interview.vsproj" / "project.json").read_text())
    assert doc["name"] == "interview"


def test_template_path_survives_moving_the_project(window, tmp_path, head_file, qtbot):
    root = tmp_path / "job"
    (root / "assets").mkdir(parents=True)
    shutil.copy(head_file, root / "assets" / "my_head.npz")
    assert window.set_template_path(str(root / "assets" / "my_head.npz"))
    window.ask_save_path = lambda: str(root / "work" / "demo")
    (root / "work").mkdir()
    assert window.save_as()
    doc = json.loads((root / "work" / "demo.vsproj" / "project.json").read_text())
    assert doc["values"]["template"] == "../../assets/my_head.npz"  # from demo.vsproj/
    moved = tmp_path / "elsewhere"
    shutil.move(str(root), str(moved))
    assert window.open_project(moved / "work" / "demo.vsproj")
    assert window.current_template_path() == str(moved / "assets" / "my_head.npz")
    assert window.viewer.template.name == "my head"
    assert not window.errors


def test_started_with_a_template_the_builtin_is_still_the_builtin(window, head_file):
    builtin = window.viewer.template
    assert window.start_with_template(head_file)
    assert window.viewer.template.name == "my head"
    assert not window.isWindowModified(), "starting with a template is not unsaved work"
    window.act_builtin_template.trigger()
    assert window.viewer.template is builtin
    window.undo_stack.undo()
    assert window.viewer.template.name == "my head"


def test_dialogs_start_in_the_last_folder_and_list_recent_projects(window, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    window.ask_save_path = lambda: str(work / "demo")
    assert window.save_as()
    project = work / "demo.vsproj"
    dlg = window.make_open_dialog()
    assert dlg.start_dir == str(work)
    items = [dlg.recent_list.item(i) for i in range(dlg.recent_list.count())]
    assert [it.data(Qt.UserRole) for it in items] == [str(project)]
    browser = dlg.make_browser()
    assert browser.directory().absolutePath() == str(work)
    assert any(".vsproj" in f for f in browser.nameFilters())
    # entering a project folder opens it (no need to pick the project.json inside)
    browser.setDirectory(str(project))
    browser.directoryEntered.emit(str(project))
    assert browser.result() == QFileDialog.Accepted
    assert browser_result(browser) == str(project)
    save = window.make_save_dialog()
    assert save.directory().absolutePath() == str(work)
    # double-clicking a recent project chooses it
    dlg.recent_list.itemActivated.emit(items[0])
    assert dlg.chosen == str(project)


def test_layout_at_1024_by_700_hides_nothing(window, qtbot):
    window.resize(1024, 700)
    qtbot.waitUntil(lambda: window.width() == 1024, timeout=3000)
    qtbot.wait(50)
    v = window.viewer
    assert v.width() >= 0.6 * window.width(), "the 3D view should get most of the width"
    assert window.tabs.width() >= TABS_MIN_WIDTH, "the tabs need room for a slider panel"
    bar = window.tabs.tabBar()
    for i in range(bar.count()):
        r = bar.tabRect(i)
        assert r.left() >= 0 and r.right() <= bar.width(), f"tab {bar.tabText(i)} is cut off"
    assert not any(b.isVisible() for b in bar.findChildren(QToolButton)), "tab scroll arrows"
    ext = v.toolbar.findChild(QToolButton, "qt_toolbar_ext_button")
    assert ext is None or not ext.isVisible(), "toolbar actions fell into the overflow menu"
    for act in v.view_actions():
        w = v.toolbar.widgetForAction(act)
        assert w is not None and w.isVisible(), f"{act.text()} is hidden"
        assert w.geometry().right() <= v.toolbar.width()
    assert v.jaw_slider.isVisible() and v.jaw_slider.width() >= 150
    assert v.jaw_slider.mapTo(window, v.jaw_slider.rect().bottomRight()).y() < window.height()
    # every tab gets the width its controls need, and the toolbar still fits
    from PySide6.QtWidgets import QScrollArea

    for title, page in window.tab_pages.items():
        window.tabs.setCurrentWidget(page)
        qtbot.wait(30)
        area = page if isinstance(page, QScrollArea) else page.findChild(
            QScrollArea, "", Qt.FindDirectChildrenOnly)
        if area is not None and area.widget() is not None:
            assert not area.horizontalScrollBar().isVisible(), f"{title}: scrolls sideways"
        else:
            assert page.width() >= page.minimumSizeHint().width(), f"{title}: squeezed"
        assert ext is None or not ext.isVisible(), f"{title}: toolbar overflows"
        for act in v.view_actions():
            assert v.toolbar.widgetForAction(act).geometry().right() <= v.toolbar.width()
    window.tabs.setCurrentIndex(0)
    qtbot.wait(30)
    assert v.width() >= 0.6 * window.width()
    # the split can be changed by hand and comes back next time
    window.splitter.setSizes([500, 524])
    window.close()
    again = MainWindow(settings=window.settings)
    again.resize(1024, 700)
    again.show()
    qtbot.addWidget(again)
    qtbot.waitExposed(again)
    assert abs(again.tabs.width() - 524) < 30
