"""A development set of head meshes from other sources, made from the ICT Face Model (issue 26).

The ICT neutral head (cm, y up, face towards +z) is written as a scanner or app would write it:
in every axis permutation and sign, in m / cm / mm / in, as PLY, OBJ (+ MTL + PNG texture) or
GLB (embedded PNG texture), with a painted texture (skin, red lips, dark brows, pupils and irises
on the eyeballs) or without colour; as a full head, a face-only crop, or a head with holes.
The files are made in a temporary folder by the tests and ``benchmarks/bench_remesh.py``; the
ICT data itself stays in ``../shared/data``.

``file = (head_mm @ T.T) / mm_per_unit`` with ``T`` a signed permutation matrix: the truth for
the orientation is ``T`` (the file's up axis is ``T @ (0, 1, 0)``, its forward ``T @ (0, 0, 1)``).
"""

from __future__ import annotations

import itertools
import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.datasets import dataset
from app.io.scans.load import UNITS_MM

#: face index ranges of the ICT model's geometries (UPSTREAM_README: polygon indices)
_FACE, _HEAD_NECK, _EYEBALLS = (0, 9230), (9230, 11144), (21496, 24692)


@dataclass
class DevHead:
    """An ICT head in mm, head frame: triangles, per-vertex colours, a UV layout and texture,
    and the 68 landmark positions."""

    vertices: np.ndarray
    tris: np.ndarray
    colors: np.ndarray       # (n, 3) uint8
    uv: np.ndarray           # (n, 2), v = 0 at the bottom
    texture: np.ndarray      # (h, w, 3) uint8
    landmarks: np.ndarray    # (68, 3) mm


def signed_permutations(proper_only: bool = False) -> list[np.ndarray]:
    """The 48 (or the 24 proper, det = +1) signed 3 x 3 permutation matrices."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            t = np.zeros((3, 3))
            t[list(perm), range(3)] = signs
            if proper_only and np.linalg.det(t) < 0:
                continue
            out.append(t)
    return out


def axis_name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


def ict_head(kind: str = "head", identity: int | None = None) -> DevHead | None:
    """The ICT neutral (or ``identity`` mode k at +2 sd) as ``kind`` "head" (face, head and
    neck, eyeballs), "face" (the face area and eyeballs only) or "holes" (the head with three
    holes: cheek, forehead, back of the head). None when the data is absent."""
    d = dataset("ict-facekit")
    if d is None:
        return None
    z = np.load(d / "ict_face_model_light.npz")
    v = z["neutral"].astype(np.float64) * 10.0
    if identity is not None:
        v = v + 20.0 * z["identity_deltas"][identity].astype(np.float64)
    faces = z["faces"].astype(np.int64)
    parts = [_FACE, _EYEBALLS] if kind == "face" else [_FACE, _HEAD_NECK, _EYEBALLS]
    f = np.concatenate([faces[a:b] for a, b in parts])
    tri = np.concatenate([f[:, [0, 1, 2]], f[(f[:, 3] >= 0) & (f[:, 3] != f[:, 2])][:, [0, 2, 3]]])
    lm = v[z["landmarks_multipie68"]]
    if kind == "holes":
        c = v[tri].mean(axis=1)
        drop = np.zeros(len(tri), dtype=bool)
        for centre, rad in ((lm[2] + [8.0, 5.0, 0.0], 12.0),           # right cheek
                            ((lm[19] + lm[24]) / 2 + [0, 35.0, -5.0], 14.0),   # forehead
                            (np.array([0.0, 40.0, -90.0]), 40.0)):      # back of the head
            drop |= np.linalg.norm(c - centre, axis=1) < rad
        tri = tri[~drop]
    used = np.unique(tri)
    remap = -np.ones(len(v), dtype=np.int64)
    remap[used] = np.arange(len(used))
    eyeball = np.zeros(len(v), dtype=bool)
    eyeball[np.unique(faces[_EYEBALLS[0]:_EYEBALLS[1]][:, :3])] = True
    vv, tt, eye = v[used], remap[tri], eyeball[used]
    col = _paint(vv, eye, lm)
    uv = _uv_layout(vv, eye)
    tex = _texture(uv, tt, col)
    return DevHead(vv, tt, col, uv, tex, lm)


def _paint(v: np.ndarray, eye: np.ndarray, lm: np.ndarray) -> np.ndarray:
    """Skin, lips inside the outer lip contour, brows along the brow landmarks, eyeballs with
    a dark pupil and a brown iris."""
    from matplotlib.path import Path as Polygon

    from app.model.remesh.scan import eyeball_colors

    col = np.tile(np.array([206.0, 160.0, 138.0]), (len(v), 1))
    col += 6.0 * np.sin(v[:, [0]] / 23.0) * np.cos(v[:, [1]] / 31.0)   # a little variation
    front = v[:, 2] > lm[:, 2].min() - 15.0
    lips = Polygon(lm[48:60, :2]).contains_points(v[:, :2]) & front & ~eye
    col[lips] = (172, 78, 82)
    for brow in (lm[17:22], lm[22:27]):
        seg = np.linspace(0, 1, 40)[:, None]
        pts = np.concatenate([a + seg * (b - a) for a, b in zip(brow[:-1], brow[1:],
                                                                strict=True)])
        dist = np.min(np.linalg.norm(v[:, None, :2] - pts[None, :, :2], axis=2), axis=1)
        band = (dist < 4.0) & front & ~eye & (np.abs(v[:, 2] - pts[:, 2].mean()) < 20.0)
        col[band] = (72, 52, 40)
    for side in (v[:, 0] > 0, v[:, 0] <= 0):
        m = eye & side
        if m.any():
            col[m] = eyeball_colors(v[m])
    return np.clip(np.rint(col), 0, 255).astype(np.uint8)


def _uv_layout(v: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """Skin: cylindrical (angle, height) in u 0..0.8; each eyeball: a front projection in its
    own corner of the atlas (u 0.8..1)."""
    uv = np.zeros((len(v), 2))
    s = ~eye
    ang = np.arctan2(v[s, 0], v[s, 2])
    y = v[s, 1]
    uv[s, 0] = 0.8 * (ang + np.pi) / (2 * np.pi)
    uv[s, 1] = (y - y.min()) / max(np.ptp(y), 1e-9)
    for k, side in enumerate((v[:, 0] > 0, v[:, 0] <= 0)):
        m = eye & side
        if not m.any():
            continue
        p = v[m] - v[m].mean(axis=0)
        rad = np.abs(p[:, :2]).max() + 1e-9
        uv[m, 0] = 0.9 + 0.09 * p[:, 0] / rad
        uv[m, 1] = 0.25 + 0.5 * k + 0.2 * p[:, 1] / rad
    return uv


def _texture(uv: np.ndarray, tris: np.ndarray, col: np.ndarray, size: int = 1024) -> np.ndarray:
    from app.model.remesh.fit import _raster_uv

    bary, tid = _raster_uv(uv, tris, size, size)
    img = np.full((size, size, 3), 128.0)
    hit = tid >= 0
    img[hit] = np.einsum("ij,ijk->ik", bary[hit], col[tris[tid[hit]]].astype(np.float64))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------- writers
def write_file(head: DevHead, path: Path, t: np.ndarray, unit: str, *, textured: bool,
               node_matrix: np.ndarray | None = None) -> Path:
    """Write ``head`` turned by ``t`` in ``unit`` as PLY / OBJ / GLB (by the suffix).

    ``textured``: PLY gets vertex colours, OBJ an MTL with ``map_Kd`` and a PNG, GLB an embedded
    PNG base-colour texture. ``node_matrix`` (GLB only): a (4, 4) node transform the reader must
    apply (the vertex data is then stored as ``inverse(node) @ file``)."""
    from app.export.character import png_bytes
    from app.io.scans.meshes import write_ply

    v = head.vertices @ t.T / UNITS_MM[unit]
    tris = head.tris if np.linalg.det(t) > 0 else head.tris[:, ::-1]   # keep faces outward
    suf = path.suffix.lower()
    if suf == ".ply":
        write_ply(path, v, np.column_stack([tris, tris[:, 2]]),
                  head.colors if textured else None)
    elif suf == ".obj":
        lines = []
        if textured:
            png = path.with_name(path.stem + "_albedo.png")
            png.write_bytes(png_bytes(head.texture))
            path.with_suffix(".mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd {png.name}\n")
            lines += [f"mtllib {path.with_suffix('.mtl').name}", "usemtl skin"]
        lines += [f"v {a:.6g} {b:.6g} {c:.6g}" for a, b, c in v]
        if textured:
            lines += [f"vt {a:.6f} {b:.6f}" for a, b in head.uv]
            lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in tris + 1]
        else:
            lines += [f"f {a} {b} {c}" for a, b, c in tris + 1]
        path.write_text("\n".join(lines) + "\n")
    elif suf == ".glb":
        if node_matrix is not None:
            inv = np.linalg.inv(node_matrix)
            v = v @ inv[:3, :3].T + inv[:3, 3]
        uv = np.column_stack([head.uv[:, 0], 1.0 - head.uv[:, 1]])   # glTF: v down
        path.write_bytes(_glb(v, tris, uv if textured else None,
                              png_bytes(head.texture) if textured else None, node_matrix))
    else:
        raise ValueError(f"unknown suffix {suf}")
    return path


def _glb(v, tris, uv, png, node_matrix) -> bytes:
    """A minimal GLB: one primitive (POSITION, TEXCOORD_0, indices), one node."""
    chunks, views, accessors = [], [], []

    def add(arr: np.ndarray, kind: str, ctype: int, target: int | None) -> int:
        off = sum(len(c) for c in chunks)
        raw = arr.tobytes()
        raw += b"\0" * (-len(raw) % 4)
        chunks.append(raw)
        view = {"buffer": 0, "byteOffset": off, "byteLength": arr.nbytes}
        if target:
            view["target"] = target
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr),
               "type": kind}
        if kind == "VEC3":
            acc["min"] = arr.min(axis=0).tolist()
            acc["max"] = arr.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    attrs = {"POSITION": add(v.astype("<f4"), "VEC3", 5126, 34962)}
    prim = {"attributes": attrs, "mode": 4}
    doc = {"asset": {"version": "2.0", "generator": "viseme-studio devset"}}
    if uv is not None:
        attrs["TEXCOORD_0"] = add(uv.astype("<f4"), "VEC2", 5126, 34962)
        off = sum(len(c) for c in chunks)
        chunks.append(png + b"\0" * (-len(png) % 4))
        views.append({"buffer": 0, "byteOffset": off, "byteLength": len(png)})
        doc["images"] = [{"bufferView": len(views) - 1, "mimeType": "image/png"}]
        doc["textures"] = [{"source": 0}]
        doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
        prim["material"] = 0
    prim["indices"] = add(tris.astype("<u4").ravel(), "SCALAR", 5125, 34963)
    node = {"mesh": 0}
    if node_matrix is not None:
        node["matrix"] = np.asarray(node_matrix, dtype=float).T.ravel().tolist()  # column-major
    doc.update(meshes=[{"primitives": [prim]}], nodes=[node], scenes=[{"nodes": [0]}], scene=0,
               accessors=accessors, bufferViews=views)
    blob = b"".join(chunks)
    doc["buffers"] = [{"byteLength": len(blob)}]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = (struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(blob), 0x004E4942) + blob)
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def orientation_right(t: np.ndarray, up: str, forward: str) -> bool:
    """Whether a guess (file axes ``up`` / ``forward``) matches the file made with ``t``."""
    return up == axis_name(t @ [0, 1, 0]) and forward == axis_name(t @ [0, 0, 1])
