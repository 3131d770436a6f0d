"""Help has a user guide and every control says what it does (issue 25, item 20)."""

from __future__ import annotations

from PySide6.QtWidgets import (
    QAbstractButton,
    QAbstractSlider,
    QAbstractSpinBox,
    QComboBox,
    QLineEdit,
    QScrollBar,
    QWidget,
)


def test_user_guide_from_the_help_menu(make_window, qtbot):
    win = make_window()
    helps = {a.text().replace("&", ""): a for act in win.menuBar().actions()
             if act.menu() is not None and act.text().replace("&", "") == "Help"
             for a in act.menu().actions()}
    assert "User Guide" in helps
    helps["User Guide"].trigger()
    guide = win._guide
    qtbot.waitExposed(guide)
    titles = [t for t, _ in guide.pages]
    assert titles[0] == "Viseme Studio" and len(titles) >= 8
    text = guide.browser.toPlainText()
    assert "Quick start" in text and "Main window" in text            # rendered, not raw
    assert "## Quick start" not in text
    k = next(i for i, (t, p) in enumerate(guide.pages) if p.name == "project-format.md")
    guide.list.setCurrentRow(k)
    assert "project.json" in guide.browser.toPlainText()


def test_every_control_has_a_tooltip(make_window):
    win = make_window()
    kinds = (QAbstractButton, QComboBox, QAbstractSlider, QAbstractSpinBox, QLineEdit)
    missing = []
    for title, page in win.tab_pages.items():
        for w in page.findChildren(QWidget):
            if not isinstance(w, kinds) or isinstance(w, QScrollBar):
                continue
            if isinstance(w.parentWidget(), QAbstractSpinBox | QComboBox):
                continue                               # the editor inside a spin box or combo
            if type(w).__name__ == "QAbstractButton":  # a table's corner button
                continue
            if not w.toolTip().strip():
                missing.append(f"{title}: {type(w).__name__} {getattr(w, 'text', str)()!r}")
    for act in win.viewer.view_actions():
        if not act.toolTip().strip():
            missing.append(f"viewer: {act.text()}")
    assert missing == []
