"""The shared 3D view shows the current tab's scene (issue 25, item 2): a scan opened in Remesh,
then a performance made in Animate: the speaking face is shown, not the scan and its grey fit;
back in Remesh the scan comes back; the same with a Face Space design."""

from __future__ import annotations

import numpy as np
import pytest

TSV = ("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
       "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")


@pytest.fixture
def window(qtbot, make_window, tmp_path, monkeypatch):
    import gc

    gc.collect()
    qtbot.wait(50)
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    win = make_window(size=(1280, 800))
    yield win
    win.tab_pages["Remesh"].scene.clear()
    win.viewer.plotter.close()


def _remesh_visible(win) -> list[str]:
    """The Remesh scene's objects drawn now, and its scalar bar if drawn."""
    scene = win.tab_pages["Remesh"].scene
    out = [k for k, a in scene._actors.items() if a.GetVisibility()]
    bars = win.viewer.plotter.scalar_bars
    out += [f"bar:{t}" for t in bars.keys() if bars[t].GetVisibility()]
    return out


def _open_scan(qtbot, win, tmp_path):
    from app.io.library_io import build_default_library
    from app.io.scans.cylindrical import save_scan
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    lib = build_default_library(small=True)
    path = save_scan(simulate_neutral_scan(lib.person_template(lib.references[0].id), seed=1,
                                           grid=ScanGrid(192, height_step=2.0)),
                     tmp_path / "anna.scan.npz")
    tab = win.tab_pages["Remesh"]
    win.tabs.setCurrentWidget(tab)
    tab.load_scan(str(path))
    qtbot.waitUntil(lambda: tab.result is not None and not tab.busy(), timeout=60_000)
    assert not win.errors, win.errors
    return tab


def _performance(qtbot, win, tmp_path):
    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    tsv = tmp_path / "ma.tsv"
    tsv.write_text(TSV)
    tab.generate(phonemes=str(tsv), show_dialog=False)
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=30_000)
    qtbot.waitUntil(lambda: tab._shown_frame >= 0, timeout=5000)
    return tab


def test_each_tab_shows_its_own_scene(window, qtbot, tmp_path, synthetic_model, small_space,
                                      monkeypatch):
    from app.views import face_space_tab

    viewer = window.viewer
    remesh = _open_scan(qtbot, window, tmp_path)
    assert not viewer.head.skin_actor.GetVisibility()           # the scan stands in for it
    assert {"scan", "fit"} <= set(_remesh_visible(window))
    assert viewer.plotter.widgets.sphere_widgets

    animate = _performance(qtbot, window, tmp_path)
    assert viewer.template is animate.clip.character
    assert viewer.head.skin_actor.GetVisibility(), "the speaking face is hidden"
    assert _remesh_visible(window) == [], "the Remesh scene is still drawn over Animate"
    assert not viewer.plotter.widgets.sphere_widgets
    # the face in the view is the performance's frame, and it follows the playhead
    frame = animate.playback.n_frames // 2
    animate.playback.set_time(animate.playback.time_of(frame))
    viewer.flush()
    np.testing.assert_allclose(np.asarray(viewer.head.skin.points),
                               animate.clip.frame(frame)["skin"], atol=1e-4)

    # back to Remesh: its scan, fit and handles come back, the head goes
    window.tabs.setCurrentWidget(remesh)
    assert {"scan", "fit"} <= set(_remesh_visible(window))
    assert not viewer.head.skin_actor.GetVisibility()
    assert viewer.plotter.widgets.sphere_widgets
    # a landmark move while shown still works (the handles are live)
    first = remesh.result
    remesh.scene.drag_callback_fired("8.3", first.landmarks["8.3"].position + [2.0, 1.0, 2.0])
    qtbot.waitUntil(lambda: remesh.result is not first and not remesh.busy(), timeout=30_000)

    # Face Space: its design (with its heat map) in the view; Animate's face after it
    monkeypatch.setattr(face_space_tab, "build_space",
                        lambda source, project, progress=None: small_space)
    fs = window.tab_pages["Face Space"]
    window.tabs.setCurrentWidget(fs)
    fs.build("builtin")
    qtbot.waitUntil(lambda: fs.space is not None, timeout=20_000)
    assert viewer.template is fs._shown_template and _remesh_visible(window) == []
    fs.heatmap_check.setChecked(True)
    assert viewer.head._scalars_on
    window.tabs.setCurrentWidget(animate)
    assert viewer.template is animate.clip.character
    assert not viewer.head._scalars_on, "Face Space's heat map is left on the speaking face"
    window.tabs.setCurrentWidget(fs)
    assert viewer.template is fs._shown_template and viewer.head._scalars_on

    # Track has no 3D scene: the project's template at rest, nothing of the others
    window.tabs.setCurrentWidget(window.tab_pages["Track"])
    assert viewer.template is window.project_template()
    assert viewer.head.skin_actor.GetVisibility() and not viewer.head._scalars_on
    assert _remesh_visible(window) == []
    np.testing.assert_allclose(np.asarray(viewer.head.skin.points),
                               viewer.template.vertices, atol=1e-6)
