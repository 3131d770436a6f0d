"""OBJ and PLY sequences: a folder of numbered mesh files, one per frame.

``export_clip(clip, "out/hello.obj")`` writes the folder ``out/hello/``::

    hello_00000.obj ... hello_00249.obj   one per frame (``mtllib hello.mtl``; objects ``skin``
                                          and one per part, quads kept, UVs on the skin)
    hello.mtl, hello_texture.png          materials and the skin texture, once
    sequence.json                         fps, the time of every file, the clip's timings

``.ply`` writes ``hello_00000.ply`` ... (binary little-endian PLY): one mesh per frame with the
skin's vertices first (so vertex ``i`` is template vertex ``i``), then the parts'; per-vertex
texture coordinates ``s, t`` and colours ``red, green, blue``; the texture file named in a
``comment TextureFile`` line (MeshLab's convention). Coordinates in mm, the template's axes.

The folder is written beside the target and renamed into place when complete, so an error or
a cancel leaves nothing half-written; an existing folder is replaced only if it is an earlier
sequence export (it holds ``sequence.json``).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.export._common import (
    MANIFEST,
    ExportError,
    atomic_folder,
    clip_summary,
    os_error,
    prepare_output,
    read_manifest,
    write_manifest,
)
from app.model.common.progress import ProgressFn, report
from app.model.head.interior import interior_shading

SKIN_COLOR = (0.87, 0.69, 0.60)


def sequence_folder(path: str | Path) -> Path:
    """The folder a sequence export of ``path`` (``NAME.obj`` / ``NAME.ply``) writes: ``NAME/``."""
    path = Path(path)
    return path.with_suffix("") if path.suffix.lower() in (".obj", ".ply") else path


def export_sequence(clip, path: str | Path, *, fmt: str = "obj", parts: bool = True,
                    progress: ProgressFn | None = None) -> Path:
    """Write one ``fmt`` (``"obj"`` or ``"ply"``) file per frame of ``clip`` into the folder
    :func:`sequence_folder` of ``path``; ``parts``: include eyes, teeth, gums and tongue.
    Returns the folder."""
    if fmt not in ("obj", "ply"):
        raise ExportError(path, f"unknown sequence format {fmt!r}; use obj or ply")
    folder = prepare_output(sequence_folder(path), folder=True)
    _check_same_format(folder, fmt)
    stem = folder.name
    t = clip.character
    part_names = [n for n, p in t.parts.items() if len(p.faces)] if parts else []
    digits = max(5, len(str(clip.n_frames - 1)))
    names = [f"{stem}_{i:0{digits}d}.{fmt}" for i in range(clip.n_frames)]
    try:
        with atomic_folder(folder) as tmp:
            texture_name = None
            if t.texture is not None:
                from PIL import Image

                texture_name = f"{stem}_texture.png"
                Image.fromarray(t.texture, "RGB").save(tmp / texture_name)
            if fmt == "obj":
                writer = _ObjWriter(t, part_names, f"{stem}.mtl")
                (tmp / f"{stem}.mtl").write_text(_mtl(t, part_names, texture_name),
                                                 encoding="utf-8")
            else:
                writer = _PlyWriter(t, part_names, texture_name)
            for i in range(clip.n_frames):
                (tmp / names[i]).write_bytes(writer.frame(clip.frame(i)))
                report(progress, (i + 1) / clip.n_frames, f"frame {i + 1}/{clip.n_frames}")
            summary = clip_summary(clip)
            summary.update(format=fmt, files=names, times_s=[float(x) for x in clip.times],
                           parts=part_names, texture=texture_name,
                           vertex_order="skin first (template order), then the parts in the "
                                        "order of 'parts'" if fmt == "ply" else None)
            write_manifest(tmp, summary)
    except OSError as err:
        raise os_error(folder, err) from None
    return folder


def _check_same_format(folder: Path, fmt: str) -> None:
    """An earlier export in ``folder`` may be replaced only by one of the same format."""
    manifest = folder / MANIFEST
    if not manifest.is_file():
        return
    try:
        old = read_manifest(folder)["format"]
    except InputFileError as err:
        raise ExportError(folder, f"holds an earlier export whose {MANIFEST} cannot be read "
                                  f"({err}); choose another name") from None
    if old != fmt:
        raise ExportError(folder, f"holds an earlier {old or 'unknown'} sequence export; "
                                  f"choose another name for the {fmt} sequence")


# --------------------------------------------------------------------------- OBJ
def _face_lines(faces: np.ndarray, offset: int, with_uv: bool) -> str:
    """OBJ ``f`` lines of (m, 4) quads (a repeated last index is a triangle), 1-based from
    ``offset``."""
    f = np.asarray(faces, dtype=np.int64) + offset + 1
    tri = f[:, 2] == f[:, 3]
    lines = []
    for row, is_tri in zip(f, tri):
        idx = row[:3] if is_tri else row
        lines.append("f " + " ".join(f"{k}/{k}" if with_uv else str(k) for k in idx))
    return "\n".join(lines) + "\n"


class _ObjWriter:
    def __init__(self, t, part_names: list[str], mtl_name: str):
        self.part_names = part_names
        self.n_skin = t.n_vertices
        head = [f"# Viseme Studio frame of {t.name}; units mm", f"mtllib {mtl_name}"]
        self.head = "\n".join(head) + "\n"
        uv = np.asarray(t.uv, dtype=np.float64)
        self.uv = "".join(f"vt {u:.6f} {v:.6f}\n" for u, v in uv)
        self.skin_faces = "o skin\nusemtl skin\n" + _face_lines(t.faces, 0, True)
        self.part_faces = []
        offset = t.n_vertices
        for name in part_names:
            p = t.parts[name]
            self.part_faces.append(f"o {name}\nusemtl {name}\n" + _face_lines(p.faces, offset,
                                                                            False))
            offset += len(p.vertices)

    @staticmethod
    def _vertices(v: np.ndarray) -> str:
        v = np.asarray(v, dtype=np.float64)
        return ("v %.4f %.4f %.4f\n" * len(v)) % tuple(v.ravel())

    def frame(self, frame: dict[str, np.ndarray]) -> bytes:
        parts = [self.head, self._vertices(frame["skin"])]
        parts += [self._vertices(frame[n]) for n in self.part_names]
        parts += [self.uv, self.skin_faces, *self.part_faces]
        return "".join(parts).encode("utf-8")


def _kd(rgb) -> str:
    return "Kd " + " ".join(f"{c:.4f}" for c in rgb)


def _mtl(t, part_names: list[str], texture_name: str | None) -> str:
    lines = ["# Viseme Studio materials", "newmtl skin", _kd(SKIN_COLOR),
             "Ka 0 0 0", "Ks 0.05 0.05 0.05", "d 1"]
    if texture_name:
        lines.append(f"map_Kd {texture_name}")
    for name in part_names:
        p = t.parts[name]
        lines += ["", f"newmtl {name}", _kd(p.color), "Ka 0 0 0",
                  "Ks 0.2 0.2 0.2", f"d {p.opacity:.3f}"]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- PLY
class _PlyWriter:
    def __init__(self, t, part_names: list[str], texture_name: str | None):
        self.part_names = part_names
        n = t.n_vertices + sum(len(t.parts[p].vertices) for p in part_names)
        uv = [np.asarray(t.uv, dtype=np.float32)]
        # vertex colours: the plain skin and part colours, with the inside of the mouth shaded
        # (app.model.head.interior)
        shading = interior_shading(t, SKIN_COLOR)
        rgb = [np.round(np.array(SKIN_COLOR) * shading.skin_plain * 255)]
        faces = [np.asarray(t.faces, dtype=np.int64)]
        offset = t.n_vertices
        for name in part_names:
            p = t.parts[name]
            k = len(p.vertices)
            uv.append(np.zeros((k, 2), np.float32))
            factor = shading.parts.get(name, np.ones((k, 3)))
            rgb.append(np.round(np.array(p.color) * factor * 255))
            faces.append(np.asarray(p.faces, dtype=np.int64) + offset)
            offset += k
        self.vdtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("s", "<f4"),
                                ("t", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
        self.vrec = np.zeros(n, dtype=self.vdtype)
        uvs = np.concatenate(uv)
        self.vrec["s"], self.vrec["t"] = uvs[:, 0], uvs[:, 1]
        cols = np.concatenate(rgb).astype(np.uint8)
        self.vrec["red"], self.vrec["green"], self.vrec["blue"] = cols.T
        f = np.concatenate(faces)
        tri = f[:, 2] == f[:, 3]
        out = bytearray()   # the faces never change: packed once, quads kept
        for row, is_tri in zip(f.tolist(), tri.tolist()):
            idx = row[:3] if is_tri else row
            out += struct.pack(f"<B{len(idx)}i", len(idx), *idx)
        self.face_bytes = bytes(out)
        header = ["ply", "format binary_little_endian 1.0",
                  f"comment Viseme Studio frame of {t.name}; units mm"]
        if texture_name:
            header.append(f"comment TextureFile {texture_name}")
        header += [f"element vertex {n}"]
        header += [f"property float {p}" for p in ("x", "y", "z", "s", "t")]
        header += [f"property uchar {c}" for c in ("red", "green", "blue")]
        header += [f"element face {len(f)}", "property list uchar int vertex_indices",
                   "end_header"]
        self.header = ("\n".join(header) + "\n").encode("ascii")

    def frame(self, frame: dict[str, np.ndarray]) -> bytes:
        v = np.concatenate([frame["skin"], *[frame[n] for n in self.part_names]])
        self.vrec["x"], self.vrec["y"], self.vrec["z"] = v.T.astype(np.float32)
        return self.header + self.vrec.tobytes() + self.face_bytes
