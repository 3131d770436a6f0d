"""The built-in head's surface quality: a closed neck, a UV seam without a shading break, a nose
with nostrils, lips whose colour and deformation follow their geometry."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from scipy.spatial import cKDTree

from app.model.headgen import build_generic_head
from app.model.normals import vertex_normals


@pytest.fixture(scope="module")
def head():
    return build_generic_head(texture_size=256)


def _boundary_loops(faces):
    directed = []
    for f in faces:
        ring = [f[0], f[1], f[2]] if f[2] == f[3] else list(f)
        directed += [(ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring))]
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
