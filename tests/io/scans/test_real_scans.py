"""Real heads from other sources (issue 26): the ICT and MediaPipe meshes written as other apps
write them (axes, units, OBJ + MTL texture, PLY colours, GLB base-colour texture), opened
without help. Needs ../shared/data (skips without it); the variants are made in tmp dirs."""

from __future__ import annotations

import numpy as np
import pytest

from app.io.scans.load import frame_matrix, load_any_scan
from app.io.scans.meshes import read_mesh
from app.model.remesh.features import detect_features
from tests import scan_variants as sv

PERMS = dict(sv.signed_permutations())


@pytest.fixture(scope="module")
def face():
    h = sv.ict_head(2)
    if h is None:
        pytest.skip("third-party data 'ict-facekit' not found")
    return sv.crop_face(h)


@pytest.fixture(scope="module")
def template():
    from app.io.template_io import load_builtin_template

    return load_builtin_template()


def _truth_in_scan(head, rot, g):
    m = frame_matrix(g.up, g.forward)
    return {k: m @ (rot @ p) for k, p in head.truth.items()}


@pytest.mark.parametrize("name, frame, unit", [("face.glb", "up+z_front-y", "m"),
                                               ("face.obj", "up-x_front+z", "in"),
                                               ("face.ply", "up+y_front-x", "mm")])
def test_textured_face_in_other_axes_uses_its_colour(face, tmp_path, name, frame, unit):
    rot = PERMS[frame]
    path = sv.write_variant(face, tmp_path / name, rot, unit, colour=True)
    mesh = read_mesh(path)
    if path.suffix == ".ply":
        assert mesh.vertex_colors is not None
    else:
        assert mesh.texture is not None and mesh.uv is not None
    scan, g = load_any_scan(path)
    assert (g.unit, g.up, g.forward) == (unit, sv.axis_name(rot[:, 1]), sv.axis_name(rot[:, 2]))
    assert g.axes_confidence > 0.9
    det = detect_features(scan)
    truth = _truth_in_scan(face, rot, g)
    for k in ("3.5", "3.6", "8.3", "8.4"):
        f = det.features[k]
        assert f.cue == "texture", k
        assert np.linalg.norm(f.position - truth[k]) < 6.0, k
    assert np.linalg.norm(det.features["9.3"].position - truth["9.3"]) < 5.0


def test_bare_head_is_flagged_and_textured_one_is_not(tmp_path, template):
    """Same head, same axes: without colour the pupils come from the shape only and the fit is
    reported poor (worst landmarks first); with the GLB texture it is good."""
    from app.model.remesh.fit import RemeshSession

    head = sv.ict_head(4)
    if head is None:
        pytest.skip("third-party data 'ict-facekit' not found")
    rot = PERMS["up-z_front+y"]
    verdicts = {}
    for name, colour in (("bare.ply", False), ("head.glb", True)):
        scan, g = load_any_scan(sv.write_variant(head, tmp_path / name, rot, "cm", colour))
        assert (g.up, g.forward) == ("-z", "+y")
        res = RemeshSession(template, scan).fit()
        verdicts[name] = res.verdict
        assert res.verdict.face_coverage > 0.8
    bare, tex = verdicts["bare.ply"], verdicts["head.glb"]
    assert not bare.ok and {"3.5", "3.6"} <= set(bare.weak)
    assert bare.worst[0][0] in bare.weak and "POOR FIT" in bare.message()
    assert not {"3.5", "3.6", "8.3", "8.4", "4.3", "4.4"} & set(tex.weak), tex.reasons


def test_holed_and_mediapipe_meshes(tmp_path, template):
    from app.model.remesh.fit import RemeshSession

    mp = sv.mediapipe_face()
    head = sv.ict_head()
    if mp is None or head is None:
        pytest.skip("third-party data (ict-facekit, mediapipe-canonical-face) not found")
    holed = sv.punch_holes(head, n=5, radius_mm=10.0, seed=2)
    assert len(holed.faces) < len(head.faces)
    scan, g = load_any_scan(sv.write_variant(holed, tmp_path / "holes.glb", PERMS[
        "up+x_front+z"], "cm"))
    assert (g.up, g.forward) == ("+x", "+z") and g.axes_confidence > 0.9
    rot = PERMS["up-y_front-z"]
    scan, g = load_any_scan(sv.write_variant(mp, tmp_path / "mp.ply", rot, "cm", False))
    assert (g.up, g.forward) == ("-y", "-z") and g.axes_confidence > 0.9
    # a face mask misses the back of the head: the verdict judges the face, not the head
    res = RemeshSession(template, scan).fit()
    assert res.verdict.skin_coverage < 0.6
    assert res.verdict.face_coverage > res.verdict.skin_coverage


def test_glb_node_transform_is_applied(tmp_path):
    """A GLB whose root node turns a Z-up mesh to Y-up and scales it (as Z-up apps export):
    the vertices come out as a viewer shows them."""
    import pygltflib as gl

    from app.export.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
    tris = np.array([0, 1, 2, 0, 2, 3, 0, 3, 1], dtype=np.uint32)
    b = GlbBuilder()
    attrs = gl.Attributes(POSITION=b.accessor(v, gl.VEC3, target=ARRAY_BUFFER, minmax=True))
    b.add("meshes", gl.Mesh(primitives=[gl.Primitive(
        attributes=attrs, indices=b.accessor(tris, gl.SCALAR, target=ELEMENT_ARRAY_BUFFER))]))
    s = np.sqrt(0.5)                       # -90 degrees about x: z up -> y up
    b.add("nodes", gl.Node(mesh=0, rotation=[-s, 0.0, 0.0, s], scale=[2.0, 2.0, 2.0],
                           translation=[0.0, 0.0, 5.0]))
    b.add("scenes", gl.Scene(nodes=[0]))
    b.gltf.scene = 0
    path = tmp_path / "zup.glb"
    path.write_bytes(b.to_bytes())
    m = read_mesh(path)
    rot = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)
    assert np.allclose(m.vertices, 2.0 * v @ rot.T + [0, 0, 5], atol=1e-5)


def test_a_large_head_in_inches_is_not_read_as_centimetres():
    """ICT identity 100 is 352 mm tall with its neck: 13.9 inches, which by size alone reads
    as 139 mm in centimetres; the template fit tells the units apart."""
    from app.io.scans.load import guess_frame, guess_unit
    from app.io.scans.meshes import MeshData

    h = sv.ict_head(100)
    if h is None:
        pytest.skip("third-party data 'ict-facekit' not found")
    rot = PERMS["up+z_front-y"]
    v = h.vertices @ rot.T / 25.4
    assert guess_unit(v)[0] == "cm"                # the size rule alone is fooled
    g = guess_frame(MeshData(v, h.faces))
    assert (g.unit, g.up, g.forward) == ("in", "+z", "-y") and g.axes_confidence > 0.9
