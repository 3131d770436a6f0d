"""The automatic fit of the template to a cylindrical scan (library scans: ground truth known)."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.head.template import apply_transform
from app.model.remesh.fit import (
    FitCancelled,
    RemeshSession,
    anchor_positions,
    landmarks_off_scan,
    vertex_errors,
)
from app.model.remesh.rbf import kernel, solve_morph
from app.model.remesh.scan import CylindricalScan, simulate_neutral_scan
from app.model.remesh.surface_distance import point_mesh_distance


@pytest.fixture(scope="session")
def small_library():
    from app.io.library_io import build_default_library

    return build_default_library(small=True)


@pytest.fixture(scope="session")
def fitted(small_library):
    """(template, person template, scan, truth in the scan frame, session, result)."""
    lib = small_library
    person = lib.references[1]
    tm = lib.person_template(person.id)
    scan = simulate_neutral_scan(tm, seed=3)
    truth = apply_transform(np.array(scan.meta["head_to_scanner"]), tm.vertices)
    ses = RemeshSession(lib.template, scan)
    return lib.template, tm, scan, truth, ses, ses.fit(texture=True)


def test_fit_is_close_to_the_true_face(fitted):
    tmpl, _tm, _scan, truth, _ses, res = fitted
    e = vertex_errors(tmpl, res.skin_scan, truth)
    rough = vertex_errors(tmpl, res.alignment.apply(tmpl.vertices), truth)
    # measured 1.5-2.6 mm on the small library; the plain template is 5 mm away on average
    assert e["mean_mm"] < 3.0
    assert e["mean_mm"] < rough["mean_mm"]
    assert e["face_mean_mm"] < 3.0
    assert e["fp"]["9.3"] < 3.0


def test_landmarks_have_confidences_and_cavities_follow_the_morph(fitted):
    tmpl, _tm, _scan, _truth, ses, res = fitted
    for name in ("9.3", "3.5", "3.6", "8.3", "8.4", "2.10"):
        f = res.landmarks[name]
        assert 0.0 <= f.confidence <= 1.0 and f.cue in ("curvature", "texture", "geometry")
    assert res.landmarks["3.5"].cue == "texture"      # the pupils come from the texture
    cav = tmpl.regions["cavities"]
    assert not res.projected[cav].any()
    assert res.projected.mean() > 0.75
    # projected vertices lie on the scan surface
    d = np.abs(ses.radial_offset(res.skin_scan[res.projected]))
    assert np.nanmedian(d) < 0.3


def test_parts_and_pivots_follow_the_face(fitted):
    tmpl, tm, scan, _truth, _ses, res = fitted
    pose = np.array(scan.meta["head_to_scanner"])
    head_from_scan = np.linalg.inv(res.scan_from_head)
    # eyeballs stay spheres of the same size (scaled rigidly) near the true ones
    for name in ("eyeball_l", "eyeball_r"):
        v = res.parts[name]
        r0 = np.linalg.norm(tmpl.parts[name].vertices - tmpl.parts[name].vertices.mean(0), axis=1)
        r1 = np.linalg.norm(v - v.mean(0), axis=1)
        assert np.std(r1 / r0) < 1e-6
        true_c = apply_transform(head_from_scan @ pose, tm.parts[name].vertices).mean(0)
        assert np.linalg.norm(v.mean(0) - true_c) < 4.0
    true_piv = apply_transform(head_from_scan @ pose, np.stack([tm.jaw.pivot_left,
                                                                 tm.jaw.pivot_right]))
    assert np.linalg.norm(res.pivots - true_piv, axis=1).max() < 8.0


def test_texture_is_resampled_into_the_template_uv(fitted):
    tmpl, _tm, scan, _truth, _ses, res = fitted
    assert res.texture.shape == tmpl.texture.shape and res.texture.dtype == np.uint8
    # the texel under the nose tip has the scan's colour there
    uv = tmpl.uv[tmpl.feature_points["9.3"]]
    h, w = res.texture.shape[:2]
    tex = res.texture[int((1 - uv[1]) * h), int(uv[0] * w)].astype(float)
    surf = _ses_surface(fitted)
    i, j = surf.index_of(res.skin_scan[tmpl.feature_points["9.3"]])
    assert np.abs(tex - scan.texture[int(round(i)), int(round(j))]).max() < 40


def _ses_surface(fitted):
    return fitted[4].surface


def test_a_moved_landmark_refits_there(fitted):
    tmpl, _tm, _scan, _truth, ses, res = fitted
    p = res.landmarks["8.3"].position + np.array([3.0, 2.0, 0.0])
    res2 = ses.fit({"8.3": p})
    assert res2.landmarks["8.3"].cue == "user" and res2.landmarks["8.3"].confidence == 1.0
    got = anchor_positions(tmpl, ["8.3"], res2.skin_scan)[0]
    # the corner follows the user's point up to the projection onto the scan
    assert np.linalg.norm(got - p) < 2.0
    assert np.linalg.norm(got - anchor_positions(tmpl, ["8.3"], res.skin_scan)[0]) > 1.5


def test_bad_landmarks_and_scans_are_named(fitted, small_library):
    _tmpl, _tm, scan, _truth, ses, _res = fitted
    with pytest.raises(ValueError, match="unknown feature point '99.9'"):
        ses.fit({"99.9": [0, 0, 0]})
    with pytest.raises(ValueError, match="must be finite"):
        ses.fit({"9.3": [np.nan, 0, 0]})
    far = {"9.3": res_point(ses) + np.array([0.0, 0.0, 40.0])}
    assert "9.3" in landmarks_off_scan(scan, far)
    with pytest.raises(FitCancelled):
        ses.fit(cancel=lambda: True)
    empty = CylindricalScan(np.full((20, 64), np.nan, np.float32), np.zeros((20, 64, 3), np.uint8),
                            -np.pi, 2 * np.pi / 64, 100.0, 1.0)
    with pytest.raises(ValueError, match="no range data"):
        RemeshSession(small_library.template, empty)
    # a plain cylinder: no face on it
    cyl = CylindricalScan(np.full((200, 256), 80.0, np.float32),
                          np.full((200, 256, 3), 150, np.uint8), -np.pi, 2 * np.pi / 256, 100.0, 1.0)
    with pytest.raises(ValueError, match="no face found"):
        RemeshSession(small_library.template, cyl)


def res_point(ses):
    return ses.detection.features["9.3"].position


def test_rbf_morph_interpolates_with_mixed_kernels():
    rng = np.random.default_rng(0)
    c = rng.uniform(-50, 50, (12, 3))
    d = rng.normal(0, 3, (12, 3))
    sharp = np.arange(12) % 2 == 0
    m = solve_morph(c, d, np.where(sharp, 10.0, 60.0), sharp)
    assert np.allclose(m(c), d, atol=1e-8)
    # far from every centre the compact kernels vanish and the exponential ones nearly do
    assert np.abs(m(np.array([[1000.0, 0, 0]]))).max() < 1e-6
    assert kernel(np.array([0.0, 60.0, 70.0]), np.array(60.0), np.array(False)).tolist() == [
        1.0, 0.0, 0.0]


def test_point_mesh_distance():
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], float)
    t = np.array([[0, 1, 2]])
    p = np.array([[2, 2, 5], [20, 0, 0], [-3, -4, 0]], float)
    assert np.allclose(point_mesh_distance(p, v, t), [5, 10, 5])


def test_the_nose_is_found_on_every_reference_persons_scan():
    """On every library scan the nose tip is detected at the nose, not at a pointed chin
    (ref01's chin out-scored its nose once: the tip was found 83 mm low and the fit failed)."""
    from app.io.library_io import build_default_library
    from app.model.remesh.features import detect_features
    from app.model.remesh.fit import anchor_positions

    lib = build_default_library()
    for p in lib.references:
        tm = lib.person_template(p.id)
        scan = simulate_neutral_scan(tm, seed=0)
        nose = detect_features(scan).features["9.3"]
        true = apply_transform(np.array(scan.meta["head_to_scanner"]),
                               anchor_positions(tm, ["9.3"]))[0]
        assert np.linalg.norm(nose.position - true) < 6.0, p.id
        assert nose.confidence > 0.3, p.id
