"""The built-in head's surface quality: a closed neck, a UV seam without a shading break, a nose
with nostrils, lips whose colour and deformation follow their geometry."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from scipy.spatial import cKDTree

from app.model.common.normals import vertex_normals
from app.model.head.generate import build_generic_head
from tests.model.head.test_template import _edges


@pytest.fixture(scope="module")
def head():
    return build_generic_head(texture_size=256)


def _boundary_loops(faces):
    directed = _edges(faces)
    undirected = Counter(tuple(sorted(e)) for e in directed)
    nxt = {a: b for a, b in directed if undirected[tuple(sorted((a, b)))] == 1}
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
    return loops


def _texture_at(t, uv):
    h, w = t.texture.shape[:2]
    rows = np.clip(((1.0 - uv[:, 1]) * h).astype(int), 0, h - 1)
    cols = np.clip((uv[:, 0] * w).astype(int), 0, w - 1)
    return t.texture[rows, cols].astype(float)


# ----------------------------------------------------------------------------- neck and seam
def test_neck_is_closed_by_a_skin_coloured_base(head):
    """Seen from below the head is closed: the only open edges are the two eye openings and the
    UV seam at the back (whose two sides coincide); the base faces down, skin-coloured."""
    seam = set(head.regions["back_seam_left"].tolist()) | set(head.regions["back_seam_right"].tolist())
    loops = sorted(_boundary_loops(head.faces), key=len)
    assert len(loops) == 3
    v = head.vertices
    for lp in loops[:2]:                                   # the eye openings
        assert v[lp, 1].min() > 15.0
    ends = {head.feature_points["11.4"]}                   # the crown; and the base's centre
    base = head.regions["neck_base"]
    ends.add(int(base[-1]))
    assert set(loops[2]) - ends <= seam
    # the base: every face of it faces down, and it is painted skin, not hair
    in_base = np.isin(head.faces, base).all(axis=1) | (
        np.isin(head.faces, base).any(axis=1) & (v[head.faces].mean(axis=1)[:, 1] < -150.5))
    f = head.faces[in_base]
    n = np.cross(v[f[:, 2]] - v[f[:, 0]], v[f[:, 3]] - v[f[:, 1]])
    n[f[:, 2] == f[:, 3]] = np.cross(v[f[f[:, 2] == f[:, 3], 1]] - v[f[f[:, 2] == f[:, 3], 0]],
                                     v[f[f[:, 2] == f[:, 3], 2]] - v[f[f[:, 2] == f[:, 3], 0]])
    assert len(f) > 100 and np.all(n[:, 1] < 0)
    col = _texture_at(head, head.uv[base])
    neck_col = _texture_at(head, head.uv[head.regions["neck"][:50]])
    assert np.all(col.mean(axis=1) > 150), "the base of the neck shows hair or a dark colour"
    assert np.abs(col.mean(axis=0) - neck_col.mean(axis=0)).max() < 15


def test_coincident_skin_vertices_are_only_the_documented_uv_seam(head):
    pairs = cKDTree(head.vertices).query_pairs(1e-6)
    seam = {tuple(sorted(p)) for p in zip(head.regions["back_seam_right"].tolist(),
                                          head.regions["back_seam_left"].tolist(), strict=True)}
    assert {tuple(sorted(p)) for p in pairs} == seam
    # each pair differs only in u (0 on one side, 1 on the other)
    r, lft = head.regions["back_seam_right"], head.regions["back_seam_left"]
    np.testing.assert_allclose(head.uv[r, 1], head.uv[lft, 1])
    assert np.all(head.uv[r, 0] < 0.01) and np.all(head.uv[lft, 0] > 0.99)


@pytest.mark.parametrize("jaw_deg", [0.0, 30.0])
def test_normals_are_continuous_across_the_uv_seam(head, jaw_deg):
    skin = head.posed(np.radians(jaw_deg))["skin"]
    r, lft = head.regions["back_seam_right"], head.regions["back_seam_left"]
    np.testing.assert_allclose(skin[r], skin[lft], atol=1e-9)
    n = vertex_normals(skin, head.triangles())
    np.testing.assert_allclose(n[r], n[lft], atol=1e-9)
    # and the seam normal is the mean of its two sides: it agrees with the column beside it as
    # well as the other vertices of the same row agree with their neighbours
    nc = int(np.diff(head.regions["midline"][:2])[0])
    grid_r = r[r < head.regions["midline"].max()][2:-2]
    step = np.degrees(np.arccos(np.clip(np.sum(n[grid_r] * n[grid_r + 1], axis=1), -1, 1)))
    ref = np.degrees(np.arccos(np.clip(np.sum(n[grid_r + 1] * n[grid_r + 2], axis=1), -1, 1)))
    assert nc > 10 and np.all(step < ref + 3.0)


# ----------------------------------------------------------------------------- nose
def _lowest_hit(t, x, z):
    """Lowest height (mm) at which the vertical line through (x, ., z) meets the skin under the
    nose (between y -30 and 0); the underside seen from below."""
    p = t.vertices[t.triangles()]
    a, b, c = p[:, 0][:, [0, 2]], p[:, 1][:, [0, 2]], p[:, 2][:, [0, 2]]
    d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
    ok = np.abs(d) > 1e-12
    d = np.where(ok, d, 1.0)
    l1 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (z - c[:, 1])) / d
    l2 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (z - c[:, 1])) / d
    l3 = 1.0 - l1 - l2
    y = l1 * p[:, 0, 1] + l2 * p[:, 1, 1] + l3 * p[:, 2, 1]
    hit = ok & (l1 >= 0) & (l2 >= 0) & (l3 >= 0) & (y > -30) & (y < 0)
    return float(y[hit].min())


def test_nostrils_are_cavities_in_the_underside_of_the_nose(head):
    nos = head.regions["nostrils"]
    v = head.vertices
    assert set(nos.tolist()) <= set(head.regions["cavities"].tolist())
    for side in (1.0, -1.0):
        mine = nos[np.sign(v[nos, 0]) == side]
        assert len(mine) >= 4
        xc, zc = float(np.mean(v[mine, 0])), float(np.mean(v[mine, 2]))
        centre = _lowest_hit(head, xc, zc)
        # seen from below, the opening reaches up into the nose: higher than the columella
        # beside it and the wing outside it by a few millimetres
        inner = _lowest_hit(head, xc - side * 3.5, zc)
        outer = _lowest_hit(head, xc + side * 3.5, zc)
        assert centre - max(inner, outer) > 2.0, (centre, inner, outer)
        # and it is painted darker than the skin around it
        col = _texture_at(head, head.uv[mine]).mean(axis=1)
        around = _texture_at(head, head.uv[head.regions["face"]]).mean(axis=1)
        assert col.min() < np.median(around) - 40


def test_nose_wings_end_in_a_groove_not_a_wedge(head):
    """Seen from above the nose is not a wedge: on the rows through the wings the front
    surface falls steeply at the wing's outer edge (the alar-facial groove)."""
    v = head.vertices
    steep = []
    for yy in (-12.0, -10.0, -8.0):
        row = np.where((np.abs(v[:, 1] - yy) < 1.6) & (v[:, 2] > 80) & (v[:, 0] >= 9.0)
                       & (v[:, 0] <= 21.0))[0]
        row = row[np.argsort(v[row, 0])]
        slope = -np.diff(v[row, 2]) / np.maximum(np.diff(v[row, 0]), 1e-6)
        steep.append(slope.max())
    assert max(steep) > 2.5, steep


# ----------------------------------------------------------------------------- lips and jaw
def _lip_outline(t):
    v, r, fp = t.vertices, t.regions, t.feature_points
    top, bot = v[r["outer_lip_upper"]], v[r["outer_lip_lower"]]
    return top, bot, abs(v[fp["2.4"], 0])


def _outside_lip_texels(t, size):
    """Texels of the mouth area (|x| < 30, y -56..-26 mm, front) whose rest 3D position lies
    more than 1 mm outside the red lip's outline (above the upper or below the lower border, or
    past the mouth corners), and the texels of the inside of the mouth (excluded)."""
    from app.model.studio.population import texel_positions

    h, w = size
    p = texel_positions(t, (h, w)).reshape(-1, 3)
    vv = np.repeat(1.0 - (np.arange(h) + 0.5) / h, w)
    gap = (vv > t.uv[t.regions["inner_lip_lower"], 1].max() - 1e-3) & \
        (vv < t.uv[t.regions["inner_lip_upper"], 1].min() + 1e-3)
    top, bot, xc = _lip_outline(t)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    area = (np.abs(x) < 30) & (y > -56) & (y < -26) & (z > 60) & ~gap
    outside = (y > np.interp(x, top[:, 0], top[:, 1]) + 1.0) | \
        (y < np.interp(x, bot[:, 0], bot[:, 1]) - 1.0) | (np.abs(x) > xc + 1.0)
    return area & outside


def test_lip_colour_stays_inside_the_vermilion(head):
    out = _outside_lip_texels(head, head.texture.shape[:2])
    tex = head.texture.reshape(-1, 3).astype(float)
    red = tex[:, 0] - tex[:, 1]
    assert out.sum() > 300
    excess = red[out] - np.median(red[out])
    assert excess.max() < 10, f"{np.sum(excess > 10)} texels of lip colour outside the lips"


def test_library_faces_tint_only_the_lips():
    """A reference person's skin around the mouth is not tinted like the lips (the tint smeared
    towards the chin when the lower lip moved)."""
    from app.io.library_io import build_default_library

    lib = build_default_library(small=True)
    t = lib.template
    p = lib.persons[0]
    out = _outside_lip_texels(t, p.texture.shape[:2])
    tex = p.texture.reshape(-1, 3).astype(float)
    ratio = tex[:, 1] / np.maximum(tex[:, 0], 1.0)          # green / red: lower is redder
    from app.model.studio.population import texel_positions
    pos = texel_positions(t, p.texture.shape[:2]).reshape(-1, 3)
    ref = (np.abs(pos[:, 0]) < 30) & (pos[:, 1] > -75) & (pos[:, 1] < -62) & (pos[:, 2] > 60)
    assert ref.sum() > 20 and out.sum() > 40
    assert np.median(ratio[ref]) - np.percentile(ratio[out], 5) < 0.04


def _tri_strain(rest, now, tris):
    """(k, 2) smallest and largest stretch of each triangle from rest to now."""
    out = np.empty((len(tris), 2))
    for i, (a, b, c) in enumerate(tris):
        e1, e2 = rest[b] - rest[a], rest[c] - rest[a]
        n = np.cross(e1, e2)
        u = e1 / np.linalg.norm(e1)
        wv = np.cross(n / np.linalg.norm(n), u)
        dm = np.array([[e1 @ u, e2 @ u], [e1 @ wv, e2 @ wv]])
        ds = np.column_stack([now[b] - now[a], now[c] - now[a]])
        s = np.linalg.svd(ds @ np.linalg.inv(dm), compute_uv=False)
        out[i] = s.min(), s.max()
    return out


def _dihedral(v, tris, sel):
    fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
    owner: dict[tuple, list] = {}
    for i in sel:
        a, b, c = tris[i]
        for e in ((a, b), (b, c), (c, a)):
            owner.setdefault(tuple(sorted(e)), []).append(i)
    pairs = np.array([f for f in owner.values() if len(f) == 2])
    return np.degrees(np.arccos(np.clip(np.sum(fn[pairs[:, 0]] * fn[pairs[:, 1]], 1), -1, 1)))


@pytest.mark.parametrize("jaw_deg", [18.0, 30.0])
def test_jaw_opening_keeps_the_lips_and_chin_smooth(head, jaw_deg):
    """Opening the jaw: the upper lip does not crease (its edge was jagged at 18 degrees), the
    mouth corners stretch without tearing or collapsing, and no kink folds under the chin."""
    tris = head.triangles()
    rest, fp, r = head.vertices, head.feature_points, head.regions
    now = head.posed(np.radians(jaw_deg))["skin"]
    c = rest[tris].mean(axis=1)
    bag = np.isin(tris, r["inner_mouth"]).any(axis=1)
    upper = np.where(~bag & np.isin(tris, r["upper_lip"]).all(axis=1) & (np.abs(c[:, 0]) < 12))[0]
    bend = _dihedral(now, tris, upper) - _dihedral(rest, tris, upper)
    assert np.abs(bend).max() < 2.0
    near = np.minimum(np.linalg.norm(c - rest[fp["8.3"]], axis=1),
                      np.linalg.norm(c - rest[fp["8.4"]], axis=1))
    corner = np.where(~bag & (near < 12.0))[0]
    s = _tri_strain(rest, now, tris[corner])
    assert s[:, 1].max() < (6.5 if jaw_deg < 20 else 9.5)        # was 20.6 and 32.9
    assert (s[:, 0] * s[:, 1]).min() > 0.5                       # no triangle collapses
    chin = np.where((c[:, 1] < -70) & (c[:, 1] > -120) & (np.abs(c[:, 0]) < 40) & (c[:, 2] > 20))[0]
    fold = _dihedral(now, tris, chin) - _dihedral(rest, tris, chin)
    assert fold.max() < (40.0 if jaw_deg < 20 else 60.0)        # was 116 and 158
