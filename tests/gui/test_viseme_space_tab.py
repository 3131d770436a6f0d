"""The Viseme Space tab driven as a user would: build, move a slider, pick components, show a
personalised and a copied viseme, undo the build; a screenshot for the README."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt

from app.io.library_io import save_library_to_project
from tests.viseme_small import small_build


@pytest.fixture
def window(make_window):
    return make_window(size=(1400, 1000))


def test_build_sliders_scatter_and_visemes(window, qtbot, screenshot_dir):
    lib = small_build()[0]
    save_library_to_project(lib, window.project)
    tab = window.tab_pages["Viseme Space"]
    window.tabs.setCurrentWidget(tab)
    assert not tab.sliders[0].isEnabled()
    # cancelled at once: nothing is stored, the button comes back
    tab.build()
    tab.job.cancel()
    qtbot.waitUntil(lambda: not tab.job.running, timeout=60_000)
    assert window.project.get_value("viseme_space") is None and tab.space is None
    assert tab.build_button.isEnabled() and not window.errors
    qtbot.mouseClick(tab.build_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.space is not None, timeout=120_000)
    assert not window.errors
    assert window.project.get_value("viseme_space") is not None
    assert "16 components explain" in tab.info.text()
    assert tab.slider_names[0].text().startswith("1. ")
    # a slider moves the character's face in the viewer and in the heat map
    before = window.viewer.head.skin.points.copy()
    tab.sliders[0].setValue(250)
    after = window.viewer.head.skin.points.copy()
    assert np.abs(after - before).max() > 0.5
    assert "largest displacement" in tab.heat_label.text()
    # two components for the scatter
    tab.axis_x.setCurrentIndex(2)
    tab.axis_y.setCurrentIndex(5)
    assert tab.scatter.axes == (2, 5)
    # a personalised viseme, then the same viseme copied from a reference person
    tab.character.setCurrentText("ref02")
    assert tab.weights["ref02"] == pytest.approx(1.0, abs=1e-6)
    tab.character.setCurrentText("ref01")
    tab.viseme.setCurrentText("vowel_open")
    tab.personal_button.setChecked(True)
    qtbot.mouseClick(tab.show_button, Qt.LeftButton)
    personal = window.viewer.head.skin.points.copy()
    assert np.allclose(tab.coords, np.clip(tab.personal["vowel_open"].mean, -3, 3))
    tab.copied_button.setChecked(True)
    tab.copy_person.setCurrentText("ref03")
    qtbot.mouseClick(tab.show_button, Qt.LeftButton)
    copied = window.viewer.head.skin.points.copy()
    assert np.abs(copied - personal).max() > 0.05
    tab.personal_button.setChecked(True)
    qtbot.mouseClick(tab.show_button, Qt.LeftButton)
    window.grab().save(str(screenshot_dir / "viseme_space_tab.png"))
    assert (screenshot_dir / "viseme_space_tab.png").stat().st_size > 20_000
    # PCA modes beside ICA modes
    tab.pca_button.setChecked(True)
    assert tab.slider_names[0].text().startswith("PCA 1")
    # the build is one undo step
    window.undo_stack.undo()
    assert window.project.get_value("viseme_space") is None
    assert tab.space is None and not tab.sliders[0].isEnabled()
    window.undo_stack.redo()
    assert tab.space is not None


def test_build_from_a_folder_of_tracked_takes(window, qtbot, tmp_path, track_take, ref01_take):
    """'tracked takes': two recordings tracked in the worker and four marker files with
    TextGrid phonemes, from one folder; cancel first, then build; one undo step."""
    from app.io.library_io import build_default_library
    from app.io.markers import MarkerSet, write_c3d, write_csv
    from app.io.phoneme_files import write_textgrid
    from app.io.takes import load_take

    lib = build_default_library(small=True)
    save_library_to_project(lib, window.project)
    folder = tmp_path / "takes"
    folder.mkdir()
    (folder / "ref00_a").symlink_to(track_take, target_is_directory=True)
    (folder / "ref01_a").symlink_to(ref01_take, target_is_directory=True)
    # six 16-frame takes: frames with most lip dots hidden at a press are dropped, and 16
    # modes need 64 frames
    for name, rec, write in (("ref00_b.c3d", track_take, write_c3d),
                             ("ref01_b.csv", ref01_take, write_csv),
                             ("ref00_c.csv", track_take, write_csv),
                             ("ref01_c.c3d", ref01_take, write_c3d)):
        t = load_take(rec)
        write(MarkerSet(t.labels, t.points, t.flags, 25.0), folder / name)
        write_textgrid(lib.sentence("s01").phoneme_track(),
                       folder / (name[:-4] + ".TextGrid"))
    tab = window.tab_pages["Viseme Space"]
    window.tabs.setCurrentWidget(tab)
    tab.source.setCurrentText("tracked takes")
    tab.ask_take_folder = lambda: str(folder)
    tab.build()
    tab.job.cancel()
    qtbot.waitUntil(lambda: not tab.job.running, timeout=60_000)
    assert window.project.get_value("viseme_space") is None and tab.build_button.isEnabled()
    qtbot.mouseClick(tab.build_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: tab.space is not None or bool(window.errors), timeout=120_000)
    assert not window.errors
    info = tab.space.info
    assert info["source"] == "tracked" and len(info["takes"]) == 6 and info["frames"] >= 80
    assert "(tracked)" in tab.info.text() and "dot warp error" in tab.info.text()
    window.undo_stack.undo()
    assert window.project.get_value("viseme_space") is None
