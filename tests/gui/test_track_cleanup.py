"""The Track tab's clean-up row driven as a technician would (mouse clicks on the frame, the
buttons, the keyboard), each edit one undo step: fix a start assignment, swap two dots from a
frame on, delete and fill a stretch, jump to the next doubtful sample, import C3D markers, the
dots in 3D in the viewer."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt

from app.capture.track import DOUBTFUL, FILLED, MISSING, PREDICTED, TRACKED


@pytest.fixture
def tab(make_window, qtbot, track_take):
    window = make_window(size=(1500, 1000))
    tab = window.tab_pages["Track"]
    window.tabs.setCurrentWidget(tab)
    tab.open_take(track_take)
    qtbot.mouseClick(tab.track_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.tracks is not None, timeout=120_000)
    assert not window.errors
    return tab


def _click(qtbot, tab, uv) -> None:
    p = tab.view.to_widget(uv)
    qtbot.mouseClick(tab.view, Qt.LeftButton, pos=QPoint(round(p.x()), round(p.y())))


def _two_tracked_dots(tab, min_apart=15.0):
    tr = tab.tracks
    ok = np.flatnonzero((tr.flags == TRACKED).all(0))
    for a in ok:
        for b in ok:
            if a != b and np.linalg.norm(tr.positions[0, a] - tr.positions[0, b]) > min_apart:
                return int(a), int(b)
    raise AssertionError("no two dots tracked throughout")


def _push(tab, pos, flags, text="setup"):
    tab.push_tracks((pos, flags), text)          # one undoable project edit


def test_fix_start_assignment(tab, qtbot):
    gt = tab.source.groundtruth
    a, b = _two_tracked_dots(tab)
    good = (tab.tracks.positions.copy(), tab.tracks.flags.copy())
    # the start assignment swapped a and b: their whole tracks are exchanged
    pos, flags = good[0].copy(), good[1].copy()
    pos[:, [a, b]] = pos[:, [b, a]]
    _push(tab, pos, flags, "wrong start")
    tab.slider.setValue(5)
    qtbot.mouseClick(tab.cleanup.fix_button, Qt.LeftButton)
    assert tab.slider.value() == tab.tracks.start                   # back at the start frame
    _click(qtbot, tab, tab.tracks.positions[0, a])                   # the dot ...
    assert "click the blob" in tab.cleanup.hint.text()
    _click(qtbot, tab, gt.dots_2d[0, a])                             # ... and its real blob
    np.testing.assert_allclose(tab.tracks.positions, good[0], equal_nan=True)
    assert tab.window.undo_stack.undoText().startswith("Fix the start")
    # a dot assigned to no blob at all: tracked afresh from the blob clicked
    pos, flags = good[0].copy(), good[1].copy()
    pos[:, a] += 9.0
    _push(tab, pos, flags, "off the dot")
    qtbot.keyClick(tab.slider, Qt.Key_A, Qt.ControlModifier | Qt.ShiftModifier)
    assert tab.cleanup.mode == "fix_start"
    _click(qtbot, tab, tab.tracks.positions[0, a])
    _click(qtbot, tab, gt.dots_2d[0, a] + 0.8)
    fixed = tab.tracks
    err = np.linalg.norm(fixed.positions[:, a] - gt.dots_2d[:fixed.n_frames, a], axis=1)
    assert fixed.flags[0, a] == TRACKED and err[0] < 1.0
    assert (err[fixed.flags[:, a] == TRACKED] < 1.5).mean() > 0.8
    tab.window.undo_stack.undo()
    np.testing.assert_allclose(tab.tracks.positions[:, a], pos[:, a])


def test_swap_from_here(tab, qtbot):
    a, b = _two_tracked_dots(tab)
    old = tab.tracks.positions.copy()
    tab.slider.setValue(tab.tracks.start + 6)
    qtbot.mouseClick(tab.cleanup.swap_button, Qt.LeftButton)
    _click(qtbot, tab, old[6, a])
    assert "second dot" in tab.cleanup.hint.text()
    _click(qtbot, tab, old[6, b])
    tr = tab.tracks
    np.testing.assert_array_equal(tr.positions[6:, a], old[6:, b])
    np.testing.assert_array_equal(tr.positions[6:, b], old[6:, a])
    np.testing.assert_array_equal(tr.positions[:6], old[:6])
    assert tab.cleanup.mode is None
    tab.window.undo_stack.undo()
    np.testing.assert_array_equal(tab.tracks.positions, old)


def test_delete_and_fill_a_stretch(tab, qtbot):
    gt = tab.source.groundtruth
    a, _ = _two_tracked_dots(tab)
    old_flags = tab.tracks.flags.copy()
    tab.slider.setValue(3)
    _click(qtbot, tab, tab.tracks.positions[3, a])                    # click selects the dot
    assert tab.cleanup.selected == a and tab.cleanup.dot_box.currentIndex() == a
    tab.cleanup.first_box.setValue(4)
    tab.cleanup.last_box.setValue(9)
    for method in ("none", "relational"):
        tab.cleanup.method_box.setCurrentText(method)
        qtbot.mouseClick(tab.cleanup.delete_button, Qt.LeftButton)
    tr = tab.tracks
    assert (tr.flags[4:10, a] == FILLED).all()
    assert (tr.flags[:4, a] == old_flags[:4, a]).all() and (tr.flags[10:, a] == TRACKED).all()
    err = np.linalg.norm(tr.positions[4:10, a] - gt.dots_2d[4:10, a], axis=1)
    assert err.max() < 3.0                                            # filled near the truth
    tab.window.undo_stack.undo()
    assert (tab.tracks.flags[4:10, a] == MISSING).all()               # the "none" delete
    tab.window.undo_stack.undo()
    np.testing.assert_array_equal(tab.tracks.flags, old_flags)


def test_next_doubtful_by_keyboard(tab, qtbot):
    tr = tab.tracks
    a, b = _two_tracked_dots(tab)
    assert not tab.cleanup.next_button.isEnabled() or (tr.flags == DOUBTFUL).any()
    flags = tr.flags.copy()
    flags[flags == DOUBTFUL] = TRACKED
    flags[3:5, b] = DOUBTFUL                                          # as the check flags them
    flags[9, a] = DOUBTFUL
    _push(tab, tr.positions.copy(), flags)
    assert tab.cleanup.next_button.isEnabled()
    tab.slider.setValue(0)
    qtbot.keyClick(tab.slider, Qt.Key_N)
    assert tab.slider.value() == 3 and tab.cleanup.selected == b
    assert (tab.cleanup.first_box.value(), tab.cleanup.last_box.value()) == (3, 4)
    qtbot.keyClick(tab.slider, Qt.Key_N)
    assert tab.slider.value() == 9 and tab.cleanup.selected == a
    qtbot.keyClick(tab.slider, Qt.Key_N, Qt.ShiftModifier)
    assert tab.slider.value() == 3
    # the doubtful dot is drawn in its own colour and named on hover
    from app.views.track_tab import FLAG_COLOURS
    assert tab.view.flags[b] == DOUBTFUL and DOUBTFUL in FLAG_COLOURS


def test_import_markers_clean_and_export(tab, qtbot, tmp_path):
    from app.io.markers import MarkerSet, read_c3d, write_c3d

    T, K = 30, 6
    t = np.arange(T)[:, None, None]
    pts = np.random.default_rng(2).normal(size=(1, K, 3)) * 30 + np.concatenate(
        [np.sin(t / 5.0) * 4, t * 0.2, np.cos(t / 7.0) * 2], axis=2)
    flags = np.ones((T, K), np.uint8)
    flags[10:16, 2] = 0
    gap = pts.copy()
    gap[10:16, 2] = np.nan
    write_c3d(MarkerSet([f"m{i}" for i in range(K)], gap, flags, 100.0), tmp_path / "in.c3d")
    before = tab.tracks
    before_flags = before.flags.copy()
    tab.cleanup.import_markers(tmp_path / "in.c3d")
    assert not tab.window.errors
    tr = tab.tracks
    assert tab.source is None and tr.positions.shape == (T, K, 3)
    assert tab.gaps.count() == 1 and "m2: frames 10-15" in tab.gaps.item(0).text()
    assert tab.view.points is not None and np.isfinite(tab.view.points).all(1).sum() == K
    assert not tab.cleanup.fix_button.isEnabled()                   # no frames to click on
    qtbot.mouseClick(tab.fill_button, Qt.LeftButton)
    assert (tab.tracks.flags[10:16, 2] == FILLED).all()
    np.testing.assert_allclose(tab.tracks.positions[10:16, 2], pts[10:16, 2], atol=1e-3)
    out = tmp_path / "out.c3d"
    tab.export(out)
    qtbot.waitUntil(lambda: not tab.job.running, timeout=60_000)
    assert not tab.window.errors
    back = read_c3d(out)
    assert back.labels == [f"m{i}" for i in range(K)] and (back.flags[10:16, 2] == FILLED).all()
    tab.window.undo_stack.undo()                                      # the fill
    tab.window.undo_stack.undo()                                      # the import
    assert tab.source is not None                                     # the take is back
    np.testing.assert_array_equal(tab.tracks.flags, before_flags)


def test_dots_in_3d_coloured_by_state(tab, qtbot):
    gt = tab.source.groundtruth
    tab.slider.setValue(4)
    pts, flags = tab.cleanup.dots_3d()
    ok = np.isfinite(pts).all(1) & (flags == TRACKED) & gt.dots_visible[4]
    assert ok.sum() > 80
    # on the head in the viewer: near the layout's dots on the template's neutral face (mm)
    from app.capture.pipeline import layout_neutral_dots
    neutral, _ = layout_neutral_dots(tab.source, tab.window.viewer.template)
    assert np.median(np.linalg.norm(pts[ok] - neutral[ok], axis=1)) < 6.0
    # and moving like the lifted dots (the same rigid map every frame)
    cam = tab.cleanup._lift(4)
    d_view = np.linalg.norm(pts[ok][:, None] - pts[ok][None], axis=2)
    d_cam = np.linalg.norm(cam[ok][:, None] - cam[ok][None], axis=2)
    np.testing.assert_allclose(d_view, d_cam, atol=1e-6)
    assert np.median(np.linalg.norm(cam[ok] - gt.dots_3d[4][ok], axis=1)) < 1.5     # mm
    actor = tab.window.viewer.plotter.actors.get("track-dots")
    assert actor is not None and actor.GetVisibility()
    shown, shown_flags = tab.cleanup.shown_3d
    assert len(shown) == (np.isfinite(pts).all(1) & (flags != MISSING)).sum()
    # lose a dot: it turns orange (predicted) in 3D too
    a, _ = _two_tracked_dots(tab)
    fl = tab.tracks.flags.copy()
    fl[4, a] = PREDICTED
    _push(tab, tab.tracks.positions.copy(), fl)
    colours = np.asarray(tab.window.viewer.plotter.actors["track-dots"].mapper.dataset["state"])
    from app.views.track_tab import FLAG_COLOURS
    c = FLAG_COLOURS[PREDICTED]
    assert (colours == [c.red(), c.green(), c.blue()]).all(1).sum() >= 1
