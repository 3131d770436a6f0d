"""No control is cut or overlaps another (issue 25, item 9), on every tab at the default
1280 x 800 and at 1024 x 700, with the tabs' controls enabled as they are in use.

A control is cut when it is drawn narrower (or lower) than it needs for its text: a button
showing "Ex...rt", a text field 28 px wide. Two controls overlap when their rectangles in the
window intersect (Viseme Space's Mean face / Neutral buttons over the slider list)."""

from __future__ import annotations

import pytest
from PySide6.QtCore import QRect
from PySide6.QtWidgets import (
    QAbstractButton,
    QAbstractSlider,
    QAbstractSpinBox,
    QComboBox,
    QLabel,
    QLineEdit,
    QScrollArea,
    QScrollBar,
    QWidget,
)

SIZES = [(1280, 800), (1024, 700)]
#: a text field narrower than this cannot show a few words
MIN_LINE_EDIT = 120
CONTROLS = (QAbstractButton, QComboBox, QLineEdit, QAbstractSpinBox, QLabel, QAbstractSlider)


def _shown_rect(w: QWidget, window) -> QRect | None:
    """``w``'s rectangle in window coordinates, clipped by the scroll areas it is in (None: not
    shown: hidden, or scrolled out of its area)."""
    if not w.isVisibleTo(window):
        return None
    r = QRect(w.mapTo(window, w.rect().topLeft()), w.size())
    p = w.parentWidget()
    while p is not None and p is not window:
        if isinstance(p, QScrollArea):
            vp = p.viewport()
            r = r.intersected(QRect(vp.mapTo(window, vp.rect().topLeft()), vp.size()))
            if r.isEmpty():
                return None
        p = p.parentWidget()
    return r


def _cut_sideways(w: QWidget, window) -> bool:
    """Whether a scroll area that does not scroll sideways (no horizontal scroll bar shown)
    hides part of ``w``'s width: the control runs past the edge of its tab."""
    r = QRect(w.mapTo(window, w.rect().topLeft()), w.size())
    p = w.parentWidget()
    while p is not None and p is not window:
        if isinstance(p, QScrollArea) and not p.horizontalScrollBar().isVisible():
            vp = p.viewport()
            v = QRect(vp.mapTo(window, vp.rect().topLeft()), vp.size())
            if r.left() < v.left() - 1 or r.right() > v.right() + 1:
                return True
        p = p.parentWidget()
    return False


def _inside_scroll_area(w: QWidget, window) -> bool:
    p = w.parentWidget()
    while p is not None and p is not window:
        if isinstance(p, QScrollArea):
            return True
        p = p.parentWidget()
    return False


def problems(window, page) -> list[str]:
    out = []
    controls = []
    for w in page.findChildren(QWidget):
        if not isinstance(w, CONTROLS) or isinstance(w, QScrollBar) \
                or not w.isVisibleTo(window):
            continue
        if w.parentWidget() is not None and isinstance(w.parentWidget(), QAbstractSpinBox | QComboBox):
            continue                          # the line edit inside a spin box or combo
        name = w.objectName() or getattr(w, "text", lambda: "")() or type(w).__name__
        hint = w.minimumSizeHint() if isinstance(w, QLabel) else w.sizeHint()
        if isinstance(w, QLabel) and (w.wordWrap() or not w.text()):
            pass                               # wraps or is empty: no width of its own
        elif isinstance(w, QAbstractSlider):
            pass
        elif isinstance(w, QLineEdit):
            if w.width() < MIN_LINE_EDIT:
                out.append(f"text field {name!r} is {w.width()} px wide")
        elif w.width() < min(hint.width(), w.minimumSizeHint().width() or hint.width()) - 1 \
                or (isinstance(w, QAbstractButton) and w.width() < hint.width() - 1):
            out.append(f"{type(w).__name__} {name!r} cut: {w.width()} px of {hint.width()}")
        if w.height() < min(hint.height(), 18) - 1:
            out.append(f"{type(w).__name__} {name!r} squashed: {w.height()} px high")
        if _cut_sideways(w, window):
            out.append(f"{type(w).__name__} {name!r} runs past the right edge of its tab")
        r = _shown_rect(w, window)
        if r is not None and not _inside_scroll_area(w, window):
            tabs = page.parentWidget()
            area = QRect(tabs.mapTo(window, tabs.rect().topLeft()), tabs.size())
            if not area.contains(r):
                out.append(f"{type(w).__name__} {name!r} reaches out of its tab")
        if r is not None:
            controls.append((w, r, name))
    for i, (a, ra, na) in enumerate(controls):
        for b, rb, nb in controls[i + 1:]:
            if a.isAncestorOf(b) or b.isAncestorOf(a):
                continue
            inter = ra.intersected(rb)
            if inter.width() > 1 and inter.height() > 1:
                out.append(f"{type(a).__name__} {na!r} overlaps {type(b).__name__} {nb!r}")
    return out


@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_no_control_cut_or_overlapping(make_window, qtbot, size):
    win = make_window(size=size)
    qtbot.wait(50)
    found = {}
    from app.model.viseme_space.regions import _NAMES

    longest = max(_NAMES.values(), key=len)
    for title, page in win.tab_pages.items():
        win.tabs.setCurrentWidget(page)
        if title == "Animate":
            # as when a speech model loads while the tab is shown: the sliders get long names
            # (the real model's "lip rounding + lips forward" are as long)
            page._name_components([f"{longest} + {longest} (ref06)"] * 16)
            qtbot.wait(50)
        for w in page.findChildren(QWidget):          # laid out as in use (not greyed out)
            if isinstance(w, CONTROLS):
                w.setEnabled(True)
        page.updateGeometry()
        qtbot.wait(30)
        bad = problems(win, page)
        if bad:
            found[title] = bad
    assert found == {}, "\n".join(f"{t}: {m}" for t, ms in found.items() for m in ms)
