"""Hostile head meshes (OBJ, PLY, glTF/GLB), marker files (CSV, C3D, .npz), sequence manifests
and Face Space files: one line naming the file, never a traceback, a hang, a crash or a huge
allocation (cases found by benchmarks/fuzz_readers.py, reduced to minimal inputs)."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.markers import MarkerSet, read_c3d, read_csv, read_marker_npz, write_c3d, write_csv
from app.io.scans.meshes import read_mesh, read_obj_vertices

QUAD_OBJ = "v 0 0 0\nv 100 0 0\nv 100 120 0\nv 0 120 40\nf 1 2 3 4\n"


def _one_line(err: pytest.ExceptionInfo, name: str) -> str:
    text = str(err.value)
    assert "\n" not in text and name in text, text
    return text


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb", ".gltf"])
def test_special_files_in_place_of_a_mesh(tmp_path, suffix):
    fifo = tmp_path / f"pipe{suffix}"
    os.mkfifo(fifo)
    with pytest.raises(InputFileError, match="named pipe") as err:
        read_mesh(fifo)
    _one_line(err, fifo.name)
    link = tmp_path / f"zero{suffix}"
    link.symlink_to("/dev/zero")
    with pytest.raises(InputFileError, match="device"):
        read_mesh(link)


def test_obj_side_files_never_block_and_bad_lines_name_the_line(tmp_path):
    os.mkfifo(tmp_path / "tex.png")
    (tmp_path / "m.mtl").write_text("newmtl skin\nKd nan 0.5 0.5\nmap_Kd tex.png\n")
    p = tmp_path / "m.obj"
    p.write_text("mtllib m.mtl\nusemtl skin\n" + QUAD_OBJ.replace("f 1 2 3 4", "vt 0 0\nf 1 2 3 4"))
    m = read_mesh(p)  # the FIFO texture is skipped with a note, the NaN colour ignored
    assert m.texture is None and any("texture" in n for n in m.notes)
    assert np.all(np.isfinite(m.face_colors))
    bad = tmp_path / "bad.obj"
    bad.write_text(QUAD_OBJ.replace("v 100 0 0", "v 100 0"))
    with pytest.raises(InputFileError, match=r"bad\.obj:2: .*x, y and z"):
        read_mesh(bad)
    huge = tmp_path / "huge.obj"
    huge.write_text(QUAD_OBJ.replace("v 100 0 0", "v 1e300 0 0"))
    with pytest.raises(InputFileError, match="not a head mesh"):
        read_mesh(huge)
    for text, what in (("v nan 0 0\n", "not a finite"), ("v 1 2\n", "fewer than 3"),
                       ("f 1 2 3\n", "no vertices")):
        c = tmp_path / "c.obj"
        c.write_text(text)
        with pytest.raises(InputFileError, match=what) as err:
            read_obj_vertices(c)
        _one_line(err, "c.obj")


def test_ply_counts_are_checked_before_allocating(tmp_path):
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n"
            "property float y\nproperty float z\nelement face 0\n"
            "property list uchar int vertex_indices\nend_header\n")
    p = tmp_path / "big.ply"
    p.write_bytes(head.format(n=2_000_000_000).encode() + bytes(120))
    with pytest.raises(InputFileError, match="declares 2000000000") as err:
        read_mesh(p)
    _one_line(err, "big.ply")
    q = tmp_path / "type.ply"
    q.write_bytes(head.format(n=1).replace("float y", "float128 y").encode() + bytes(12))
    with pytest.raises(InputFileError, match="unknown property type"):
        read_mesh(q)
    a = tmp_path / "cut.ply"
    a.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n1 1 1\n2 2\n")
    with pytest.raises(InputFileError, match="truncated"):
        read_mesh(a)


def _glb(doc: dict, blob: bytes = b"") -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I", len(js)) + b"JSON" + js
    if blob:
        body += struct.pack("<I", len(blob)) + b"BIN\0" + blob
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def _tri_doc(count: int = 3, uri: str | None = None) -> dict:
    buf = {"byteLength": 36} if uri is None else {"byteLength": 36, "uri": uri}
    return {"asset": {"version": "2.0"}, "buffers": [buf],
            "bufferViews": [{"buffer": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": count,
                           "type": "VEC3"}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}


def test_gltf_buffers_stay_beside_the_file_and_accessors_within_their_view(tmp_path):
    tri = np.array([[0, 0, 0], [90, 0, 0], [0, 120, 30]], "<f4").tobytes()
    ok = tmp_path / "ok.glb"
    ok.write_bytes(_glb(_tri_doc(), tri))
    assert read_mesh(ok).vertices.shape == (3, 3)
    for name, doc, what in (
            ("count.glb", _tri_doc(count=10**9), "accessor 0"),
            ("up.glb", _tri_doc(uri="../../etc/passwd"), "not a file beside"),
            ("zero.glb", _tri_doc(uri="/dev/zero"), "not a file beside")):
        p = tmp_path / name
        p.write_bytes(_glb(doc, tri))
        with pytest.raises(InputFileError, match=what) as err:
            read_mesh(p)
        _one_line(err, name)
    deep = tmp_path / "deep.gltf"
    deep.write_text('{"meshes": ' + "[" * 30_000 + "]" * 30_000 + "}")
    with pytest.raises(InputFileError, match="nested"):
        read_mesh(deep)


def test_mesh_import_refuses_what_is_no_head_in_its_unit(tmp_path):
    from app.io.scans.load import load_any_scan

    p = tmp_path / "tower.obj"
    p.write_text(QUAD_OBJ.replace("120", "90000"))
    with pytest.raises(InputFileError, match="not a head") as err:
        load_any_scan(p, unit="mm", up="+y", forward="+z")
    _one_line(err, "tower.obj")


def _markers(T: int = 12, K: int = 3) -> MarkerSet:
    rng = np.random.default_rng(1)
    pts = rng.normal(0, 20, (T, K, 3))
    return MarkerSet([f"m{k}" for k in range(K)], pts, np.ones((T, K), np.uint8), 100.0)


def test_c3d_parser_agrees_with_ezc3d_and_refuses_impossible_headers(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    ms = _markers()
    ms.flags[2, 1] = 3
    ms.flags[4, 0] = 0
    p = write_c3d(ms, tmp_path / "m.c3d")
    got = read_c3d(p)
    ref = ezc3d.c3d(str(p))
    xyz = np.transpose(ref["data"]["points"][:3], (2, 1, 0))
    res = ref["data"]["meta_points"]["residuals"][0].T
    ok = res >= 0
    assert np.allclose(got.points[ok], xyz[ok]) and np.isnan(got.points[~ok]).all()
    assert np.array_equal(got.flags, ms.flags) and got.labels == ms.labels
    assert got.rate == pytest.approx(100.0)
    raw = bytearray(p.read_bytes())
    raw[8:10] = (60000).to_bytes(2, "little")  # last frame: far more than the file holds
    bad = tmp_path / "frames.c3d"
    bad.write_bytes(bytes(raw))
    with pytest.raises(InputFileError, match="beyond the end") as err:
        read_c3d(bad)
    _one_line(err, "frames.c3d")
    ms2 = _markers(K=2)
    ms2.labels = ["lip\nleft", "x"]
    assert read_c3d(write_c3d(ms2, tmp_path / "nl.c3d")).labels[0] == "lip?left"
    short = tmp_path / "short.c3d"
    short.write_bytes(p.read_bytes()[:700])
    with pytest.raises(InputFileError):
        read_c3d(short)


def test_marker_csv_and_npz_are_checked(tmp_path):
    p = write_csv(_markers(), tmp_path / "m.csv")
    lines = p.read_text().splitlines()
    for k, (edit, what) in enumerate(((lambda r: r[:-1] + "7", "flag 7"),
                                      (lambda r: r.replace(r.split(",")[1], "0.0", 1),
                                       "increasing"))):
        rows = list(lines)
        rows[4] = edit(rows[4])
        q = tmp_path / f"bad{k}.csv"
        q.write_text("\n".join(rows) + "\n")
        with pytest.raises(InputFileError, match=what) as err:
            read_csv(q)
        assert ":5:" in _one_line(err, q.name)
    n = tmp_path / "obj.npz"
    np.savez(n, markers=np.array(["a"]), positions_cm=np.array([{"x": 1}], dtype=object))
    with pytest.raises(InputFileError, match="pickle") as err:
        read_marker_npz(n)
    _one_line(err, "obj.npz")


def test_sequence_manifest_and_face_space_metadata(tmp_path):
    from app.export._common import read_manifest
    from app.guarded import MAX_JSON_DEPTH
    from app.io.face_space_io import load_face_space

    (tmp_path / "sequence.json").write_text('{"format": "obj", "fps": 1e999}')
    with pytest.raises(InputFileError, match="too large") as err:
        read_manifest(tmp_path)
    _one_line(err, "sequence.json")
    (tmp_path / "sequence.json").write_text('{"format": "obj", "x": '
                                            + "[" * (MAX_JSON_DEPTH + 5) + "]" * (MAX_JSON_DEPTH + 5)
                                            + "}")
    with pytest.raises(InputFileError, match="nested"):
        read_manifest(tmp_path)
    fs = tmp_path / "space.npz"
    np.savez(fs, metadata=np.array(json.dumps({"format": "viseme-studio.face-space",
                                               "format_version": 1, "template": []})))
    with pytest.raises(InputFileError) as err:
        load_face_space(fs)
    _one_line(err, "space.npz")


def test_performance_and_character_values_in_a_project(tmp_path):
    """A performance value without its format tag, or with edits of the wrong type, and an
    array file name too long for the file system: one line naming the project and the key."""
    from app.io.project.document import Project
    from app.io.project.performances import load_performance

    folder = Project.new("hostile").save(tmp_path / "hostile.vsproj")
    manifest = folder / "project.json"
    base = json.loads(manifest.read_text())
    values = {"a": {"name": "a"},
              "b": {"format": "viseme-studio.performance", "name": "b", "edits": "xyz",
                    "version": [1]}}
    for name, value in values.items():
        doc = json.loads(json.dumps(base))
        doc.setdefault("values", {})[f"performances/{name}"] = value
        manifest.write_text(json.dumps(doc))
        with pytest.raises(InputFileError) as err:
            load_performance(Project.load(folder), name)
        assert "performances/" in _one_line(err, "hostile")
    doc = json.loads(json.dumps(base))
    doc.setdefault("arrays", {})["x"] = {"file": "arrays/" + "a" * 5000 + "-0123456789ab.npz",
                                         "dtype": "<f8", "shape": [1], "sha1": "0" * 40}
    manifest.write_text(json.dumps(doc))
    with pytest.raises(InputFileError) as err:
        Project.load(folder)
    assert len(_one_line(err, "hostile.vsproj")) < 600  # the name is shortened, not quoted


def _cli_error(capsys, argv) -> str:
    from app.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err, (code, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len([ln for ln in lines if "error" in ln]) == 1, err
    return lines[-1]


def test_cli_gives_one_line_for_hostile_markers_and_meshes(tmp_path, capsys):
    fifo = tmp_path / "m.c3d"
    os.mkfifo(fifo)
    assert "named pipe" in _cli_error(capsys, ["fill-gaps", fifo,
                                               "--out", tmp_path / "o.csv"])
    raw = write_c3d(_markers(), tmp_path / "ok.c3d").read_bytes()
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(raw[:1200])  # cut inside the frames
    assert "bad.c3d" in _cli_error(capsys, ["fill-gaps", bad,
                                            "--out", tmp_path / "o.csv"])
    mesh = tmp_path / "scan.obj"
    os.mkfifo(mesh)
    assert "named pipe" in _cli_error(capsys, ["remesh", mesh, "--out", tmp_path / "c.vsproj"])


def test_a_character_export_reads_as_a_character_by_its_skin(tmp_path, template):
    from types import SimpleNamespace

    from app.cli.viseme_space import read_character
    from app.export.character import write_obj

    path = write_obj(template, tmp_path / "anna.obj")[0]
    t, neutral, label = read_character(str(path), SimpleNamespace(template=template))
    assert neutral.shape == template.vertices.shape and label == "anna"
    assert np.allclose(neutral, template.vertices, atol=1e-4)
    skinless = tmp_path / "few.obj"
    skinless.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InputFileError, match="topology"):
        read_character(str(skinless), SimpleNamespace(template=template))


def test_scrambled_faces_never_give_radii_beyond_the_mesh():
    """Faces that join far-apart vertices (a vertex line repeated in an OBJ shifts every index
    after it) make nearly edge-on slivers; a ray grazing one hit its plane metres away, so the
    cylindrical resampling gave radii of kilometres for a 15 cm face (found by the mesh import
    fuzz). No hit may lie farther from the axis than the farthest vertex."""
    from app.model.remesh.scan import ScanGrid, mesh_to_cylindrical_scan

    rng = np.random.default_rng(4)
    ang = rng.uniform(-1.2, 1.2, 400)
    y = rng.uniform(0, 150, 400)
    rad = 80 + 10 * np.cos(ang)
    v = np.column_stack([rad * np.sin(ang), y, rad * np.cos(ang)])
    tris = rng.integers(0, len(v), (300, 3))
    faces = np.column_stack([tris, tris[:, 2]])
    scan = mesh_to_cylindrical_scan(v, faces, None, None,
                                    grid=ScanGrid(n_angles=128, height_step=2.0),
                                    axis_xz=(0.0, 0.0))
    r = scan.radius[np.isfinite(scan.radius)]
    assert r.size and r.max() <= np.hypot(v[:, 0], v[:, 2]).max() + 1e-6, r.max()


def test_marker_csv_names_are_short_and_printable(tmp_path):
    p = write_csv(_markers(K=1), tmp_path / "m.csv")
    text = p.read_text()
    long = tmp_path / "long.csv"
    long.write_text(text.replace("m0_x", "m" * 5000 + "_x", 1))
    with pytest.raises(InputFileError, match="5000 characters") as err:
        read_csv(long)
    assert ":1:" in _one_line(err, "long.csv")
    ctl = tmp_path / "ctl.csv"
    ctl.write_text(text.replace("m0_", "m\x1b0_"))
    assert read_csv(ctl).labels == ["m?0"]


def test_a_field_name_from_a_hostile_file_is_shortened():
    err = InputFileError("p/project.json", "too long", field="performances/" + "x" * 5000)
    assert len(str(err)) < 200 and str(err).endswith("...': too long")


def test_a_null_performance_is_named_as_such(tmp_path):
    from app.io.project.document import Project
    from app.io.project.performances import load_performance

    folder = Project.new("nulls").save(tmp_path / "nulls.vsproj")
    doc = json.loads((folder / "project.json").read_text())
    doc["values"]["performances/take1"] = None
    (folder / "project.json").write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match="empty") as err:
        load_performance(Project.load(folder), "take1")
    assert "performances/take1" in _one_line(err, "nulls.vsproj")


def test_a_saved_at_that_is_no_time_is_dropped(tmp_path):
    from app.io.project.document import Project

    folder = Project.new("when").save(tmp_path / "when.vsproj")
    text = (folder / "project.json").read_text()
    doc = json.loads(text)
    text = text.replace(json.dumps(doc["saved_at"]), "1" + "0" * 3000, 1)
    (folder / "project.json").write_text(text)
    assert Project.load(folder).name == "when"  # was OverflowError from float(10**3000)
