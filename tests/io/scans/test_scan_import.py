"""Scan import: meshes in any unit and up axis, resampled to the cylindrical form."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.scans.load import coverage_report, guess_frame, load_any_scan
from app.io.scans.meshes import MeshData, read_mesh, write_ply

#: y up -> z up (the face then looks along -y)
_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])


@pytest.fixture(scope="module")
def ict_mesh():
    from app.datasets import dataset

    d = dataset("ict-facekit")
    if d is None:
        pytest.skip("third-party data 'ict-facekit' not found")
    return read_mesh(d / "identity000.obj")


def test_ict_obj_is_centimetres_y_up(ict_mesh):
    assert len(ict_mesh.vertices) == 26719 and ict_mesh.faces.shape[1] == 4
    g = guess_frame(ict_mesh)
    assert (g.unit, g.up, g.forward) == ("cm", "+y", "+z")
    assert g.unit_confidence > 0.9
    assert 200 < g.size_mm[0] < 260          # width with the neck and shoulders cut


def test_ict_in_metres_z_up_as_ply(ict_mesh, tmp_path):
    path = write_ply(tmp_path / "head.ply", ict_mesh.vertices @ _Z_UP.T / 100.0, ict_mesh.faces)
    scan, g = load_any_scan(path)
    assert (g.unit, g.up, g.forward) == ("m", "+z", "-y")
    assert scan.coverage() > 0.8
    # the resampled head is in millimetres, y up: its nose tip (ICT landmark 30) at ~ (0, 4, 131)
    rep = coverage_report(scan)
    assert rep["front_coverage"] > 0.9
    # a user's fix overrides the guess
    _scan2, g2 = load_any_scan(path, unit="m", up="+z", forward="-y")
    assert g2.axes_confidence == 1.0


def test_mediapipe_face_is_unitless_and_upright():
    from app.datasets import dataset

    d = dataset("mediapipe-canonical-face")
    if d is None:
        pytest.skip("third-party data 'mediapipe-canonical-face' not found")
    m = read_mesh(d / "canonical_face_model.obj")
    assert len(m.vertices) == 468
    g = guess_frame(m)
    assert (g.up, g.forward) == ("+y", "+z")
    assert 120 < g.size_mm[1] < 220          # a face, in plausible millimetres


def test_character_obj_and_glb_round_trip(tmp_path):
    """A library face exported as textured OBJ (mm) and GLB (metres) comes back upright."""
    from app.export.character import write_glb, write_obj
    from app.io.library_io import build_default_library

    lib = build_default_library(small=True)
    tm = lib.person_template(lib.references[0].id)
    obj = write_obj(tm, tmp_path / "face.obj")[0]
    glb = write_glb(tm, tmp_path / "face.glb")
    mo, mg = read_mesh(obj), read_mesh(glb)
    assert mo.texture is not None and mg.texture is not None
    assert mo.textured is not None and mo.textured.any() and not mo.textured.all()
    assert np.allclose(mg.vertices[: tm.n_vertices] * 1000.0, tm.vertices, atol=1e-2)
    for path, unit in ((obj, "mm"), (glb, "m")):
        scan, g = load_any_scan(path)
        assert (g.unit, g.up, g.forward) == (unit, "+y", "+z")
        assert scan.coverage() > 0.9
        # the eyeball part keeps its own colour (the pupil is dark) beside the textured skin
        assert scan.texture.reshape(-1, 3).min(axis=0).max() < 40


def test_ply_vertex_colours(tmp_path):
    v = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]], float)
    f = np.array([[0, 1, 2, 2], [0, 2, 3, 3], [0, 1, 3, 3], [1, 2, 3, 3]])
    c = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]], np.uint8)
    m = read_mesh(write_ply(tmp_path / "t.ply", v, f, c))
    assert np.allclose(m.vertices, v) and (m.vertex_colors == c).all()
    assert (m.faces[:, 3] == m.faces[:, 2]).all()


def test_bad_mesh_files_are_named(tmp_path):
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(InputFileError, match="empty"):
        read_mesh(empty)
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(InputFileError, match="out of range"):
        read_mesh(bad)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputFileError, match="NaN"):
        read_mesh(nan)
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"not a ply")
    with pytest.raises(InputFileError, match="not a PLY"):
        read_mesh(junk)
    with pytest.raises(InputFileError, match="not a scan"):
        load_any_scan(tmp_path / "x.stl")
    # a mesh that is not a head (a flat square): no face to fit
    sq = MeshData(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
                  np.array([[0, 1, 2, 3]]))
    g = guess_frame(sq)
    assert g.axes_confidence < 0.5


def test_a_chosen_unit_and_axes_are_described_as_chosen(tmp_path):
    """Issue 25, item 17: after the one-click fix, the description gives the size in the chosen
    unit and axes and no longer says the orientation (or unit) is a guess."""
    from app.export.character import write_obj
    from app.io.library_io import build_default_library

    lib = build_default_library(small=True)
    tm = lib.person_template(lib.references[0].id)
    obj = write_obj(tm, tmp_path / "face.obj")[0]
    _scan, g = load_any_scan(obj)
    assert g.unit == "mm"
    # pretend the guess was wrong: the file is "in cm", the face "looks along +x"
    _scan, fixed = load_any_scan(obj, unit="cm", up="+y", forward="+z")
    text = fixed.describe()
    assert "as chosen" in text and "% sure" not in text
    assert fixed.size_mm[1] == pytest.approx(10 * g.size_mm[1], rel=1e-6)   # in the chosen unit
    assert not any("guess" in n or "fits no usual unit" in n for n in fixed.notes)
