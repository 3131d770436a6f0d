"""The Face Space tab driven as a user would: build, drag gender and age, undo, save a
character, reopen the project and find it with its weights."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt

from app.io.project.characters import list_characters, load_character
from app.io.project.document import Project
from app.views import face_space_tab


@pytest.fixture
def window(make_window, monkeypatch, small_space):
    calls = []

    def fake_build(source, project, progress=None):
        calls.append(source)
        progress(0.5, "building")
        return small_space

    monkeypatch.setattr(face_space_tab, "build_space", fake_build)
    win = make_window(size=(900, 640))   # software GL under Xvfb: fewer pixels, faster renders
    win.build_calls = calls
    yield win
    # release the GL context now, not whenever the garbage collector gets to the window
    win.viewer.plotter.close()


def _drag(qtbot, sd_slider, target_sd: float) -> None:
    """Press the handle, move in a few steps to ``target_sd``, release (like a mouse drag)."""
    s = sd_slider.slider
    s.setSliderDown(True)
    sd_slider.pressed.emit()
    start = s.value()
    end = int(round(target_sd * face_space_tab.TICKS_PER_SD))
    for v in np.linspace(start, end, 3)[1:]:
        s.setValue(int(v))
        qtbot.wait(5)
    s.setSliderDown(False)          # emits sliderReleased


def _viewer_skin(win) -> np.ndarray:
    return np.asarray(win.viewer.head.skin.points, dtype=float).copy()


def test_drag_undo_save_reopen(window, qtbot, tmp_path, screenshot_dir):
    tab = window.tab_pages["Face Space"]
    window.tabs.setCurrentWidget(tab)
    tab.build("builtin")
    qtbot.waitUntil(lambda: tab.space is not None, timeout=20000)
    space = tab.space
    assert window.build_calls == ["builtin"]
    assert "keep 98 %" in tab.summary_label.text()
    skin0 = _viewer_skin(window)
    assert np.allclose(skin0, space.skin(np.zeros(space.n_shape)), atol=1e-4)

    # drag gender to 0.8 SD (male is +1 SD): the head is what the model says, age unchanged
    g = space.shape.attributes["gender"]
    age0 = space.attribute_value("age", np.zeros(space.n_shape))
    _drag(qtbot, tab.shape_sliders["gender"], 0.8)
    expect = space.with_attribute(np.zeros(space.n_shape), "gender", g.from_sd(0.8))
    assert np.allclose(tab._cs, expect, atol=1e-9)
    window.viewer.flush() if hasattr(window.viewer, "flush") else None
    assert np.allclose(_viewer_skin(window), space.skin(expect), atol=1e-4)
    assert space.attribute_value("age", tab._cs) == pytest.approx(age0, abs=1e-6)
    assert tab.shape_sliders["age"].sd() == pytest.approx(0.0, abs=0.01)
    assert window.undo_stack.count() == 1             # one drag, one undo step

    # then age to +1.5 SD (the oldest face is +1.6)
    _drag(qtbot, tab.shape_sliders["age"], 1.5)
    assert window.undo_stack.count() == 2
    assert space.attribute_value("age", tab._cs) == pytest.approx(
        space.shape.attributes["age"].from_sd(1.5))
    assert space.attribute_value("gender", tab._cs) == pytest.approx(g.from_sd(0.8))
    both = tab._cs.copy()
    window.viewer.screenshot(screenshot_dir / "face_space_tab_view.png")
    window.grab().save(str(screenshot_dir / "face_space_tab.png"))

    # undo the age drag: back to the gender-only face, sliders and head follow
    window.undo_stack.undo()
    assert np.allclose(tab._cs, expect, atol=1e-9)
    assert tab.shape_sliders["age"].sd() == pytest.approx(0.0, abs=0.01)
    assert np.allclose(_viewer_skin(window), space.skin(expect), atol=1e-4)
    window.undo_stack.redo()
    assert np.allclose(tab._cs, both)

    # projection bars and the residual heat map
    weights, proj = tab.last_projection
    assert sum(weights.values()) == pytest.approx(1.0)
    assert set(tab.weight_bars.weights) == set(space.reference_ids)
    plain = window.viewer.screenshot(None).astype(int)
    tab.heatmap_check.setChecked(True)
    assert "mm" in tab.residual_label.text()
    heat = window.viewer.screenshot(None).astype(int)
    assert np.abs(heat - plain).mean() > 0.5, "the residual heat map did not show"
    window.viewer.screenshot(screenshot_dir / "face_space_tab_heatmap.png")
    tab.heatmap_check.setChecked(False)

    # a texture slider changes the texture shown
    before = window.viewer.screenshot(None).astype(int)
    _drag(qtbot, tab.texture_sliders["pc0"], 2.5)
    assert tab._ct[0] == pytest.approx(2.5)
    assert np.array_equal(tab._shown_texture, tab._ct)
    assert np.abs(window.viewer.screenshot(None).astype(int) - before).mean() > 0.2

    # save as a character (one undo step), save the project, reopen, find it with weights
    tab.name_edit.setText("Old man")
    n = window.undo_stack.count()
    assert tab.save_character()
    assert window.undo_stack.count() == n + 1
    assert list_characters(window.project) == ["Old man"]
    path = tmp_path / "design.vsproj"
    window.ask_save_path = lambda: str(path)
    assert window.save_as()
    reopened = Project.load(path)
    ch = load_character(reopened, "Old man", space.template)
    assert ch.weights == pytest.approx(weights)
    assert np.allclose(ch.coefficients[: space.n_shape], both)
    assert ch.template.texture.shape == (32, 32, 3)
    # the design itself is in the project too
    assert window.open_project(path)
    qtbot.waitUntil(lambda: np.allclose(tab._cs, both), timeout=5000)
    assert "character: Old man" in [tab.start_combo.itemText(i)
                                    for i in range(tab.start_combo.count())]
    tab.start_from("character:Old man")
    assert np.allclose(tab._cs, both, atol=1e-6)

    # the texture can follow the shape's attributes
    tab.link_check.setChecked(True)
    _drag(qtbot, tab.shape_sliders["age"], -1.0)
    young = space.shape.attributes["age"].from_sd(-1.0)
    assert space.attribute_value("age", tab._ct, texture=True) == pytest.approx(young)
    tab.link_check.setChecked(False)

    # buttons, keyboard, export, a bad name
    tab.random_face()
    assert np.abs(tab._cs).max() > 0.1
    tab.average_face()
    assert np.abs(tab._cs).max() == 0
    assert tab.start_from("person:ref02")
    cs, _ = tab.space.person_coefficients("ref02")
    assert np.allclose(tab._cs, cs)
    assert tab.last_projection[0]["ref02"] == pytest.approx(1.0, abs=1e-9)
    # keyboard steps on one slider merge into one undo step
    n = window.undo_stack.count()
    s = tab.shape_sliders["pc0"].slider
    s.setFocus()
    for _ in range(3):
        qtbot.keyClick(s, Qt.Key_Right)
    assert window.undo_stack.count() == n + 1
    written = tab.export_to(tmp_path / "head.glb")
    assert written[0].stat().st_size > 10_000
    # a bad character name is refused with a message, the tab stays usable
    tab.name_edit.setText("a/b")
    assert not tab.save_character()
    assert window.errors and "character name" in window.errors[-1][1]
    tab.reset_face()
    assert np.allclose(tab._cs, cs)



def test_sliders_say_when_they_go_past_the_data(window, qtbot):
    """Issue 25, item 15: a slider past what the population spans is marked, with the span in
    its tooltip."""
    tab = window.tab_pages["Face Space"]
    window.tabs.setCurrentWidget(tab)
    tab.build("builtin")
    qtbot.waitUntil(lambda: tab.space is not None, timeout=20000)
    s = tab.shape_sliders["pc0"]
    lo, hi = s.data_range
    col = tab.space.coefficients[:, 0]
    assert (lo, hi) == pytest.approx((col.min(), col.max()))
    assert "span" in s.slider.toolTip()
    assert "beyond" not in s.value_label.text()
    _drag(qtbot, s, min(hi + 0.5, s.slider.maximum() / face_space_tab.TICKS_PER_SD))
    assert s.sd() > hi and "beyond the data" in s.value_label.text()
    assert "d08a00" in s.value_label.styleSheet()
    age = tab.shape_sliders["age"]
    alo, ahi = age.data_range
    ages = tab.space.labels["age"]
    a = tab.space.shape.attributes["age"]
    assert a.from_sd(alo) == pytest.approx(ages.min()) and a.from_sd(ahi) == pytest.approx(ages.max())
    window.undo_stack.undo()
    assert "beyond" not in s.value_label.text() and s.value_label.styleSheet() == ""


def test_attribute_sliders_span_the_data_in_years(window, qtbot):
    """Issue 25, item 15: the age slider runs from the youngest to the oldest face the Face Space
    was learned from (not 3 SD either side: -2 to 95 years on the built-in population), its
    tooltip gives that range in years, and dragging it end to end moves the head by exactly the
    population's age change."""
    tab = window.tab_pages["Face Space"]
    window.tabs.setCurrentWidget(tab)
    tab.build("builtin")
    qtbot.waitUntil(lambda: tab.space is not None, timeout=20000)
    space = tab.space
    ages = space.labels["age"]
    a = space.shape.attributes["age"]
    s = tab.shape_sliders["age"]
    lo_sd, hi_sd = (s.slider.minimum() / face_space_tab.TICKS_PER_SD,
                    s.slider.maximum() / face_space_tab.TICKS_PER_SD)
    assert a.from_sd(lo_sd) == pytest.approx(ages.min(), abs=0.2)
    assert a.from_sd(hi_sd) == pytest.approx(ages.max(), abs=0.2)
    tip = s.slider.toolTip()
    assert f"{ages.min():g} years" in tip and f"{ages.max():g} years" in tip
    assert "in years" in tip
    _drag(qtbot, s, lo_sd)
    assert space.attribute_value("age", tab._cs) == pytest.approx(ages.min(), abs=1e-6)
    assert s.value_label.text().startswith(f"{ages.min():.0f} years")
    assert "beyond" not in s.value_label.text()
    young = _viewer_skin(window)
    _drag(qtbot, s, hi_sd)
    assert space.attribute_value("age", tab._cs) == pytest.approx(ages.max(), abs=1e-6)
    assert "beyond" not in s.value_label.text()
    moved = _viewer_skin(window) - young
    np.testing.assert_allclose(moved, space.attribute_sweep("age"), atol=1e-3)
    # gender spans female (0) to male (1), the labels it was learned from
    g = tab.shape_sliders["gender"]
    gattr = space.shape.attributes["gender"]
    assert gattr.from_sd(g.ends[0]) == pytest.approx(0.0)
    assert gattr.from_sd(g.ends[1]) == pytest.approx(1.0)
    # a face the model puts past the data (a far random face) is still marked
    cs = space.with_attribute(np.zeros(space.n_shape), "age", ages.max() + 30.0)
    tab._push_design(cs, tab._ct, "far")
    assert "beyond the data" in s.value_label.text()
    assert s.slider.value() == s.slider.maximum()
