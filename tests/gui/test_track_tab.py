"""The Track tab driven as a technician would: open a take, track, fix a lost dot by dragging,
fill the gaps, export C3D and read it back, undo; a screenshot for the README."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt

from app.capture.track import FILLED, TRACKED
from app.io.markers import read_c3d


@pytest.fixture
def take(track_take):
    return track_take


@pytest.fixture
def window(make_window):
    return make_window(size=(1280, 800))          # the default window (README picture)


def test_track_fix_fill_export(window, qtbot, take, tmp_path, screenshot_dir):
    tab = window.tab_pages["Track"]
    window.tabs.setCurrentWidget(tab)
    assert not tab.track_button.isEnabled()
    tab.open_take(take)
    assert tab.track_button.isEnabled() and tab.slider.maximum() == 15
    qtbot.mouseClick(tab.track_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.tracks is not None, timeout=120_000)
    assert not window.errors
    assert "dots assigned" in tab.info.text()
    tr = tab.tracks
    assert (tr.flags == TRACKED).mean() > 0.8
    gt = tab.source.groundtruth
    # lose a dot on purpose at frame 6 onwards, then drag it back to its true place
    k = int(np.flatnonzero(gt.dots_visible[6:].all(0) & (tr.flags[6] == TRACKED))[0])
    pos, flags = tr.positions.copy(), tr.flags.copy()
    flags[6:, k] = 0
    pos[6:, k] = np.nan
    from app.views.track_tab import FLAGS_KEY, POSITIONS_KEY
    tab._push("lose", {}, {POSITIONS_KEY: pos, FLAGS_KEY: flags})
    assert tab.gaps.count() >= 1
    tab.slider.setValue(6)
    # the lost dot is not drawn; as if it were shown 3 px off, drag it onto the real dot
    tab.view.points = tab.view.points.copy()
    tab.view.points[k] = gt.dots_2d[6, k] + 3.0
    start = tab.view.to_widget(tab.view.points[k])
    end = tab.view.to_widget(gt.dots_2d[6, k])
    qtbot.mousePress(tab.view, Qt.LeftButton, pos=QPoint(int(start.x()), int(start.y())))
    qtbot.mouseMove(tab.view, QPoint(int(end.x()), int(end.y())))
    qtbot.mouseRelease(tab.view, Qt.LeftButton, pos=QPoint(int(end.x()), int(end.y())))
    fixed = tab.tracks
    assert fixed.flags[6, k] == TRACKED
    assert np.linalg.norm(fixed.positions[6, k] - gt.dots_2d[6, k]) < 1.0
    assert (fixed.flags[6:, k] == TRACKED).sum() >= 4            # re-tracked forward
    # fill gaps
    n_gaps = tab.gaps.count()
    qtbot.mouseClick(tab.fill_button, Qt.LeftButton)
    assert (tab.tracks.flags == FILLED).any() or n_gaps == 0
    # export and read back identically
    out = tmp_path / "m.c3d"
    tab.export(out)
    qtbot.waitUntil(lambda: not tab.job.running, timeout=60_000)
    assert not window.errors and out.exists()
    back = read_c3d(out)
    assert back.labels == list(tab.tracks.names)
    from app.capture.lift import lift_tracks
    pts = lift_tracks(tab.source, tab.tracks)
    np.testing.assert_allclose(back.points, pts, atol=1e-3)
    np.testing.assert_array_equal(back.flags, np.where(np.isfinite(pts).all(2), tab.tracks.flags,
                                                       0))
    window.grab().save(str(screenshot_dir / "track_tab.png"))

    # Save, reopen: the session comes back in the tab (take, tracks, the fix and the fill)
    assert window.isWindowModified()
    saved_pos, saved_flags = tab.tracks.positions.copy(), tab.tracks.flags.copy()
    window.ask_save_path = lambda: str(tmp_path / "session.vsproj")
    assert window.save_as() and not window.isWindowModified()
    window.new_project()
    assert tab.source is None and tab.tracks is None
    assert window.open_project(tmp_path / "session.vsproj")
    assert tab.source is not None and Path(tab.source.path) == Path(take)
    np.testing.assert_array_equal(tab.tracks.flags, saved_flags)
    np.testing.assert_allclose(tab.tracks.positions, saved_pos, equal_nan=True)
    assert "dots assigned" in tab.info.text() and tab.gaps.count() == n_gaps_after(tab)
    assert not window.isWindowModified()
    # the project and its take moved together: the take is found beside it
    import shutil
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copytree(tmp_path / "session.vsproj", moved / "session.vsproj")
    rel = window.project.get_value("track/take")["relative"]
    shutil.copytree(take, (moved / "session.vsproj" / rel).resolve())
    assert window.open_project(moved / "session.vsproj")
    assert Path(tab.source.path) == (moved / "session.vsproj" / rel).resolve()
    np.testing.assert_array_equal(tab.tracks.flags, saved_flags)



def n_gaps_after(tab) -> int:
    from app.capture.cleanup import gap_list

    return min(len(gap_list(tab.tracks)), 2000)


def test_undo_of_fix_fill_and_loss(window, qtbot, take):
    from app.views.track_tab import FLAGS_KEY, POSITIONS_KEY

    tab = window.tab_pages["Track"]
    window.tabs.setCurrentWidget(tab)
    tab.open_take(take)
    qtbot.mouseClick(tab.track_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.tracks is not None, timeout=120_000)
    orig_flags = tab.tracks.flags.copy()
    pos, flags = tab.tracks.positions.copy(), tab.tracks.flags.copy()
    flags[5:9, 0] = 0
    pos[5:9, 0] = np.nan
    tab._push("lose", {}, {POSITIONS_KEY: pos, FLAGS_KEY: flags})
    assert (tab.tracks.flags[5:9, 0] == 0).all()
    qtbot.mouseClick(tab.fill_button, Qt.LeftButton)
    assert (tab.tracks.flags[5:9, 0] == FILLED).all()
    window.undo_stack.undo()
    window.undo_stack.undo()
    np.testing.assert_array_equal(tab.tracks.flags, orig_flags)
    window.undo_stack.undo()                               # the tracking itself
    assert tab.tracks is None and tab.source is not None
    window.undo_stack.undo()                               # opening the take
    assert tab.source is None
    window.undo_stack.redo()
    window.undo_stack.redo()
    np.testing.assert_array_equal(tab.tracks.flags, orig_flags)


def test_a_library_take_without_the_command_line(window, qtbot, tmp_path, monkeypatch):
    """Issue 25, item 19: the Track tab lists the library's takes and renders one to track."""
    from app.views.track_library import library_takes

    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    tab = window.tab_pages["Track"]
    window.tabs.setCurrentWidget(tab)
    dlg = tab.make_library_dialog()
    persons = [dlg.person.itemText(i) for i in range(dlg.person.count())]
    assert len(persons) >= 4 and persons[0].startswith("ref")
    assert dlg.sentence.count() >= 10 and "(rendered)" not in dlg.sentence.itemText(0)
    dlg.person.setCurrentIndex(1)
    dlg.sentence.setCurrentIndex(2)
    dlg.frames.setValue(4)
    person, sentence, frames = dlg.choice()
    assert (person, frames) == (persons[1], 4)
    job = tab.open_library_take(person, sentence, frames, show_dialog=False)
    qtbot.waitUntil(lambda: not job.running and tab.source is not None, timeout=120_000)
    assert not window.errors, window.errors
    assert tab.source.n_frames == 4 and tab.track_button.isEnabled()
    assert window.undo_stack.count() == 1                 # opening it is one undo step
    listed = {(t["person"], t["sentence"]): t["rendered"] for t in library_takes()}
    assert listed[(person, sentence)] is not None          # listed as rendered now
    qtbot.mouseClick(tab.track_button, Qt.LeftButton)     # and it tracks
    qtbot.waitUntil(lambda: tab.tracks is not None, timeout=120_000)
    assert (tab.tracks.flags == TRACKED).mean() > 0.5
