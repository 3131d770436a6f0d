"""The Remesh tab driven as a technician would: open a scan, auto-fit, drag two landmarks, undo
one, accept the fit as a character, screenshot (shown in the README), then a broken file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def window(qtbot, make_window):
    import gc

    # windows of earlier tests (their VTK render windows) go first, on this thread
    gc.collect()
    qtbot.wait(50)
    win = make_window()
    yield win
    win.tab_pages["Remesh"].scene.clear()
    win.viewer.plotter.close()


def _wait_fit(qtbot, tab):
    qtbot.waitUntil(lambda: tab.result is not None and not tab.busy(), timeout=60_000)


def test_technician_fits_a_scan(window, qtbot, tmp_path, screenshot_dir):
    from app.io.library_io import build_default_library
    from app.io.scans.cylindrical import save_scan
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    lib = build_default_library(small=True)
    # a coarser scan than the library's default (256 angles, 1.5 mm rows) keeps the test short
    scan_path = save_scan(simulate_neutral_scan(lib.person_template(lib.references[0].id),
                                                seed=1, grid=ScanGrid(256, height_step=1.5)),
                          tmp_path / "anna.scan.npz")
    window.tabs.setCurrentIndex(0)
    tab = window.tab_pages["Remesh"]
    tab.load_scan(str(scan_path))
    _wait_fit(qtbot, tab)
    assert not window.errors
    assert tab.table.rowCount() >= 8
    assert "nose tip" in [tab.table.item(r, 1).text() for r in range(tab.table.rowCount())]
    assert "of the skin on the scan" in tab.lbl_fit.text()
    first = tab.result

    # drag two landmarks: the mouth corner and the chin (as the sphere widget reports a drop)
    corner = first.landmarks["8.3"].position + np.array([2.5, 1.5, 3.0])
    tab.scene.drag_callback_fired("8.3", corner)
    qtbot.waitUntil(lambda: tab.result is not first and not tab.busy(), timeout=30_000)
    assert tab.result.landmarks["8.3"].cue == "user"
    moved_corner = tab.result.landmarks["8.3"].position
    # it snapped onto the scan surface
    assert abs(float(tab.session.radial_offset(moved_corner[None])[0])) < 0.5
    second = tab.result
    tab.scene.drag_callback_fired("2.10", second.landmarks["2.10"].position + [0.0, -3.0, 0.0])
    qtbot.waitUntil(lambda: tab.result is not second and not tab.busy(), timeout=30_000)
    assert set(tab.overrides()) == {"8.3", "2.10"}
    assert window.undo_stack.count() == 3            # open the scan, two moves

    # undo the chin: the fit goes back to the automatic chin, the corner stays
    third = tab.result
    window.act_undo.trigger()
    qtbot.waitUntil(lambda: tab.result is not third and not tab.busy(), timeout=30_000)
    assert set(tab.overrides()) == {"8.3"}
    assert tab.result.landmarks["2.10"].cue != "user"
    assert np.allclose(tab.result.landmarks["8.3"].position, moved_corner)

    # accept as a character
    tab.accept("anna")
    from app.io.project.characters import list_characters, load_character

    assert list_characters(window.project) == ["anna"]
    ch = load_character(window.project, "anna")
    assert np.allclose(ch.skin, tab.result.skin)
    window.act_undo.trigger()
    assert list_characters(window.project) == []
    window.act_redo.trigger()
    assert list_characters(window.project) == ["anna"]

    window.viewer.set_view("three_quarter")
    window.viewer.plotter.reset_camera()
    window.viewer.plotter.render()
    window.grab().save(str(screenshot_dir / "remesh_tab.png"))
    assert (screenshot_dir / "remesh_tab.png").stat().st_size > 10_000

    # a broken mesh: a clear message, and the tab stays usable
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\n")
    tab.load_scan(str(bad))
    qtbot.waitUntil(lambda: not tab.busy(), timeout=30_000)
    assert window.errors and "empty" in window.errors[-1][1]
    assert tab.btn_open.isEnabled()


def test_a_poor_fit_is_shown_as_poor(window, qtbot, tmp_path):
    """A scan without colour: the tab says the fit is poor (in red) and lists the weak
    landmarks first, for a drag."""
    from dataclasses import replace

    from app.io.library_io import build_default_library
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    lib = build_default_library(small=True)
    scan = simulate_neutral_scan(lib.person_template(lib.references[0].id), seed=2,
                                 grid=ScanGrid(256, height_step=1.5))
    tab = window.tab_pages["Remesh"]
    tab.load_scan(replace(scan, texture=np.full_like(scan.texture, 170)))
    _wait_fit(qtbot, tab)
    assert not tab.result.verdict.ok
    assert tab.lbl_fit.text().startswith("POOR FIT, not done")
    assert "b00020" in tab.lbl_fit.styleSheet()
    first = tab.table.item(0, 0).text()
    assert first in tab.result.verdict.weak


def test_scan_and_fit_come_back_with_the_project(window, qtbot, tmp_path):
    """Issue 25, item 4: the scan (its path relative to the project) and the fit are saved and
    come back on reopen, with the corrected landmarks; opening the same scan again keeps them;
    a missing scan is named."""
    import shutil

    from app.io.library_io import build_default_library
    from app.io.scans.cylindrical import save_scan
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    lib = build_default_library(small=True)
    scans = tmp_path / "work" / "scans"
    scan_path = save_scan(simulate_neutral_scan(lib.person_template(lib.references[0].id),
                                                seed=2, grid=ScanGrid(192, height_step=2.0)),
                          scans / "ben.scan.npz")
    tab = window.tab_pages["Remesh"]
    tab.load_scan(str(scan_path))
    _wait_fit(qtbot, tab)
    first = tab.result
    tab.scene.drag_callback_fired("8.3", first.landmarks["8.3"].position + [2.0, 1.0, 2.5])
    qtbot.waitUntil(lambda: tab.result is not first and not tab.busy(), timeout=30_000)
    fitted = tab.result.skin.copy()
    corner = tab.result.landmarks["8.3"].position.copy()

    # the same scan again: nothing to clear, no question, the landmark stays; the fit continues
    # from where its alignment ended (kept in the project), so it is the same to 10 um
    n = window.undo_stack.count()
    tab.load_scan(str(scan_path))
    _wait_fit(qtbot, tab)
    assert window.undo_stack.count() == n and set(tab.overrides()) == {"8.3"}
    np.testing.assert_allclose(tab.result.skin, fitted, atol=0.01)   # mm

    project = tmp_path / "work" / "ben.vsproj"
    window.ask_save_path = lambda: str(project)
    assert window.save_as()
    assert window.project.get_value("remesh/scan")["relative"] == "../scans/ben.scan.npz"
    window.new_project()
    qtbot.waitUntil(lambda: not tab.busy(), timeout=30_000)
    assert tab.scan is None and tab.result is None and tab.lbl_scan.text() == "No scan open."

    assert window.open_project(project)
    _wait_fit(qtbot, tab)
    assert not window.errors, window.errors
    assert Path(tab._source) == scan_path
    np.testing.assert_allclose(tab.result.skin, fitted, atol=0.01)   # mm
    np.testing.assert_allclose(tab.result.landmarks["8.3"].position, corner, atol=0.01)
    assert tab.result.landmarks["8.3"].cue == "user"
    assert not window.isWindowModified() and window.undo_stack.count() == 0
    assert {"scan", "fit"} <= {k for k, a in tab.scene._actors.items() if a.GetVisibility()}

    # project and scans moved together: found beside it; the scan gone: named, landmarks kept
    moved = tmp_path / "elsewhere"
    shutil.copytree(tmp_path / "work", moved)
    shutil.rmtree(tmp_path / "work" / "scans")
    assert window.open_project(moved / "ben.vsproj")
    _wait_fit(qtbot, tab)
    assert Path(tab._source) == moved / "scans" / "ben.scan.npz"
    shutil.rmtree(moved / "scans")
    assert window.open_project(moved / "ben.vsproj")
    qtbot.waitUntil(lambda: not tab.busy(), timeout=30_000)
    assert "missing" in tab.lbl_scan.text() and "ben.scan.npz" in tab.lbl_scan.text()
    assert set(tab.overrides()) == {"8.3"}
