"""Viseme Space: the dot warp, PCA + ICA, canonical components, visemes, personalisation."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import UserError
from app.model.viseme_space import warp as dw
from app.model.viseme_space.regions import REGIONS, face_regions, mode_name
from app.model.viseme_space.space import (
    VisemePoint,
    VisemeSet,
    face_space_weights,
    fit_viseme_space,
    viseme_frames,
    viseme_points,
)
from tests.viseme_small import small_build


@pytest.fixture(scope="module")
def built():
    return small_build()


# ------------------------------------------------------------------------------------- warp
def _open_frame(lib, person_id):
    from app.model.studio.library import simulate_performance

    perf = simulate_performance(lib, person_id, lib.sentences_of("train")[0].id)
    i = int(np.argmax(perf.jaw_angle))
    return perf, i


def test_warp_keeps_the_lips_apart_where_the_dots_say_so(built):
    """An open-mouth frame: the lower lip's seam row follows the lower lip's dots; a plain 3D
    warp (no lip separation) drags it towards the upper lip."""
    from app.model.viseme_space.training import person_dot_layout

    lib = built[0]
    t = lib.template
    tris = t.triangles()
    p = lib.references[0]
    perf, i = _open_frame(lib, p.id)
    lay = person_dot_layout(lib, p.id)
    nd = lay.positions(p.shape, tris)
    dots = lay.positions(perf.skin[i], tris)
    seam_lo, seam_up = t.regions["inner_lip_lower"], t.regions["inner_lip_upper"]
    truth = perf.skin[i]
    gap = np.linalg.norm(truth[seam_lo].mean(0) - truth[seam_up].mean(0))
    assert gap > 5.0, "the test frame should have the mouth open"
    errs = {}
    for lift in (0.0, dw.LIP_GAP_MM):
        w = dw.make_dot_warp(t, p.shape, nd, dw.dot_side(t, lay), lip_gap_mm=lift)
        est = w.skin(dots)
        errs[lift] = np.linalg.norm(est[seam_lo] - truth[seam_lo], axis=1).mean()
    assert errs[dw.LIP_GAP_MM] < 0.6 * errs[0.0]
    assert errs[dw.LIP_GAP_MM] < 2.5


def test_warp_of_the_neutral_dots_is_the_neutral_face(built):
    from app.model.viseme_space.training import person_dot_layout

    lib = built[0]
    t = lib.template
    p = lib.references[1]
    lay = person_dot_layout(lib, p.id)
    nd = lay.positions(p.shape, t.triangles())
    w = dw.make_dot_warp(t, p.shape, nd, dw.dot_side(t, lay))
    assert np.abs(w.deformation(nd)).max() < 1e-8
    assert np.abs(w.matrix[w.anchors]).max() < 1e-8        # anchors are held fixed
    with pytest.raises(UserError, match="do not match the dot layout"):
        w.deformation(nd[:-3])
    bad = nd.copy()
    bad[4] = np.nan
    with pytest.raises(UserError, match="without a position"):
        w.deformation(bad[None])


def test_warp_errors_against_ground_truth_are_small_on_the_face(built):
    s = built[4].summary()
    assert s["frames"] > 50
    assert s["face_mean_mm"] < 0.6 and s["face_p95_mm"] < 3.0
    assert s["lips_mean_mm"] < 2.5


def test_head_motion_is_removed_from_rigidly_moved_dots():
    rng = np.random.default_rng(3)
    ref = rng.normal(0, 40, (60, 3))
    a = 0.2
    r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    moved = np.stack([ref @ r.T + [5.0, -3.0, 12.0], ref + [0.0, 1.0, 0.0]])
    moved[0, :5] += 4.0                     # a few dots that really moved (the mouth)
    aligned, mats = dw.remove_head_motion(moved, ref)
    assert np.abs(aligned[0, 5:] - ref[5:]).max() < 1e-3
    assert np.abs(aligned[1] - ref).max() < 1e-9
    assert np.allclose(mats[0, :3, :3] @ r, np.eye(3), atol=1e-4)


# -------------------------------------------------------------------------------------- ICA
def test_space_encodes_and_decodes(built):
    _, data, space, _, _ = built
    assert space.components.shape == (16, space.n_vertices, 3)
    assert space.mean.shape == (space.n_vertices, 3) and len(space.names) == 16
    assert len(set(space.names)) == 16
    c = np.random.default_rng(0).normal(size=(5, 16))
    assert np.allclose(space.encode(space.decode(c)), c, atol=1e-8)
    # coordinates of the training frames (per-person centred) have unit variance
    x = np.concatenate([d.deformations - d.deformations.mean(0) for d in data])
    coords = space.encode(x.astype(np.float64) + space.mean)
    assert np.allclose(coords.std(axis=0), 1.0, atol=0.02)
    assert np.allclose(np.corrcoef(coords.T), np.eye(16), atol=0.05)
    assert 0.9 < space.info["variance_explained"] <= 1.0
    assert np.all(np.diff(np.sum(space.components.reshape(16, -1) ** 2, axis=1)) <= 1e-9)


def test_two_builds_agree_and_signs_point_away_from_rest(built):
    lib, data, space, _, _ = built
    again, _ = fit_viseme_space(data, lib.template, missing="skip", seed=1)
    assert np.allclose(again.components, space.components, atol=1e-6)
    assert again.names == space.names
    rest = space.encode(np.zeros_like(space.mean))
    big = np.abs(rest) >= 0.1
    assert np.all(rest[big] < 0)


def test_face_regions_partition_the_face(template):
    regions = face_regions(template)
    assert list(regions) == list(REGIONS)
    all_idx = np.concatenate(list(regions.values()))
    assert len(all_idx) == len(set(all_idx.tolist())) == len(template.regions["face"])
    assert all(len(v) > 5 for v in regions.values())
    # a pure jaw drop is named as one
    mode = np.zeros_like(template.vertices)
    w = template.jaw.weights
    mode[:, 1] = -3.0 * w
    assert mode_name(mode, regions, template.vertices, template) == "jaw opening"
    corners = np.zeros_like(template.vertices)
    for fp, sx in (("8.3", 1), ("8.4", -1)):
        near = np.linalg.norm(template.vertices - template.vertices[template.feature_points[fp]],
                              axis=1) < 8
        corners[near, 0] = -2.0 * sx
    assert mode_name(corners, regions, template.vertices, template).startswith("lip rounding")


# ---------------------------------------------------------------------------------- visemes
def test_viseme_frames_are_the_middle_of_each_run():
    labels = ["a"] * 9 + ["b"] * 2 + ["a"] * 3 + ["c"]
    takes = np.array([0] * 12 + [1] * 3)
    sel = viseme_frames(labels, takes)
    assert sel["a"].tolist() == [2, 3, 4, 5, 6, 11, 12, 13]   # 9-run: 2..6; takes split 11|12,13
    assert sel["b"].tolist() == [9, 10]
    assert sel["c"].tolist() == [14]


def test_too_few_frames_of_a_viseme_is_named(built):
    _, data, _, _, _ = built
    coords = np.zeros((data[0].n_frames, 16))
    with pytest.raises(UserError, match=r"ref00.*labiodental_rounded \(0\)"):
        viseme_points(coords, data[0].visemes, data[0].takes, person="ref00")


def test_viseme_covariances_are_regularised(built):
    vis = built[3]
    for pts in vis.persons.values():
        for p in pts.values():
            assert np.all(np.linalg.eigvalsh(p.cov) > 1e-4)
            assert p.n_samples >= 1
    assert "neutral" in vis.viseme_names()


def test_personalise_weights_and_copy(built):
    vis = built[3]
    ids = vis.person_ids
    one = vis.personalise({ids[1]: 1.0})
    copy = vis.copy_from(ids[1])
    for v, p in one.items():
        assert np.allclose(p.mean, copy[v].mean) and np.allclose(p.cov, copy[v].cov)
    w = {ids[0]: 1.6, ids[1]: -0.9, ids[2]: 0.3}
    mixed = vis.personalise(w)
    v = vis.viseme_names()[0]
    expect = sum(wi * vis.persons[k][v].mean for k, wi in w.items())
    assert np.allclose(mixed[v].mean, expect)
    assert np.all(np.linalg.eigvalsh(mixed[v].cov) > 0)        # negative weight, still SPD
    with pytest.raises(UserError, match="nobody"):
        vis.personalise({"nobody": 1.0})
    with pytest.raises(UserError, match="nobody"):
        vis.copy_from("nobody")


def test_face_space_weights_of_a_reference_person_pick_that_person(built):
    lib, data, _, _, _ = built
    neutrals = np.stack([d.neutral for d in data])
    ids = [d.person_id for d in data]
    w = face_space_weights(neutrals, ids, neutrals[2], vertices=lib.template.regions["face"])
    assert w[ids[2]] == pytest.approx(1.0, abs=1e-6)
    assert sum(w.values()) == pytest.approx(1.0)


def test_viseme_point_radius():
    p = VisemePoint(np.zeros(16), np.diag(np.r_[4.0, np.ones(15)]), 3)
    assert p.radius(np.eye(16)[0]) == pytest.approx(2.0)
    assert p.radius(np.eye(16)[1]) == pytest.approx(1.0)
    assert VisemeSet({}).viseme_names() == []


def test_bad_training_data_is_named(built):
    lib, data, _, _, _ = built
    from app.model.viseme_space.training import PersonFrames

    d = data[0]
    broken = PersonFrames("refXX", None, d.deformations, d.visemes, d.takes)
    with pytest.raises(UserError, match="refXX has no neutral"):
        fit_viseme_space([broken, data[1]], lib.template, missing="skip")
    with pytest.raises(UserError, match="at least 2 reference persons"):
        fit_viseme_space(data[:1], lib.template)
    from app.model.viseme_space.training import resolve_persons

    with pytest.raises(UserError, match="no person 'nobody'"):
        resolve_persons(lib, ["ref00", "nobody"])
    with pytest.raises(UserError, match="at least 2"):
        resolve_persons(lib, ["ref00"])


def test_cancel_stops_the_build_and_returns_nothing(built):
    from app.errors import Cancelled
    from app.model.viseme_space.space import build_viseme_space

    lib = built[0]
    seen = []

    def progress(fraction, message=""):
        seen.append(fraction)
        if fraction > 0.5:
            raise Cancelled()

    with pytest.raises(Cancelled):
        build_viseme_space(lib, progress=progress, missing="skip")
    assert seen and max(seen) > 0.5


def test_cached_frames_make_a_leave_one_out_build_cheap(built):
    import time

    from app.model.viseme_space.space import build_viseme_space

    lib = built[0]
    a, _ = build_viseme_space(lib, missing="skip", cache_frames=True)
    t0 = time.perf_counter()
    b, vb = build_viseme_space(lib, persons=["ref00", "ref01", "ref02"], missing="skip",
                               cache_frames=True)
    assert time.perf_counter() - t0 < a.info["build_seconds"]
    assert vb.person_ids == ["ref00", "ref01", "ref02"]
    assert b.info["persons"] == ["ref00", "ref01", "ref02"]
