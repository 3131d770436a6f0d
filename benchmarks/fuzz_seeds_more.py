"""More readers for ``benchmarks/fuzz_readers.py``: head meshes (OBJ with its material and
texture, PLY binary and ASCII, GLB and glTF, and their import as a scan), the OBJ of a character
on the template's topology, marker files (CSV, C3D, AnimFace-style .npz) and the manifest of a
sequence export. Seeds are written by the program's own exporters from the built-in head and a
synthetic performance, plus the third-party meshes and marker recordings in ``../shared/data``
when present (MediaPipe's canonical face, the AnimFace recordings)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
from fuzz_mutations import (
    mutate_binary,
    mutate_glb,
    mutate_npz,
    mutate_ply,
    mutate_text,
    special_file,
)
from fuzz_seeds import Reader

MAX_COORD = 1e7


def _mutate(data: bytes, suffix: str, rng) -> bytes:
    if suffix in (".obj", ".mtl", ".csv", ".json", ".gltf"):
        return mutate_text(data, rng, json_like=suffix in (".json", ".gltf"))
    if suffix == ".ply":
        return mutate_ply(data, rng)
    if suffix == ".glb":
        return mutate_glb(data, rng)
    if suffix == ".npz":
        return mutate_npz(data, rng)
    if suffix == ".c3d":
        return mutate_binary(data, rng, header=1024)
    return mutate_binary(data, rng, header=64)  # PNG textures, external buffers


def _dir_reader(name: str, seeds: list[tuple[Path, str, tuple[str, ...]]], read, check, *,
                cost: float = 1.0, side_share: float = 0.15) -> Reader:
    """Input i: a copy of one seed folder (``(folder, main file, side files)``) with its main
    file mutated, or now and then a side file (material, texture, buffer) instead; the reader
    gets the main file. A side file named in the seed may also become a special file."""

    def make(rng, work: Path):
        folder, main, sides = seeds[int(rng.integers(0, len(seeds)))]
        for f in folder.iterdir():
            shutil.copyfile(f, work / f.name)
        target = work / main
        victim = target
        if sides and rng.random() < side_share:
            victim = work / sides[int(rng.integers(0, len(sides)))]
        if rng.random() < 0.04:
            special_file(victim, rng)
            return target
        victim.write_bytes(_mutate(victim.read_bytes(), victim.suffix.lower(), rng))
        return target

    return Reader(name, make, read, check, cost)


# ------------------------------------------------------------------------------- seeds
def _seed_dir(root: Path, name: str) -> Path:
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def _mesh_seeds(root: Path, data: Path | None) -> dict[str, list[tuple[Path, str, tuple]]]:
    """Seed folders per format: the built-in head written by the character exporter (OBJ + MTL
    + PNG, GLB), a two-frame OBJ and PLY sequence export of a synthetic performance, PLY from
    ``write_ply`` (binary, with colours) and the same as ASCII, a glTF with embedded buffers,
    and MediaPipe's canonical face (OBJ) when the shared data is there."""
    import pygltflib

    from app.export import export_clip
    from app.export.character import write_glb, write_obj
    from app.io.scans.meshes import write_ply
    from app.io.template_io import builtin_template_path, load_template
    from app.model.studio.synthetic_clip import synthetic_clip

    t = load_template(builtin_template_path())
    out: dict[str, list] = {"obj": [], "ply": [], "glb": []}
    d = _seed_dir(root, "head_obj")
    write_obj(t, d / "head.obj")
    out["obj"].append((d, "head.obj", ("head.mtl", "head_texture.png")))
    d = _seed_dir(root, "head_glb")
    write_glb(t, d / "head.glb")
    out["glb"].append((d, "head.glb", ()))
    # the glTF (JSON) form of the same file, buffers as data: URIs
    d = _seed_dir(root, "head_gltf")
    g = pygltflib.GLTF2().load(str(root / "head_glb" / "head.glb"))
    g.convert_buffers(pygltflib.BufferFormat.DATAURI)
    g.save_json(str(d / "head.gltf"))
    out["glb"].append((d, "head.gltf", ()))
    clip = synthetic_clip(t, seconds=0.08, fps=25, seed=3)
    for fmt in ("obj", "ply"):
        seq = export_clip(clip, root / f"seq_{fmt}" / f"take.{fmt}")
        first = sorted(p.name for p in seq.iterdir() if p.suffix == f".{fmt}")[0]
        sides = tuple(p.name for p in seq.iterdir() if p.suffix in (".mtl", ".png"))
        out[fmt].append((seq, first, sides))
    rng = np.random.default_rng(0)
    d = _seed_dir(root, "head_ply")
    colors = rng.integers(0, 255, (t.n_vertices, 3), dtype=np.uint8)
    write_ply(d / "head.ply", t.vertices, t.faces, colors)
    out["ply"].append((d, "head.ply", ()))
    d = _seed_dir(root, "head_ply_ascii")
    (d / "head.ply").write_text(_ascii_ply(t.vertices, t.faces, colors))
    out["ply"].append((d, "head.ply", ()))
    mp = data / "mediapipe-canonical-face" / "canonical_face_model.obj" if data else None
    if mp is not None and mp.is_file():
        d = _seed_dir(root, "mediapipe")
        shutil.copyfile(mp, d / mp.name)
        out["obj"] += [(d, mp.name, ())] * 2  # small and third-party: picked half the time
    return out


def _ascii_ply(v: np.ndarray, f: np.ndarray, colors: np.ndarray) -> str:
    head = ["ply", "format ascii 1.0", "comment written by the fuzz harness",
            f"element vertex {len(v)}", "property float x", "property float y",
            "property float z", "property uchar red", "property uchar green",
            "property uchar blue", f"element face {len(f)}",
            "property list uchar int vertex_indices", "end_header"]
    rows = [f"{a:.5f} {b:.5f} {c:.5f} {r} {g} {bl}" for (a, b, c), (r, g, bl) in zip(v, colors)]
    for q in f:
        poly = q[:3] if q[3] == q[2] else q
        rows.append(f"{len(poly)} " + " ".join(str(int(i)) for i in poly))
    return "\n".join(head + rows) + "\n"


def _marker_seeds(root: Path, data: Path | None) -> dict[str, list[bytes]]:
    from app.io.markers import MarkerSet, write_c3d, write_csv

    rng = np.random.default_rng(2)
    T, K = 40, 6
    pts = rng.normal(0, 30, (T, K, 3)) + np.array([0, 0, 600.0])
    pts[5:9, 2] = np.nan
    flags = rng.integers(1, 4, (T, K)).astype(np.uint8)
    ms = MarkerSet([f"lip_{k}" for k in range(K)], pts, flags, 60.0)
    out: dict[str, list[bytes]] = {}
    out["csv"] = [write_csv(ms, root / "m.csv").read_bytes()]
    out["c3d"] = [write_c3d(ms, root / "m.c3d").read_bytes()]
    buf = root / "m.npz"
    np.savez_compressed(buf, markers=np.array(ms.labels), positions_cm=pts[:, :, :] / 10.0,
                        time_frames=np.arange(T, dtype=np.float64))
    out["npz"] = [buf.read_bytes()]
    af = data / "animface-facial-mocap" / "NoseMoCap.npz" if data else None
    if af is not None and af.is_file():
        with np.load(af, allow_pickle=False) as z:  # the real recording, first 200 frames
            arrays = {"markers": z["markers"], "positions_cm": z["positions_cm"][:200],
                      "time_frames": z["time_frames"][:200]}
        np.savez_compressed(root / "af.npz", **arrays)
        out["npz"].append((root / "af.npz").read_bytes())
    return out


# ------------------------------------------------------------------------------- checks
def _mesh_check(m, target) -> str | None:
    v, f = m.vertices, m.faces
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)) or np.abs(v).max() > MAX_COORD:
        return f"vertices {v.shape}"
    if f.dtype.kind not in "iu" or f.ndim != 2 or f.min() < 0 or f.max() >= len(v):
        return f"faces {f.dtype} {f.shape}"
    if m.uv is not None and not np.all(np.isfinite(m.uv)):
        return "uv not finite"
    if m.face_uv is not None and m.uv is not None and (m.face_uv.min() < 0
                                                      or m.face_uv.max() >= len(m.uv)):
        return "face uv index"
    if m.texture is not None and (m.texture.dtype != np.uint8 or m.texture.ndim != 3
                                  or m.texture.shape[2] != 3):
        return f"texture {m.texture.dtype} {m.texture.shape}"
    if m.vertex_colors is not None and m.vertex_colors.shape != (len(v), 3):
        return f"vertex colours {m.vertex_colors.shape}"
    if m.face_colors is not None and m.face_colors.shape != (len(f), 3):
        return f"face colours {m.face_colors.shape}"
    return None


def _import_check(result, target) -> str | None:
    scan, guess = result
    r = scan.radius
    if r.size > 20_000_000:
        return f"a scan grid of {r.shape}"
    ok = r[np.isfinite(r)]
    if ok.size == 0 or ok.min() < 0 or ok.max() > 5000:
        return "no range data or radius out of range"
    if guess is not None and not all(math.isfinite(x) and 0 <= x <= 5000 for x in guess.size_mm):
        return f"head size {guess.size_mm}"
    return None


def _markers_check(ms, target) -> str | None:
    if not (math.isfinite(ms.rate) and 0 < ms.rate <= 10_000):
        return f"rate {ms.rate}"
    p = ms.points
    if p.ndim != 3 or p.shape[2] != 3 or len(ms.labels) != p.shape[1]:
        return f"points {p.shape}"
    if np.any(np.isinf(p)) or np.nanmax(np.abs(p), initial=0) > MAX_COORD:
        return "coordinates"
    if ms.flags.max(initial=0) > 3:
        return "flags"
    if any(len(x) > 1000 or "\n" in x for x in ms.labels):
        return "labels"
    return None


def _manifest_check(doc, target) -> str | None:
    if not isinstance(doc.get("format"), str):
        return "format"
    fps = doc.get("fps")
    if fps is not None and not (isinstance(fps, float | int) and 0 < fps <= 1000):
        return f"fps {fps!r:.30}"
    nf = doc.get("n_frames")
    if nf is not None and (type(nf) is not int or nf < 0):
        return f"n_frames {nf!r:.30}"
    return None


def _char_check(v, target) -> str | None:
    if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)) or np.abs(v).max() > MAX_COORD:
        return f"vertices {v.shape}"
    return None


# ------------------------------------------------------------------------------- readers
def more_readers(root: Path, data: Path | None, names=None) -> dict[str, Reader]:
    """The readers of this module, seeded in ``root`` (``data``: the shared data folder);
    ``names``: the readers wanted (the Face Space's seed takes seconds to build)."""
    from app.export._common import read_manifest
    from app.io.markers import read_c3d, read_csv, read_marker_npz
    from app.io.scans.load import load_any_scan
    from app.io.scans.meshes import read_mesh, read_obj_vertices

    meshes = _mesh_seeds(root / "meshes", data)
    readers: dict[str, Reader] = {}
    readers["obj"] = _dir_reader("OBJ mesh (+ MTL, texture)", meshes["obj"], read_mesh,
                                 _mesh_check, cost=2)
    readers["ply"] = _dir_reader("PLY mesh (binary, ASCII)", meshes["ply"], read_mesh,
                                 _mesh_check, cost=2)
    readers["gltf"] = _dir_reader("GLB / glTF mesh", meshes["glb"], read_mesh, _mesh_check,
                                  cost=2)
    # import as a scan (read, guess units and axes, resample): small meshes only, it is slow
    small = [s for s in meshes["obj"] if s[1] == "canonical_face_model.obj"][:1] + meshes["ply"][:1]
    readers["mesh_import"] = _dir_reader("mesh import as a scan", small, load_any_scan,
                                         _import_check, cost=1)
    readers["character_obj"] = _dir_reader("character OBJ (vertices)", meshes["obj"][:1],
                                           read_obj_vertices, _char_check, cost=1, side_share=0)
    mk = _marker_seeds(_seed_dir(root, "markers"), data)
    for key, suffix, read, label in (("markers_csv", ".csv", read_csv, "marker CSV"),
                                     ("c3d", ".c3d", read_c3d, "marker C3D"),
                                     ("markers_npz", ".npz", read_marker_npz, "marker .npz")):
        dirs = []
        for k, blob in enumerate(mk[suffix[1:]]):
            d = _seed_dir(root, f"{key}{k}")
            (d / f"markers{suffix}").write_bytes(blob)
            dirs.append((d, f"markers{suffix}", ()))
        readers[key] = _dir_reader(label, dirs, read, _markers_check)
    readers["manifest"] = _manifest_reader(root, read_manifest)
    if names is None or "face_space" in names:
        readers["face_space"] = _face_space_reader(root)
    if names is None or "project_contents" in names:
        readers["project_contents"] = project_contents_reader(root)
    return readers


def _face_space_reader(root: Path) -> Reader:
    from app.io.face_space_io import face_space_from_library, load_face_space, save_face_space
    from app.io.library_io import build_default_library

    space = face_space_from_library(build_default_library(small=True), texture_size=32)
    d = _seed_dir(root, "face_space")
    save_face_space(space, d / "space.npz")

    def check(fs, target) -> str | None:
        for name in ("coefficients", "reference_skins"):
            a = np.asarray(getattr(fs, name))
            if not np.all(np.isfinite(a)) or np.abs(a).max(initial=0) > 1e6:
                return f"{name} values"
        if fs.reference_skins.shape[1:] != (fs.template.n_vertices, 3):
            return f"reference skins {fs.reference_skins.shape}"
        s = fs.shape
        if s.components.shape != (s.sd.size, s.mean.size) or np.any(s.sd < 0):
            return "shape space"
        return None

    return _dir_reader("Face Space file", [(d, "space.npz", ())], load_face_space, check)


def _manifest_reader(root: Path, read_manifest) -> Reader:
    from app.export import export_clip
    from app.io.template_io import builtin_template_path, load_template
    from app.model.studio.synthetic_clip import synthetic_clip

    clip = synthetic_clip(load_template(builtin_template_path()), seconds=0.2, fps=25, seed=5)
    folder = export_clip(clip, root / "manifest" / "take.ply",)
    seed = (folder / "sequence.json").read_bytes()
    d = _seed_dir(root, "manifest_seed")
    (d / "sequence.json").write_bytes(seed)

    def read(target):
        return read_manifest(target.parent)

    return _dir_reader("sequence export manifest", [(d, "sequence.json", ())], read,
                       _manifest_check)


def project_contents_reader(root: Path) -> Reader:
    """A saved project holding a performance (the Animate tab's document and its curves) and a
    character (the Characters tab's person): each file of the folder mutated in turn; read is
    Project.load, then every performance and character loaded from it."""
    from app.io.project.characters import list_characters, load_character, save_character
    from app.io.project.document import Project
    from app.io.project.performances import list_performances, load_performance, save_performance
    from app.io.template_io import builtin_template_path, load_template
    from app.model.animation.emotions import EmotionTrack
    from app.model.animation.performance import PerformanceDoc, VisemeEdit
    from app.model.face_space.character import character_from_person
    from app.model.speech.phonemes import Phone, PhonemeTrack
    from app.model.speech.transcription import transcribe
    from app.model.studio.library import build_library

    template = load_template(builtin_template_path())
    lib = build_library(template, n_faces=3, n_reference=2, texture_size=(16, 16))
    track = PhonemeTrack([Phone("SIL", 0, 0.2), Phone("M", 0.2, 0.3), Phone("AA", 0.3, 0.5),
                          Phone("SIL", 0.5, 0.8)])
    doc = PerformanceDoc("take1", {"kind": "text", "text": "ma"}, transcribe(track), fps=30.0,
                         variant="radius", lam=1e-4, hold=0.05,
                         edits=[VisemeEdit(2, start=0.32, offset=[0.1] * 16)],
                         emotions=[EmotionTrack.span("joy", 0.1, 0.7, 0.6)],
                         audio="speech.wav", curves=np.linspace(0, 1, 25 * 16).reshape(25, 16))
    p = Project.new("contents")
    save_performance(p, doc)
    c = character_from_person(lib, lib.persons[0].id, name="Anna")
    save_character(p, c)
    folder = p.save(root / "contents.vsproj")
    arrays = [f"arrays/{f.name}" for f in sorted((folder / "arrays").iterdir())]
    files = ["project.json"] * (3 * len(arrays)) + arrays  # the values are in project.json

    def read(target):
        proj = Project.load(target)
        perfs = [load_performance(proj, n) for n in list_performances(proj)]
        chars = [load_character(proj, n, template) for n in list_characters(proj)]
        return perfs, chars

    def check(result, target) -> str | None:
        perfs, chars = result
        for d in perfs:
            if d.curves is not None and not np.all(np.isfinite(d.curves)):
                return "performance curves not finite"
            if not (isinstance(d.fps, int | float) and 1 <= d.fps <= 1000):
                return f"fps {d.fps!r:.30}"
        for ch in chars:
            v = ch.template.vertices
            if not np.all(np.isfinite(v)) or np.abs(v).max() > 1e4:
                return "character vertices"
            if ch.weights is None:  # a character without library weights (from a mesh)
                continue
            w = np.asarray(list(ch.weights.values()) if isinstance(ch.weights, dict)
                           else ch.weights, dtype=float)
            if w.size and (not np.all(np.isfinite(w)) or abs(w.sum() - 1) > 1e-3):
                return "character weights"
        return None

    from fuzz_seeds import _folder_reader

    return _folder_reader("project: performances, characters", folder, files, read, check)
