"""The 3D viewer on its own: in-place redraw, posed frames, heat maps, keys, stray actors, ICT.

One viewer is shared by the module (building it costs a GL context); each test starts from the
rest pose with the default toggles.
"""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt

from tests.gui.conftest import open_head_viewer


@pytest.fixture(scope="module")
def shared_viewer(qapp, template):
    yield from open_head_viewer(qapp, template)


@pytest.fixture
def viewer(shared_viewer, qapp, template):
    v = shared_viewer
    v.set_template(template)
    for act, on in ((v.act_wire, False), (v.act_fp, False), (v.act_labels, False),
                    (v.act_texture, True)):
        act.setChecked(on)
    for act in v._part_actions.values():
        act.setChecked(True)
    v.jaw_slider.setValue(0)
    v.set_skin(None)
    v.set_skin_scalars(None)
    v.set_view("front")
    v.flush()
    qapp.processEvents()
    return v


def _props(v) -> list:
    """The VTK objects drawn (3D actors and 2D overlays), in renderer order."""
    props = v.plotter.renderer.GetViewProps()
    return [props.GetItemAsObject(i) for i in range(props.GetNumberOfItems())]


def _diff(a, b) -> float:
    return float(np.abs(a.astype(int) - b.astype(int)).mean())


def test_shape_changes_and_toggles_reuse_the_actors(viewer, qapp, template):
    """A shape change or toggle moves points / flips properties: no actor is added or replaced,
    and each change made in one go is rendered once."""
    v = viewer
    v.act_fp.setChecked(True)
    v.act_labels.setChecked(True)
    v.flush()
    before = _props(v)
    skin_mesh, fp = v.head.skin, v.head._fp.glyphs
    moved = template.vertices + np.array([0.0, 3.0, 0.0])
    count = v.render_count
    v.set_skin(moved)
    v.jaw_slider.setValue(150)  # 15 degrees, in the same event-loop turn
    qapp.processEvents()
    assert v.render_count == count + 1, "two changes in one go must render once"
    expected = template.posed(np.deg2rad(15.0), skin=moved)
    np.testing.assert_allclose(v.head.skin.points, expected["skin"])
    np.testing.assert_allclose(v.head.part_meshes["lower_teeth"].points, expected["lower_teeth"])
    fp_index = template.feature_points["2.1"]
    assert np.linalg.norm(v.head._fp.glyphs.points - expected["skin"][fp_index], axis=1).min() \
        < 1.5, "the feature-point spheres did not follow the jaw"
    for act in (v.act_wire, v.act_texture, v.act_labels, v.act_fp):
        act.toggle()
        act.toggle()
    qapp.processEvents()
    assert _props(v) == before, "an actor was rebuilt"
    assert v.head.skin is skin_mesh and v.head._fp.glyphs is fp


def test_template_switch_comes_back_from_the_cache(viewer, template):
    import dataclasses

    v = viewer
    first = v.head
    other = dataclasses.replace(template, name="copy")
    v.set_template(other)
    assert v.head is not first and v.template is other
    assert not first.skin_actor.GetVisibility()
    v.set_template(template)
    assert v.head is first, "a template shown before must come back from the cache"
    assert first.skin_actor.GetVisibility()


def test_set_frame_draws_a_posed_frame(viewer, template):
    v = viewer
    base = v.screenshot(None)
    frame = template.posed(np.deg2rad(20.0))
    frame["tongue"] = frame["tongue"] + np.array([0.0, 0.0, 6.0])  # stuck out
    v.set_frame(frame)
    np.testing.assert_allclose(v.head.skin.points, frame["skin"])
    np.testing.assert_allclose(v.head.part_meshes["tongue"].points, frame["tongue"])
    opened = v.screenshot(None)
    assert _diff(opened, base) > 0.2, "the posed frame did not show"
    # the jaw preview is not added on top of a frame
    assert v.jaw_angle() == 0.0
    with pytest.raises(ValueError, match="tongue"):
        v.set_frame({"tongue": np.zeros((3, 3))})
    with pytest.raises(KeyError, match="wings"):
        v.set_frame({"wings": np.zeros((3, 3))})


def test_set_frame_takes_an_animation_clip_frame(viewer, template):
    from app.model.animation.clip import AnimationClip

    n = template.n_vertices
    lift = np.zeros((1, n, 3), np.float32)
    lift[0, :, 1] = 2.0
    clip = AnimationClip(character=template, times=np.arange(3) / 25.0, fps=25.0,
                         target_names=("lift",), target_deltas=lift,
                         weights=np.array([[0.0], [0.5], [1.0]], np.float32),
                         jaw_angle=np.array([0.0, 0.2, 0.35]), tongue=np.zeros((3, 2)))
    v = viewer
    v.set_frame(clip.frame(2))
    np.testing.assert_allclose(v.head.skin.points, clip.frame(2)["skin"])
    np.testing.assert_allclose(v.head.part_meshes["lower_teeth"].points,
                               clip.frame(2)["lower_teeth"])


def test_skin_scalars_heat_map_and_back(viewer, template):
    v = viewer
    base = v.screenshot(None)
    values = template.vertices[:, 1]  # height in mm
    v.set_skin_scalars(values, cmap="viridis", title="height (mm)")
    heat = v.screenshot(None)
    assert _diff(heat, base) > 5.0, "the heat map did not show"
    assert v.head.scalar_bar.GetVisibility() and v.head.scalar_bar.GetTitle() == "height (mm)"
    lo, hi = v.head._skin.mapper.GetScalarRange()
    assert lo == pytest.approx(values.min()) and hi == pytest.approx(values.max())
    v.set_skin_scalars(values, clim=(0.0, 10.0))
    assert v.head._skin.mapper.GetScalarRange() == (0.0, 10.0)
    # it stays on across shape changes
    v.set_skin(template.vertices + 1.0)
    assert v.head._skin.mapper.GetScalarVisibility()
    v.set_skin(None)
    v.set_skin_scalars(None)
    assert not v.head.scalar_bar.GetVisibility()
    assert _diff(v.screenshot(None), base) < 0.05, "the texture did not come back"
    with pytest.raises(ValueError, match="shape"):
        v.set_skin_scalars(np.zeros(5))
    with pytest.raises(ValueError, match="clim"):
        v.set_skin_scalars(values, clim=(3.0, 1.0))


def test_no_stray_dots_after_labels_off(viewer):
    """F, L, L, F and a zoom leave exactly the picture without feature points (one-pixel
    points of a never-removed label actor used to stay)."""
    v = viewer
    v.plotter.camera.zoom(2.0)
    base = v.screenshot(None)
    v.act_fp.setChecked(True)
    v.act_labels.setChecked(True)
    with_labels = v.screenshot(None)
    assert _diff(with_labels, base) > 0.2
    v.act_labels.setChecked(False)
    v.act_fp.setChecked(False)
    v.jaw_slider.setValue(100)
    v.jaw_slider.setValue(0)
    after = v.screenshot(None)
    changed = np.abs(after.astype(int) - base.astype(int)).sum(axis=2) > 30
    assert changed.sum() == 0, f"{changed.sum()} pixels differ: stray marks left behind"


def test_labels_are_placed_without_overlap(viewer):
    v = viewer
    v.act_fp.setChecked(True)
    v.act_labels.setChecked(True)
    v.set_view("three_quarter")
    v.screenshot(None)
    fp = v.head._fp
    shown = np.flatnonzero(fp.shown)
    assert 10 <= len(shown) < len(fp.names), "labels: none placed, or the far side shown too"
    q = fp.quads.points.reshape(-1, 4, 3)[shown, :, :2]
    lo, hi = q.min(axis=1), q.max(axis=1)
    for a in range(len(shown)):
        for b in range(a + 1, len(shown)):
            overlap = np.all(lo[a] < hi[b]) and np.all(lo[b] < hi[a])
            assert not overlap, f"labels {fp.names[shown[a]]} and {fp.names[shown[b]]} overlap"


def test_vtk_key_bindings_do_nothing(viewer, qtbot):
    """Shift+W (VTK: wireframe), v (pyvista: isometric camera), 3 with stereo... typed in the 3D
    view must only reach the application's own shortcuts."""
    v = viewer
    v.plotter.setFocus()
    cam = v.plotter.camera_position
    actors = [v.head.skin_actor, *v.head.part_actors.values()]
    qtbot.keyClick(v.plotter, Qt.Key_W, Qt.ShiftModifier)
    assert all(a.GetProperty().GetRepresentation() == 2 for a in actors), \
        "Shift+W switched the mesh to wireframe behind the toolbar's back"
    assert not v.act_wire.isChecked()
    qtbot.keyClick(v.plotter, Qt.Key_V)
    qtbot.keyClick(v.plotter, Qt.Key_Up)
    assert v.plotter.camera_position == cam, "a VTK key moved the camera"
    qtbot.keyClick(v.plotter, Qt.Key_3)
    assert not v.plotter.render_window.GetStereoRender(), "3 switched on VTK's stereo"


def test_ict_model_starts_without_lash_cards_and_texture_toggle(viewer, ict_dir):
    from app.io.ict import load_ict_template

    t = load_ict_template(ict_dir / "ict_face_model_light.npz")
    v = viewer
    v.set_template(t)
    assert not v.act_texture.isEnabled(), "Texture toggle enabled for a model with no texture"
    for name in ("eyelashes_l", "eyelashes_r"):
        assert not v._part_actions[name].isChecked()
        assert not v.head.part_actors[name].GetVisibility()
    assert v._part_actions["eyeball_l"].isChecked()
    v._part_actions["eyelashes_l"].setChecked(True)  # the user can still show them
    assert v.head.part_actors["eyelashes_l"].GetVisibility()


def test_after_a_frame_the_pose_puts_every_part_back(viewer, template):
    v = viewer
    frame = template.posed(np.deg2rad(10.0))
    frame["eyeball_l"] = frame["eyeball_l"] + np.array([0.0, 0.0, 4.0])
    v.set_frame(frame)
    v.set_skin(None)  # back to the rest pose with the (closed) jaw preview
    rest = template.posed(0.0)
    for name in ("eyeball_l", "lower_teeth", "tongue"):
        np.testing.assert_allclose(v.head.part_meshes[name].points, rest[name], err_msg=name)
    np.testing.assert_allclose(v.head.skin.points, rest["skin"])
