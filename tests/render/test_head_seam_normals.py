"""The viewer's normals are continuous across the built-in head's UV seam (the two copies of the
back column share one normal), so the shading does not break down the back of the head."""

from __future__ import annotations

import numpy as np

from app.io.template_io import load_builtin_template
from app.render.head import VertexNormals


def test_seam_copies_share_one_normal_in_the_viewer():
    t = load_builtin_template()
    r, lft = t.regions["back_seam_right"], t.regions["back_seam_left"]
    skin = t.posed(np.radians(20.0))["skin"]
    split = VertexNormals(t.faces, t.n_vertices)(skin)              # per-vertex, no weld
    assert np.degrees(np.arccos(np.clip(np.sum(split[r] * split[lft], 1), -1, 1))).max() > 5.0
    welded = VertexNormals(t.faces, t.n_vertices, rest=t.vertices)(skin)
    np.testing.assert_allclose(welded[r], welded[lft], atol=1e-12)
    # elsewhere nothing changes
    other = np.setdiff1d(np.arange(t.n_vertices), np.concatenate([r, lft]))
    np.testing.assert_allclose(welded[other], split[other], atol=1e-12)
