"""The generic head template: topology, feature points, regions, parts and the jaw."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from scipy.spatial import cKDTree

from app.model.head.generate import P, build_generic_head, radius
from app.model.head.template import (
    REQUIRED_REGIONS,
    JawModel,
    TemplateInvalid,
    quads_to_triangles,
    similarity_align,
)


@pytest.fixture(scope="module")
def head():
    return build_generic_head(texture_size=128)


def _edges(faces):
    out = []
    for f in faces:
        ring = [f[0], f[1], f[2]] if f[2] == f[3] else list(f)
        out += [(ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring))]
    return out


def test_size_and_validity(head):
    head.validate()
    # about the paper's 2268: the nose's columns 3.5 mm apart (for its wings and nostrils) and the
    # base closing the neck add a fifth
    assert abs(head.n_vertices - 2268) / 2268 < 0.25
    assert head.faces.shape[1] == 4 and head.faces.dtype == np.int64
    assert head.units == "mm" and "z: forward" in head.axes
    # every vertex is used by a face except the eyeball-surface points inside the eye openings
    unused = np.setdiff1d(np.arange(head.n_vertices), np.unique(head.faces))
    assert set(unused) <= set(head.regions["eye_surface"].tolist())


def test_surface_is_oriented_manifold_with_three_holes(head):
    directed = _edges(head.faces)
    assert max(Counter(directed).values()) == 1, "a directed edge repeats: orientation flips"
    undirected = Counter(tuple(sorted(e)) for e in directed)
    assert max(undirected.values()) <= 2
    boundary = [e for e in directed if undirected[tuple(sorted(e))] == 1]
    # walk the boundary loops: the UV seam and the two eye openings (mouth and neck are closed)
    nxt = {a: b for a, b in boundary}
    seen, loops = set(), []
    for a in nxt:
        if a in seen:
            continue
        loop, v = [], a
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(loop)
    # one loop runs up and down the duplicated back (UV seam) column, from the centre of the
    # base that closes the neck to the crown;
    # the other two are the eye openings
    assert len(loops) == 3
    loops.sort(key=len)
    seam = set(head.regions["back_seam_left"].tolist()) | set(head.regions["back_seam_right"].tolist())
    assert seam - {head.feature_points["11.4"]} <= set(loops[2])
    assert head.vertices[loops[2], 1].min() < -140
    for lp in loops[:2]:
        assert abs(np.mean(head.vertices[lp, 1]) - P.y_pupil) < 5
    # the seam columns coincide, so the surface is closed there geometrically
    np.testing.assert_allclose(head.vertices[head.regions["back_seam_left"]],
                               head.vertices[head.regions["back_seam_right"]])


def test_outward_orientation(head):
    tri = head.triangles()
    v = head.vertices
    n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    c = v[tri].mean(axis=1)
    outer = ~np.isin(tri, head.regions["inner_mouth"]).any(axis=1)
    radial = c[outer] * np.array([1.0, 0.0, 1.0])
    assert np.mean(np.sum(n[outer] * radial, axis=1) > 0) > 0.9


def test_mirror_symmetric(head):
    v = head.vertices
    d, _ = cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))
    assert d.max() < 1e-6
    for a, b in (("3.5", "3.6"), ("8.3", "8.4"), ("4.1", "4.2"), ("10.1", "10.2")):
        pa, pb = v[head.feature_points[a]], v[head.feature_points[b]]
        assert pa[0] > 0 > pb[0], f"{a} must be on the person's left (+x)"
        np.testing.assert_allclose(pa * [-1, 1, 1], pb, atol=1e-6)


def test_feature_point_groups(head):
    fp = head.feature_points
    need = ["2.1", "2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9", "2.10", "2.13", "2.14",
            "3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "3.7", "3.8", "3.11", "3.12",
            "4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "5.1", "5.2", "5.3", "5.4",
            "8.1", "8.2", "8.3", "8.4", "9.3", "9.15", "10.1", "10.2", "10.5", "10.6", "11.4"]
    assert set(need) <= set(fp)
    assert len(set(fp.values())) == len(fp), "two FPs share a vertex"
    v = head.vertices
    y = {k: v[i, 1] for k, i in fp.items()}
    # vertical order of the midline features
    assert y["11.4"] > y["11.1"] > y["4.3"] > y["3.5"] > y["9.3"] > y["9.15"] > y["8.1"] \
        > y["2.2"] > y["2.3"] > y["8.2"] > y["2.10"] > y["2.1"]
    # the nose tip is the front-most skin point
    assert fp["9.3"] == int(np.argmax(v[:, 2]))
    # the pupils sit on the eyeballs, in the eye openings
    assert {fp["3.5"], fp["3.6"]} <= set(head.regions["eye_surface"].tolist())


def test_proportions_follow_anthropometric_norms(head):
    v, fp = head.vertices, head.feature_points
    dist = lambda a, b: float(np.linalg.norm(v[fp[a]] - v[fp[b]]))  # noqa: E731
    assert 30 <= dist("3.11", "3.12") <= 38        # intercanthal width (en-en)
    assert 84 <= dist("3.7", "3.8") <= 96          # biocular width (ex-ex)
    assert 44 <= dist("8.3", "8.4") <= 60          # mouth width (ch-ch)
    assert 100 <= v[fp["3.5"], 1] - v[fp["2.1"], 1] + 4 <= 125   # about nasion-menton
    width = v[:, 0].max() - v[:, 0].min()
    assert 140 <= width <= 185                     # head width incl. ears
    assert 20 <= v[fp["9.3"], 2] - v[fp["3.11"], 2] <= 45   # nose protrudes


def test_regions(head):
    r = head.regions
    for name in REQUIRED_REGIONS:
        assert name in r and r[name].size > 0, name
    cav = set(r["cavities"].tolist())
    for part in ("nostrils", "inner_mouth", "eye_corners"):
        assert set(r[part].tolist()) <= cav
    assert set(r["upper_lip"].tolist()).isdisjoint(r["lower_lip"].tolist())
    assert set(r["inner_lip_upper"].tolist()) <= set(r["upper_lip"].tolist())
    assert head.feature_points["2.2"] in r["inner_lip_upper"]
    assert head.feature_points["2.3"] in r["inner_lip_lower"]
    # the seam: upper and lower inner lip contours touch at rest
    gap = head.vertices[r["inner_lip_upper"]] - head.vertices[r["inner_lip_lower"]]
    assert np.abs(gap).max() < 1.0


def test_uv_and_texture(head):
    assert head.uv.shape == (head.n_vertices, 2)
    assert head.uv.min() >= 0 and head.uv.max() <= 1
    assert head.texture.shape == (128, 128, 3) and head.texture.dtype == np.uint8
    lips = head.uv[head.regions["outer_lip_upper"]].mean(axis=0)
    h, w = head.texture.shape[:2]
    px = head.texture[int((1 - lips[1]) * h) - 1, int(lips[0] * w)]
    assert px[0] > px[1] + 30, "lip colour should be red"


def test_eyeballs_stay_behind_the_lids(head):
    skin = np.delete(head.vertices, head.regions["eye_surface"], axis=0)
    for side in ("l", "r"):
        eb = head.parts[f"eyeball_{side}"].vertices
        c = eb.mean(axis=0)
        for part in ("eyeball", "iris", "pupil", "eye_socket"):
            r = np.linalg.norm(head.parts[f"{part}_{side}"].vertices - c, axis=1).max()
            assert np.linalg.norm(skin - c, axis=1).min() >= r - 0.05, part


def test_teeth_and_tongue_inside_the_head(head):
    for name in ("upper_teeth", "lower_teeth", "tongue", "upper_gums", "lower_gums"):
        p = head.parts[name].vertices
        th = np.arctan2(p[:, 0], p[:, 2])
        r_skin = radius(th, p[:, 1])
        assert np.all(np.hypot(p[:, 0], p[:, 2]) < r_skin - 2.0), name


def test_jaw_parts_and_weights(head):
    follows = {n: p.follows for n, p in head.parts.items()}
    assert follows["lower_teeth"] == follows["lower_gums"] == follows["tongue"] == "jaw"
    assert follows["upper_teeth"] == follows["eyeball_l"] == "skull"
    w = head.jaw.weights
    fp = head.feature_points
    assert w[fp["2.3"]] == pytest.approx(1.0) and w[fp["2.10"]] > 0.9
    assert w[fp["2.2"]] == 0.0 and w[fp["9.3"]] == 0.0 and w[fp["11.4"]] == 0.0
    # smooth: the weight changes by less than 0.1 per mm along 99 % of the mesh edges (the
    # lip rows crowd together at the mouth corners, where it changes faster)
    e = np.array(_edges(head.faces))
    length = np.linalg.norm(head.vertices[e[:, 0]] - head.vertices[e[:, 1]], axis=1)
    assert np.percentile(np.abs(w[e[:, 0]] - w[e[:, 1]]) / length, 99) < 0.1


def test_jaw_transform_is_rigid_with_glide(head):
    j = head.jaw
    m = j.transform(0.35)
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(j.transform(0.0), np.eye(4), atol=1e-12)
    chin = head.vertices[head.feature_points["2.10"]]
    moved = j.apply(0.35, chin[None])[0]
    assert moved[1] < chin[1] - 15                      # opens downwards
    pure = JawModel(j.pivot_left, j.pivot_right, 0.0, j.weights).apply(0.35, chin[None])[0]
    assert moved[2] - pure[2] == pytest.approx(0.35 * j.glide_per_rad)   # forward glide
    assert abs(j.pivot_left[0] - 50) < 15 and j.pivot_left[0] == -j.pivot_right[0]


@pytest.mark.parametrize("angle", [0.0, 0.1, 0.3, 0.55])
def test_angle_from_chin_inverts_the_jaw(head, angle):
    fp = head.feature_points["2.10"]
    rest = head.vertices[fp]
    now = head.posed(angle)["skin"][fp]
    assert head.jaw.angle_from_chin(rest, now) == pytest.approx(angle, abs=2e-3)


def test_posed_opens_the_mouth(head):
    fp = head.feature_points
    rest = head.posed(0.0)
    open_ = head.posed(0.3)
    gap0 = np.linalg.norm(rest["skin"][fp["2.2"]] - rest["skin"][fp["2.3"]])
    gap1 = np.linalg.norm(open_["skin"][fp["2.2"]] - open_["skin"][fp["2.3"]])
    assert gap0 < 1.0 and gap1 > 15.0
    np.testing.assert_allclose(open_["skin"][fp["9.3"]], rest["skin"][fp["9.3"]])
    np.testing.assert_allclose(open_["upper_teeth"], rest["upper_teeth"])
    lt0, lt1 = rest["lower_teeth"], open_["lower_teeth"]
    d0 = np.linalg.norm(lt0[:, None] - lt0[None, ::7], axis=-1)
    d1 = np.linalg.norm(lt1[:, None] - lt1[None, ::7], axis=-1)
    np.testing.assert_allclose(d0, d1, atol=1e-9)      # rigid
    assert np.all(lt1[:, 1].mean() < lt0[:, 1].mean() - 5)
    # a deformed skin is carried through
    bumped = head.vertices + np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(head.posed(0.0, skin=bumped)["skin"], bumped)
    with pytest.raises(ValueError):
        head.posed(0.1, skin=head.vertices[:10])


def test_deterministic():
    a = build_generic_head(texture_size=64)
    b = build_generic_head(texture_size=64)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.texture, b.texture)
    assert a.feature_points == b.feature_points


def test_quads_to_triangles_drops_degenerates():
    f = np.array([[0, 1, 2, 3], [3, 2, 4, 4]])
    t = quads_to_triangles(f)
    assert t.tolist() == [[0, 1, 2], [0, 2, 3], [3, 2, 4]]


def test_validate_names_the_field(head):
    import copy

    bad = copy.copy(head)
    bad.feature_points = dict(head.feature_points, **{"9.3": head.n_vertices + 5})
    with pytest.raises(TemplateInvalid) as err:
        bad.validate()
    assert err.value.field == "feature_points.9.3"


def test_similarity_align_recovers_a_similarity():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    b = 2.5 * a @ q + np.array([1.0, -2.0, 3.0])
    al, rms = similarity_align(a, b)
    assert rms < 1e-9
    np.testing.assert_allclose(al, b, atol=1e-9)
