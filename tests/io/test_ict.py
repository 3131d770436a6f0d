"""The ICT Face Model becomes a Template through the same class (skipped without the data)."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.ict import is_ict_file, load_ict_template
from app.io.template_io import load_template, save_template
from app.model.head.template import FP_TO_MULTIPIE68, REQUIRED_REGIONS


@pytest.fixture(scope="module")
def ict(request):
    from app.datasets import dataset

    d = dataset("ict-facekit")
    if d is None:
        pytest.skip("third-party data 'ict-facekit' not found (set VISEME_STUDIO_DATA or place "
                    "../shared/data/ict-facekit beside the checkout)")
    path = d / "ict_face_model_light.npz"
    return path, load_ict_template(path)


def test_loads_as_template(ict):
    path, t = ict
    assert is_ict_file(path)
    t.validate()
    assert t.n_vertices == 14062 and t.units == "mm"
    raw = np.load(path)
    np.testing.assert_allclose(t.vertices, raw["neutral"][:14062] * 10.0, rtol=1e-6)
    # nose tip (landmark 30) at about (0, 4.1, 130.7) mm, as the data README says
    np.testing.assert_allclose(t.vertices[t.feature_points["9.3"]], [0, 4.1, 130.7], atol=1.0)
    for name in REQUIRED_REGIONS:
        assert t.regions[name].size > 0, name
    assert list(t.regions["landmarks_multipie68"]) == list(raw["landmarks_multipie68"])
    for name in ("eyeball_l", "eyeball_r", "upper_teeth", "lower_teeth", "upper_gums",
                 "lower_gums", "tongue", "eyelashes_l", "eyelashes_r"):
        assert len(t.parts[name].vertices) > 100, name
    assert t.parts["lower_teeth"].follows == "jaw" and t.parts["upper_teeth"].follows == "skull"
    # the lash cards are drawn see-through (meant for an alpha texture), everything else solid
    assert t.parts["eyelashes_l"].opacity < 0.5 and t.parts["eyeball_l"].opacity == 1.0
    assert set(FP_TO_MULTIPIE68) <= set(t.feature_points)
    # left is the person's left (+x)
    assert t.vertices[t.feature_points["3.7"], 0] > 30 > -30 > t.vertices[t.feature_points["3.8"], 0]


def test_jaw_reproduces_jaw_open(ict):
    """The fitted roll-and-glide jaw explains the model's own jawOpen shape."""
    path, t = ict
    raw = np.load(path)
    names = list(raw["expression_names"])
    delta = raw["expression_deltas"][names.index("jawOpen")] * 10.0
    lo, hi = 19247, 21451
    target = raw["neutral"][lo:hi] * 10.0 + delta[lo:hi]
    # a point fixed to the mandible (a lower incisor tip) gives the opening angle
    tip = int(np.argmax(raw["neutral"][lo:hi, 2]))
    rest_tip = raw["neutral"][lo + tip] * 10.0
    angle = t.jaw.angle_from_chin(rest_tip, target[tip])
    moved = t.posed(angle)["lower_teeth"]
    err = np.linalg.norm(moved - target, axis=1)
    print(f"\nICT jawOpen: angle {np.degrees(angle):.1f} deg, lower teeth error "
          f"mean {err.mean():.2f} mm, max {err.max():.2f} mm")
    assert 5 < np.degrees(angle) < 40
    assert err.mean() < 1.0
    # the skin follows: lips and chin move like the data
    idx = [t.feature_points[k] for k in ("2.1", "2.3", "8.2", "2.11", "2.12")]
    skin_err = np.linalg.norm(t.posed(angle)["skin"][idx] - (t.vertices[idx] + delta[idx]), axis=1)
    motion = np.linalg.norm(delta[idx], axis=1)
    print(f"ICT jawOpen: chin and lower lip FPs error max {skin_err.max():.2f} mm "
          f"(they move {motion.min():.1f}..{motion.max():.1f} mm)")
    # a rigid motion blended by one weight per vertex cannot stretch skin: allow 20 %
    assert np.all(skin_err < 0.2 * motion)


def test_round_trips_through_a_template_file(ict, tmp_path):
    _, t = ict
    p = tmp_path / "ict.npz"
    save_template(t, p)
    back = load_template(p)
    np.testing.assert_array_equal(back.vertices, t.vertices)
    assert back.feature_points == t.feature_points
    assert not is_ict_file(p)


def test_renders(ict, tmp_path):
    from app.render.head import render_template_png

    _, t = ict
    paths = render_template_png(t, tmp_path / "ict.png", size=(300, 300))
    from PIL import Image

    for p in paths:
        img = np.asarray(Image.open(p).convert("RGB")).astype(float)
        assert img.std() > 15, f"{p} looks blank"
    # the model has no pupil part (its iris sits behind the cornea): pupils are painted on the
    # eyeballs, so the eyes are not blank white; a close front view of the left eye shows them
    import pyvista as pv

    from app.render.head import HeadActor

    c = t.parts["iris_l"].vertices.mean(axis=0)
    pl = pv.Plotter(off_screen=True, window_size=[200, 200])
    try:
        HeadActor(pl, t)
        pl.camera_position = [tuple(c + [0, 0, 60]), tuple(c), (0, 1, 0)]
        pl.camera.view_angle = 20
        pl.reset_camera_clipping_range()
        img = pl.screenshot(return_img=True).astype(float)
    finally:
        pl.close()
    centre = img[90:110, 90:110].sum(axis=2)
    assert centre.min() < 150, "no dark pupil at the eye centre"


def test_foreign_files(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, neutral=np.zeros((5, 3)))
    assert not is_ict_file(p)
    with pytest.raises(InputFileError, match="field 'faces'"):
        load_ict_template(p)
    with pytest.raises(InputFileError, match="no such file"):
        load_ict_template(tmp_path / "missing.npz")
    np.savez(p, neutral=np.zeros((5, 3)), faces=np.zeros((2, 4), int),
             landmarks_multipie68=np.zeros(68, int))
    with pytest.raises(InputFileError, match="field 'neutral'"):
        load_ict_template(p)
