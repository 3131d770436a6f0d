"""Every key has one owner (issue 25, item 6): F (fit) and L (loop) on the Animate timeline
used to do nothing, because the View menu's feature-point and label toggles had the same keys
and Qt reported "Ambiguous shortcut overload".

The static test lists every shortcut of the window (menu and toolbar actions, QShortcuts,
button shortcuts) with where it is active: the whole window, or one tab's page. Two owners of
one key clash unless they live in different tabs (only one tab is shown at a time). The user
test presses F and L on the timeline and checks they act, with no ambiguity reported by Qt."""

from __future__ import annotations

from collections import defaultdict

import pytest
from PySide6.QtCore import Qt, qInstallMessageHandler
from PySide6.QtGui import QAction, QKeySequence, QShortcut
from PySide6.QtWidgets import QAbstractButton


def _tab_of(window, widget) -> str:
    pages = {id(p): t for t, p in window.tab_pages.items()}
    w = widget
    while w is not None:
        if id(w) in pages:
            return pages[id(w)]
        w = w.parentWidget() if hasattr(w, "parentWidget") else None
    return "window"


def all_shortcuts(window) -> dict[str, list[tuple[str, str]]]:
    """Key (portable text) -> [(where: "window" or a tab title, what)]."""
    out: dict[str, list[tuple[str, str]]] = defaultdict(list)
    seen: set[int] = set()
    for act in window.findChildren(QAction):
        if id(act) in seen:
            continue
        seen.add(id(act))
        parent = act.parent()
        for k in act.shortcuts():
            if not k.isEmpty():
                out[k.toString(QKeySequence.PortableText)].append(
                    (_tab_of(window, parent), f"action {act.text()!r}"))
    for sc in window.findChildren(QShortcut):
        if not sc.key().isEmpty():
            where = "window" if sc.context() in (Qt.WindowShortcut, Qt.ApplicationShortcut) \
                and _tab_of(window, sc.parent()) == "window" else _tab_of(window, sc.parent())
            out[sc.key().toString(QKeySequence.PortableText)].append(
                (where, f"shortcut of {type(sc.parent()).__name__}"))
    for b in window.findChildren(QAbstractButton):
        if not b.shortcut().isEmpty():
            out[b.shortcut().toString(QKeySequence.PortableText)].append(
                (_tab_of(window, b), f"button {b.text()!r}"))
    return out


def clashes(shortcuts) -> list[str]:
    bad = []
    for key, owners in shortcuts.items():
        for i, (a, what_a) in enumerate(owners):
            for b, what_b in owners[i + 1:]:
                if a == "window" or b == "window" or a == b:
                    bad.append(f"{key}: {what_a} ({a}) and {what_b} ({b})")
    return bad


def test_one_owner_per_key(make_window):
    win = make_window()
    shortcuts = all_shortcuts(win)
    assert len(shortcuts) > 25                       # the list is really the window's
    for key in ("F", "L", "Space", "Shift+F", "Shift+L", "Ctrl+Z", "W", "T"):
        assert key in shortcuts, key
    assert clashes(shortcuts) == []


def test_fit_and_loop_keys_on_the_timeline(make_window, qtbot, tmp_path, monkeypatch,
                                           synthetic_model):
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    messages: list[str] = []
    previous = qInstallMessageHandler(lambda _mode, _ctx, msg: messages.append(msg))
    try:
        win = make_window(size=(1280, 800))
        tab = win.tab_pages["Animate"]
        win.tabs.setCurrentWidget(tab)
        tsv = tmp_path / "ma.tsv"
        tsv.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n"
                       "0.5\t0.6\tP\n0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
        tab.generate(phonemes=str(tsv), show_dialog=False)
        qtbot.waitUntil(lambda: tab.doc is not None, timeout=30_000)
        tl = tab.timeline
        win.activateWindow()
        qtbot.waitActive(win)
        tl.setFocus()
        qtbot.waitUntil(tl.hasFocus)
        fitted = tl.pps
        tl.zoom(4.0, tl.x_of(0.5))
        assert tl.pps > 2 * fitted
        qtbot.keyClick(tl, Qt.Key_F)
        assert tl.pps == pytest.approx(fitted), "F did not fit the timeline"

        tl.selected = [2]
        qtbot.keyClick(tl, Qt.Key_L)
        inst = tab.doc.instances()[2]
        assert tab.playback.loop is not None, "L did not loop the selected viseme"
        assert tab.playback.loop[0] == pytest.approx(inst.start)
        qtbot.keyClick(tl, Qt.Key_L)
        assert tab.playback.loop is None

        # the viewer's toggles moved to Shift+F / Shift+L and still work
        v = win.viewer
        qtbot.keyClick(tl, Qt.Key_F, Qt.ShiftModifier)
        assert v.act_fp.isChecked()
        qtbot.keyClick(tl, Qt.Key_L, Qt.ShiftModifier)
        assert v.act_labels.isChecked()
    finally:
        qInstallMessageHandler(previous)
    assert not [m for m in messages if "Ambiguous" in m], messages
