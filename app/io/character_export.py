"""Export a character's neutral head as a static mesh: Wavefront OBJ (+ MTL + texture PNG) or
binary glTF 2.0 (GLB, texture embedded).

Both files hold the skin (with its UVs and texture) and every part as a separate object with its
display colour. OBJ keeps the template's millimetres and quads; glTF is in metres (its unit by
specification), triangulated, with smooth vertex normals; the axes are glTF's as well (y up,
+z forward: the template already uses them). Every file is written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from app.io.atomic import atomic_write_bytes, atomic_write_text
from app.model.template import Template, quads_to_triangles


def png_bytes(image: np.ndarray) -> bytes:
    """(h, w, 3) uint8 image encoded as PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8), "RGB").save(buf, format="PNG")
    return buf.getvalue()


def _face_lines(faces: np.ndarray, offset: int, with_uv: bool) -> list[str]:
    out = []
    for f in np.asarray(faces, dtype=np.int64) + offset + 1:
        idx = [f[0], f[1], f[2]] if f[2] == f[3] else list(f)
        out.append("f " + " ".join(f"{i}/{i}" if with_uv else str(i) for i in idx))
    return out


def write_obj(template: Template, path: str | Path, *, name: str = "character") -> list[Path]:
    """Write ``path`` (.obj), a sibling ``.mtl`` and, with a texture, a ``_texture.png``.
    Returns the written paths. Vertex positions in mm; the skin comes first (vertex i of the OBJ
    is skin vertex i), then the parts."""
    path = Path(path)
    if path.suffix.lower() != ".obj":
        path = path.with_suffix(".obj")
    path.parent.mkdir(parents=True, exist_ok=True)
    mtl = path.with_suffix(".mtl")
    tex = path.with_name(path.stem + "_texture.png")
    t = template
    written = []
    lines = [f"# {name}: Viseme Studio character, units mm, x left, y up, z forward",
             f"mtllib {mtl.name}", "o skin"]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in t.vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in t.uv]
    lines.append("usemtl skin")
    lines += _face_lines(t.faces, 0, True)
    offset = t.n_vertices
    mtl_lines = ["newmtl skin", "Kd 1.0 1.0 1.0" if t.texture is not None else
                 "Kd 0.87 0.69 0.60", "Ka 0 0 0", "Ks 0.05 0.05 0.05", "illum 2"]
    if t.texture is not None:
        mtl_lines.append(f"map_Kd {tex.name}")
    for n, p in t.parts.items():
        lines.append(f"o {n}")
        lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in p.vertices]
        lines.append(f"usemtl part_{n}")
        lines += _face_lines(p.faces, offset, False)
        offset += p.vertices.shape[0]
        mtl_lines += ["", f"newmtl part_{n}", "Kd {:.4f} {:.4f} {:.4f}".format(*p.color),
                      f"d {p.opacity:.3f}", "illum 2"]
    if t.texture is not None:
        atomic_write_bytes(tex, png_bytes(t.texture))
        written.append(tex)
    atomic_write_text(mtl, "\n".join(mtl_lines) + "\n")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return [path, mtl, *written]


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals of a triangle mesh (+z for unused vertices)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, t[:, k], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.where(norm > 1e-12, out / np.maximum(norm, 1e-12), np.array([0.0, 0.0, 1.0]))
    return out


def write_glb(template: Template, path: str | Path, *, name: str = "character") -> Path:
    """Write a binary glTF 2.0 file: one mesh per object (skin with TEXCOORD_0 and an embedded
    PNG base-colour texture; parts with their colours), positions in metres."""
    import pygltflib as g

    path = Path(path)
    if path.suffix.lower() != ".glb":
        path = path.with_suffix(".glb")
    path.parent.mkdir(parents=True, exist_ok=True)
    t = template
    blob = bytearray()
    views, accessors, meshes, nodes, materials = [], [], [], [], []

    def add_view(data: bytes, target: int | None) -> int:
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data),
                                  target=target))
        blob.extend(data)
        return len(views) - 1

    def add_accessor(arr: np.ndarray, kind: str, target: int | None, minmax: bool = False) -> int:
        comp = g.UNSIGNED_INT if arr.dtype == np.uint32 else g.FLOAT
        view = add_view(np.ascontiguousarray(arr).tobytes(), target)
        acc = g.Accessor(bufferView=view, componentType=comp, count=int(arr.shape[0]), type=kind)
        if minmax:
            acc.min = [float(x) for x in arr.min(axis=0)]
            acc.max = [float(x) for x in arr.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    images, textures, samplers = [], [], []
    if t.texture is not None:
        img_view = add_view(png_bytes(t.texture), None)
        images.append(g.Image(bufferView=img_view, mimeType="image/png"))
        samplers.append(g.Sampler(magFilter=9729, minFilter=9987, wrapS=33071, wrapT=33071))
        textures.append(g.Texture(source=0, sampler=0))
        skin_mat = g.Material(name="skin", pbrMetallicRoughness=g.PbrMetallicRoughness(
            baseColorTexture=g.TextureInfo(index=0), metallicFactor=0.0, roughnessFactor=0.7))
    else:
        skin_mat = g.Material(name="skin", pbrMetallicRoughness=g.PbrMetallicRoughness(
            baseColorFactor=[0.87, 0.69, 0.60, 1.0], metallicFactor=0.0, roughnessFactor=0.7))
    materials.append(skin_mat)

    objects = [("skin", t.vertices, t.faces, None, 1.0)] + [
        (n, p.vertices, p.faces, p.color, p.opacity) for n, p in t.parts.items()]
    for n, verts, faces, color, opacity in objects:
        tri = quads_to_triangles(faces)
        pos = (np.asarray(verts, dtype=np.float64) / 1000.0).astype(np.float32)
        nrm = vertex_normals(verts, tri).astype(np.float32)
        attrs = g.Attributes(POSITION=add_accessor(pos, "VEC3", g.ARRAY_BUFFER, True),
                             NORMAL=add_accessor(nrm, "VEC3", g.ARRAY_BUFFER))
        if n == "skin":
            uv = np.asarray(t.uv, dtype=np.float32).copy()
            uv[:, 1] = 1.0 - uv[:, 1]                    # glTF: v grows downwards
            attrs.TEXCOORD_0 = add_accessor(uv, "VEC2", g.ARRAY_BUFFER)
            mat = 0
        else:
            materials.append(g.Material(
                name=n, alphaMode="BLEND" if opacity < 1.0 else "OPAQUE",
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=[*map(float, color), float(opacity)], metallicFactor=0.0,
                    roughnessFactor=0.5)))
            mat = len(materials) - 1
        idx = add_accessor(tri.reshape(-1).astype(np.uint32), "SCALAR", g.ELEMENT_ARRAY_BUFFER)
        meshes.append(g.Mesh(name=n, primitives=[g.Primitive(attributes=attrs, indices=idx,
                                                             material=mat)]))
        nodes.append(g.Node(name=n, mesh=len(meshes) - 1))
    root = g.Node(name=name, children=list(range(len(nodes))))
    nodes.append(root)
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="Viseme Studio"),
                   scene=0, scenes=[g.Scene(nodes=[len(nodes) - 1])], nodes=nodes,
                   meshes=meshes, materials=materials, accessors=accessors, bufferViews=views,
                   buffers=[g.Buffer(byteLength=len(blob))], images=images or None,
                   textures=textures or None, samplers=samplers or None)
    gltf.set_binary_blob(bytes(blob))
    data = b"".join(gltf.save_to_bytes())
    atomic_write_bytes(path, data)
    return path


def export_character(template: Template, path: str | Path, *, name: str = "character"
                     ) -> list[Path]:
    """Write ``path`` as OBJ (+ MTL + PNG) or GLB, chosen by its suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".glb":
        return [write_glb(template, path, name=name)]
    if suffix == ".obj":
        return write_obj(template, path, name=name)
    from app.errors import UserError

    raise UserError(f"{path}: export to .obj (with .mtl and a texture PNG) or .glb")


__all__ = ["export_character", "write_glb", "write_obj", "png_bytes", "vertex_normals"]
