"""Orientation of head and face meshes (issue 26): up and front from the template's shape, with
a confidence that is high on heads and low on shapes that have no front."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.remesh.orient import frame_matrix, orient_head, surface_samples
from tests import scan_variants as sv


@pytest.fixture(scope="module")
def template():
    from app.io.template_io import load_builtin_template

    return load_builtin_template()


@pytest.fixture(scope="module")
def library_head():
    """A reference person of the built-in library (not the template itself), skin samples."""
    from app.io.library_io import build_default_library

    lib = build_default_library(small=True)
    tm = lib.person_template(lib.references[1].id)
    return surface_samples(tm.vertices, tm.faces, 5000)


@pytest.mark.parametrize("frame", ["up+z_front-y", "up-x_front+y", "up-y_front-z_mirror"])
def test_a_library_head_turned_any_way_is_set_upright(template, library_head, frame):
    rot = dict(sv.signed_permutations())[frame]
    o = orient_head(library_head @ rot.T, template)
    assert (o.up, o.forward) == (sv.axis_name(rot[:, 1]), sv.axis_name(rot[:, 2]))
    assert o.confidence > 0.9 and o.tilt_deg < 10.0
    # frame_matrix undoes the turn (up to the mirror image)
    back = frame_matrix(o.up, o.forward) @ rot
    assert np.allclose(np.abs(np.diag(back)), 1.0)


def test_shapes_without_a_face_are_not_sure(template):
    u = np.random.default_rng(3).normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for pts in (u * 100.0, u * [75.0, 110.0, 95.0]):   # a ball; a head-sized egg (no nose)
        assert orient_head(pts, template).confidence < 0.7


def test_real_faces_in_other_axes(template):
    """Face-only real meshes (ICT crop, MediaPipe), turned: up and front found, sure."""
    heads = [h for h in (sv.ict_head(), sv.mediapipe_face()) if h is not None]
    if not heads:
        pytest.skip("third-party data (ict-facekit, mediapipe-canonical-face) not found")
    if heads[0].name.startswith("ICT"):
        heads[0] = sv.crop_face(heads[0])
    perms = dict(sv.signed_permutations())
    for h, frame in zip(heads, ("up-z_front+x", "up+x_front-y"), strict=False):
        rot = perms[frame]
        o = orient_head(surface_samples(h.vertices, h.faces, 5000) @ rot.T, template)
        assert (o.up, o.forward) == (sv.axis_name(rot[:, 1]), sv.axis_name(rot[:, 2])), h.name
        assert o.confidence > 0.9, h.name
