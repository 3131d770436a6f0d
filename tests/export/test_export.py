"""Exporters (app/export): GLB round trips, CSV tables, OBJ/PLY sequences, bad input,
atomic writes and cancel. Small synthetic clips on the built-in template."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pygltflib
import pytest

from app.errors import Cancelled, UserError
from app.export import ExportError, export_clip
from app.export.glb import M_PER_MM, unit_range_targets
from app.export.tables import fp_sort_key
from app.io.audio import write_wav
from app.model.animation.clip import AnimationClip
from app.model.studio.synthetic_clip import synthetic_clip

_NP = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_W = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


@pytest.fixture(scope="module")
def clip(template):
    return synthetic_clip(template, seconds=0.4, fps=25, seed=3)


def _signed(clip):
    """The same clip with one weight signed and beyond 1 (as Viseme Space coordinates are)."""
    w = clip.weights.copy()
    w[:, 2] = 2.5 * np.sin(np.linspace(0, 6, clip.n_frames))
    return AnimationClip(clip.character, clip.times, clip.fps, clip.target_names,
                         clip.target_deltas, w, clip.jaw_angle, clip.tongue, meta=clip.meta)


class Glb:
    """Minimal reader of our GLBs (dense and sparse float accessors)."""

    def __init__(self, path):
        self.g = pygltflib.GLTF2().load(str(path))
        self.blob = self.g.binary_blob()

    def view(self, i):
        v = self.g.bufferViews[i]
        return self.blob[v.byteOffset: v.byteOffset + v.byteLength]

    def read(self, i):
        a = self.g.accessors[i]
        w = _W[a.type]
        if a.bufferView is None:
            out = np.zeros(a.count * w, np.float32)
        else:
            out = np.frombuffer(self.view(a.bufferView), _NP[a.componentType],
                                a.count * w).copy()
        if a.sparse is not None:
            idx = np.frombuffer(self.view(a.sparse.indices.bufferView), np.uint32)
            val = np.frombuffer(self.view(a.sparse.values.bufferView), np.float32)
            out.reshape(a.count, w)[idx] = val.reshape(-1, w)
        return out.reshape(a.count, w) if w > 1 else out

    def node(self, name):
        return next(n for n in self.g.nodes if n.name == name)

    def mesh(self, name):
        return self.g.meshes[self.node(name).mesh]

    def channel(self, node_name, path):
        anim = self.g.animations[0]
        k = self.g.nodes.index(self.node(node_name))
        ch = next(c for c in anim.channels if c.target.node == k and c.target.path == path)
        s = anim.samplers[ch.sampler]
        return self.read(s.input), self.read(s.output)


def _quat_rotate(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


# ----------------------------------------------------------------------------- GLB
@pytest.mark.parametrize("baked", [False, True], ids=["modes", "baked"])
def test_glb_reproduces_every_frame(template, clip, tmp_path, baked):
    c = _signed(clip)
    path = export_clip(c, tmp_path / "p.glb", baked=baked)
    glb = Glb(path)
    prim = glb.mesh("skin").primitives[0]
    rest = glb.read(prim.attributes.POSITION) / M_PER_MM
    assert np.allclose(rest, template.vertices, atol=1e-3)
    targets = np.stack([glb.read(t["POSITION"]) for t in prim.targets]) / M_PER_MM
    names = glb.mesh("skin").extras["targetNames"]
    assert len(names) == len(prim.targets)
    keys, weights = glb.channel("skin", "weights")
    weights = weights.reshape(len(keys), len(names))
    assert np.allclose(keys, c.times, atol=1e-6)
    assert weights.min() >= 0.0 and weights.max() <= 1.0 + 1e-6
    if baked:
        assert names[0] == "frame_00000" and len(names) == c.n_frames
        assert np.array_equal(np.argmax(weights, axis=1), np.arange(c.n_frames))
    else:
        assert set(c.target_names) <= set(names)   # the clip's targets are the shape keys
        assert "protrude_neg" in names             # the signed one got its mirror
    skins = rest[None] + np.einsum("tk,knd->tnd", weights, targets)
    assert np.abs(skins - c.skins()).max() < 1e-3  # mm (float32 metres)
    # tongue targets + weights reproduce the bent tongue, the jaw node the rigid motion
    tprim = glb.mesh("tongue").primitives[0]
    trest = glb.read(tprim.attributes.POSITION) / M_PER_MM
    tt = np.stack([glb.read(t["POSITION"]) for t in tprim.targets]) / M_PER_MM
    _, tw = glb.channel("tongue", "weights")
    tw = tw.reshape(len(keys), 2)
    _, rot = glb.channel("jaw", "rotation")
    _, trans = glb.channel("jaw", "translation")
    lrest = glb.read(glb.mesh("lower_teeth").primitives[0].attributes.POSITION)
    jaw_kids = {glb.g.nodes[k].name for k in glb.node("jaw").children}
    assert {"lower_teeth", "tongue"} <= jaw_kids and "upper_teeth" not in jaw_kids
    for i in (0, c.n_frames // 2, c.n_frames - 1):
        frame = c.frame(i)
        bent = trest + np.tensordot(tw[i], tt, axes=1)
        moved = np.array([_quat_rotate(rot[i], p) for p in bent * M_PER_MM]) + trans[i]
        assert np.abs(moved / M_PER_MM - frame["tongue"]).max() < 1e-3
        teeth = np.array([_quat_rotate(rot[i], p) for p in lrest]) + trans[i]
        assert np.abs(teeth / M_PER_MM - frame["lower_teeth"]).max() < 1e-3


def test_glb_texture_normals_and_extras(template, clip, tmp_path):
    glb = Glb(export_clip(clip, tmp_path / "p.glb"))
    g = glb.g
    assert g.asset.version == "2.0"
    prim = glb.mesh("skin").primitives[0]
    n = glb.read(prim.attributes.NORMAL)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    uv = glb.read(prim.attributes.TEXCOORD_0)
    assert np.allclose(uv[:, 1], 1.0 - template.uv[:, 1], atol=1e-6)   # glTF's v points down
    mat = g.materials[prim.material]
    assert mat.pbrMetallicRoughness.baseColorTexture is not None
    assert g.images[0].mimeType == "image/png"
    extras = g.scenes[0].extras
    assert extras["fps"] == 25 and extras["n_frames"] == clip.n_frames
    assert extras["visemes"][0][0] == clip.meta["visemes"][0][0]
    assert extras["morph_layout"] == "modes"
    assert "NORMAL" in prim.targets[0]
    assert "NORMAL" not in Glb(export_clip(clip, tmp_path / "q.glb", morph_normals=False)) \
        .mesh("skin").primitives[0].targets[0]


def test_glb_time_base_is_the_audio(template, clip, tmp_path):
    wav = write_wav(tmp_path / "voice.wav", 0.2 * np.sin(np.arange(16000) / 7.0), 16000)  # 1 s
    c = synthetic_clip(template, seconds=0.4, fps=25, audio=wav)
    glb = Glb(export_clip(c, tmp_path / "p.glb"))
    keys, weights = glb.channel("skin", "weights")
    assert keys[-1] == pytest.approx(1.0, abs=1e-4) and keys.size == c.n_frames + 1
    m = len(glb.mesh("skin").extras["targetNames"])
    w = weights.reshape(len(keys), m)
    assert np.array_equal(w[-1], w[-2])              # the last pose is held to the end
    assert glb.g.scenes[0].extras["audio"] == "voice.wav"


def test_unit_range_targets_are_lossless():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(3, 5, 3)).astype(np.float32)
    w = np.column_stack([rng.uniform(0, 1, 20), rng.uniform(-3, 2, 20), np.zeros(20)])
    names, d2, w2, sources = unit_range_targets(["a", "b", "c"], d, w)
    assert names == ["a", "b", "b_neg", "c"]
    assert w2.min() >= 0 and w2.max() <= 1 + 1e-12
    assert np.allclose(np.einsum("tk,knd->tnd", w2, d2), np.einsum("tk,knd->tnd", w, d),
                       atol=1e-5)
    assert sources[1] == ["b", pytest.approx(w[:, 1].max())] and sources[0] == ["a", 1.0]
    assert sources[2] == ["b_neg"[:1], pytest.approx(w[:, 1].min())]


# ----------------------------------------------------------------------------- CSV
def test_feature_point_csv(template, clip, tmp_path):
    path = export_clip(clip, tmp_path / "fp.csv")
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    fps = sorted(template.feature_points, key=fp_sort_key)
    assert header[0] == "time" and header[1:4] == [f"{fps[0]}_x", f"{fps[0]}_y", f"{fps[0]}_z"]
    assert len(header) == 1 + 3 * len(template.feature_points)
    assert "2.2_x" in header and header.index("2.10_x") > header.index("2.9_x")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (clip.n_frames, len(header))
    assert np.allclose(data[:, 0], clip.times)
    tracks = clip.feature_point_tracks()
    j = header.index("2.3_y")
    assert np.allclose(data[:, j], tracks["2.3"][:, 1], atol=1e-4)


def test_curves_csv_and_fallback(template, clip, tmp_path):
    path = export_clip(clip, tmp_path / "c.curves.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["time", *clip.meta["curve_names"]]
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.allclose(data[:, 1:], clip.meta["curves"], atol=1e-6)
    bare = AnimationClip(clip.character, clip.times, clip.fps, clip.target_names,
                         clip.target_deltas, clip.weights, clip.jaw_angle, clip.tongue)
    path = export_clip(bare, tmp_path / "w.csv", csv="curves")
    assert path.read_text().splitlines()[0].split(",")[1] == f"weight:{clip.target_names[0]}"


# ----------------------------------------------------------------------------- sequences
def _read_ply(path):
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode()
    n = int(header.split("element vertex ")[1].split()[0])
    rec = np.frombuffer(raw[end:end + n * 23], dtype=[("p", "<f4", 3), ("st", "<f4", 2),
                                                      ("rgb", "u1", 3)])
    first = struct.unpack("<B", raw[end + n * 23: end + n * 23 + 1])[0]
    return header, rec, first


def test_obj_and_ply_sequences(template, clip, tmp_path):
    folder = export_clip(clip, tmp_path / "take.obj")
    assert folder == tmp_path / "take"
    files = sorted(p.name for p in folder.iterdir())
    assert "take.mtl" in files and "take_texture.png" in files and "sequence.json" in files
    objs = [f for f in files if f.endswith(".obj")]
    assert len(objs) == clip.n_frames and objs[0] == "take_00000.obj"
    text = (folder / objs[3]).read_text()
    v = np.array([line.split()[1:] for line in text.splitlines() if line.startswith("v ")],
                 float)
    assert np.allclose(v[:template.n_vertices], clip.frame(3)["skin"], atol=1e-3)
    assert "mtllib take.mtl" in text and "o tongue" in text
    manifest = json.loads((folder / "sequence.json").read_text())
    assert manifest["times_s"][3] == pytest.approx(clip.times[3]) and manifest["fps"] == 25

    folder = export_clip(clip, tmp_path / "plys.ply", parts=False)
    header, rec, first = _read_ply(folder / "plys_00002.ply")
    assert "binary_little_endian" in header and "TextureFile plys_texture.png" in header
    assert len(rec) == template.n_vertices and first in (3, 4)
    assert np.allclose(rec["p"], clip.frame(2)["skin"], atol=1e-3)


def test_sequence_replaces_only_its_own_exports(clip, tmp_path):
    export_clip(clip, tmp_path / "s.obj")
    export_clip(clip, tmp_path / "s.obj")             # an earlier export is replaced
    with pytest.raises(ExportError, match="earlier obj sequence"):
        export_clip(clip, tmp_path / "s.ply")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ExportError, match="not an earlier sequence export"):
        export_clip(clip, tmp_path / "mine.obj")
    assert (mine / "notes.txt").read_text() == "keep me"


# ----------------------------------------------------------------------------- bad input
def test_bad_paths_and_options(clip, tmp_path):
    with pytest.raises(ExportError, match="unknown export format '.fbx'"):
        export_clip(clip, tmp_path / "x.fbx")
    with pytest.raises(ExportError, match="no suffix"):
        export_clip(clip, tmp_path / "x")
    with pytest.raises(ExportError, match=r"\.glb"):
        export_clip(clip, tmp_path / "x.gltf")
    with pytest.raises(ExportError, match="is a folder"):
        (tmp_path / "d.glb").mkdir()
        export_clip(clip, tmp_path / "d.glb")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ExportError, match="cannot write here"):
        export_clip(clip, blocker / "out.glb")
    with pytest.raises(ExportError, match="option 'baked' does not apply to .csv"):
        export_clip(clip, tmp_path / "x.csv", baked=True)
    with pytest.raises(ExportError, match="unknown CSV kind"):
        export_clip(clip, tmp_path / "x.csv", csv="bvh")
    assert isinstance(ExportError(tmp_path, "p"), UserError)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder(clip, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(ExportError, match="permission denied"):
            export_clip(clip, ro / "x.glb")
    finally:
        ro.chmod(0o755)


def test_unwritable_system_folder(clip):
    """Works as root too: sysfs refuses new files to everyone."""
    import tempfile
    from pathlib import Path

    try:
        fd, name = tempfile.mkstemp(dir="/sys")
    except OSError:
        pass
    else:  # pragma: no cover - an unusual /sys
        os.close(fd)
        os.unlink(name)
        pytest.skip("/sys accepts new files here")
    with pytest.raises(ExportError, match="permission denied"):
        export_clip(clip, Path("/sys/take.glb"))


def test_arkit_needs_the_ict_topology(clip, tmp_path, ict_dir):
    with pytest.raises(ExportError, match="ICT Face Model topology"):
        export_clip(clip, tmp_path / "a.arkit.csv")
    assert not (tmp_path / "a.arkit.csv").exists()


# ----------------------------------------------------------------------------- atomic, cancel
def _cancel_after(n):
    calls = []

    def progress(fraction, message=""):
        calls.append(fraction)
        if len(calls) > n:
            raise Cancelled()

    return progress


@pytest.mark.parametrize("name,options", [("p.glb", {"baked": True}), ("p.glb", {}),
                                          ("s.obj", {}), ("s.ply", {}), ("f.csv", {})])
def test_cancel_leaves_nothing_and_keeps_the_old_file(clip, tmp_path, name, options):
    target = tmp_path / name
    old = None
    if target.suffix in (".glb", ".csv"):
        target.write_bytes(b"old content")
        old = b"old content"
    with pytest.raises(Cancelled):
        export_clip(clip, target, progress=_cancel_after(0), **options)
    leftovers = [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name]
    assert leftovers == []
    if old is not None:
        assert target.read_bytes() == old
    else:
        assert not (tmp_path / target.stem).exists()


def test_a_single_frame_without_targets(template, tmp_path):
    c = AnimationClip(template, [0.0], 25, [], np.zeros((0, template.n_vertices, 3)),
                      np.zeros((1, 0)), [0.1], [[0.5, 0.2]])
    for name in ("z.glb", "z.csv", "z.curves.csv", "z.ply"):
        assert export_clip(c, tmp_path / name).exists()
    glb = Glb(export_clip(c, tmp_path / "b.glb", baked=True))
    keys, _ = glb.channel("jaw", "rotation")
    assert keys.tolist() == [0.0]


def test_exporters_import_no_vtk_or_qt():
    """app.io stays free of VTK and Qt at import time (the MP4 export loads the renderer
    only when it runs)."""
    import subprocess
    import sys

    code = ("import sys, app.export, app.export.glb, app.export.video, "
            "app.export.sequence, app.export.tables, app.export.arkit\n"
            "print(','.join(sorted(k for k in sys.modules if k.split('.')[0] in "
            "('pyvista', 'vtk', 'vtkmodules', 'PySide6'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
