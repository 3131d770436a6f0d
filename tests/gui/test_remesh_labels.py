"""Issue 25 item 17: in the Remesh tab no landmark label covers the scale bar of the fit's heat
map or its title, at the default window size and the small one, from the standard views.

The boxes are measured in the rendered pixels, not taken from the placement code: the scale
bar's box is where the picture changes when the bar is hidden (bar, tick labels and title), a
label's pixels are where it changes when the labels are hidden.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

SIZES = [(1280, 800), (1024, 700)]
VIEWS = ["front", "three_quarter", "side"]


@pytest.fixture(scope="module")
def scan_file(tmp_path_factory):
    from app.io.library_io import build_default_library
    from app.io.scans.cylindrical import save_scan
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    lib = build_default_library(small=True)
    return save_scan(simulate_neutral_scan(lib.person_template(lib.references[0].id), seed=1,
                                           grid=ScanGrid(256, height_step=1.5)),
                     tmp_path_factory.mktemp("scan") / "anna.scan.npz")


def _hidden(viewer, actors) -> np.ndarray:
    """The view rendered with ``actors`` hidden (then shown again)."""
    for a in actors:
        a.SetVisibility(False)
    try:
        return viewer.screenshot(None)
    finally:
        for a in actors:
            a.SetVisibility(True)


def _pan_onto(viewer, point, target_xy) -> None:
    """Move the camera sideways so ``point`` (mm) shows at ``target_xy`` (image pixels, y
    down)."""
    ren = viewer.plotter.renderer
    ren.SetWorldPoint(*point, 1.0)
    ren.WorldToDisplay()
    z = ren.GetDisplayPoint()[2]
    ren.SetDisplayPoint(target_xy[0], ren.GetSize()[1] - target_xy[1], z)
    ren.DisplayToWorld()
    w = np.asarray(ren.GetWorldPoint(), dtype=float)
    delta = np.asarray(point, dtype=float) - w[:3] / w[3]
    cam = ren.GetActiveCamera()
    cam.SetPosition(*(np.asarray(cam.GetPosition()) + delta))
    cam.SetFocalPoint(*(np.asarray(cam.GetFocalPoint()) + delta))
    ren.ResetCameraClippingRange()


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 12


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    ys, xs = np.nonzero(mask)
    return None if xs.size == 0 else (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))


@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_landmark_labels_clear_the_scale_bar(make_window, qtbot, scan_file, size,
                                             screenshot_dir):
    from app.render.remesh_view import FIT_SCALARS

    win = make_window(size=size)
    try:
        tab = win.tab_pages["Remesh"]
        win.tabs.setCurrentWidget(tab)
        tab.chk_side.setChecked(False)
        tab.load_scan(str(scan_file))
        qtbot.waitUntil(lambda: tab.result is not None and not tab.busy(), timeout=60_000)
        assert not win.errors
        viewer, scene = win.viewer, tab.scene
        bar = viewer.plotter.scalar_bars[FIT_SCALARS]
        labels = scene.label_actors()
        assert labels, "the landmarks are labelled"
        cases = [(view, zoom, False) for view in VIEWS for zoom in (1.0, 1.6)]
        # the worst case: the user pans the chin's landmark onto the scale bar's title
        cases += [("front", 1.0, True), ("front", 1.8, True), ("side", 1.4, True)]
        for view, zoom, pan in cases:
            viewer.set_view(view)
            viewer.plotter.camera.zoom(zoom)
            bar_box = _box(_changed(_hidden(viewer, labels), _hidden(viewer, [*labels, bar])))
            assert bar_box is not None, "the scale bar shows"
            if pan:
                x0, y0, x1, y1 = bar_box
                _pan_onto(viewer, tab.result.landmarks["2.1"].position,
                          (0.5 * (x0 + x1), y0 + 0.2 * (y1 - y0)))
            shot = viewer.screenshot(None)
            # the bar alone (labels hidden in both: they are placed around it)
            bar_box = _box(_changed(_hidden(viewer, labels), _hidden(viewer, [*labels, bar])))
            label_px = _changed(shot, _hidden(viewer, labels))
            assert label_px.sum() > 200, f"{view}: no label drawn"
            x0, y0, x1, y1 = bar_box
            inside = label_px[max(y0 - 2, 0): y1 + 3, max(x0 - 2, 0): x1 + 3]
            tag = f"{size[0]}x{size[1]}_{view}_{zoom}{'_pan' if pan else ''}"
            if inside.any() or os.environ.get("VS_KEEP_LABEL_SHOTS"):
                from PIL import Image

                Image.fromarray(shot).save(screenshot_dir / f"remesh_labels_{tag}.png")
            assert not inside.any(), (f"{tag}: {int(inside.sum())} label pixels inside the "
                                      f"scale bar's box {bar_box}")
            # every label is still drawn (none dropped to make room)
            assert len(scene.label_boxes) == len(labels)
    finally:
        tab.scene.clear()
        win.viewer.plotter.close()
