"""Export a character's neutral head as a static mesh: Wavefront OBJ (+ MTL + texture PNG) or
binary glTF 2.0 (GLB, texture embedded).

Both files hold the skin (with its UVs and texture) and every part as a separate object with its
display colour. (Performances go out through :mod:`app.export`; the GLB here uses its
builder and materials.) OBJ keeps the template's millimetres and quads; glTF is in metres (its unit by
specification), triangulated, with smooth vertex normals; the axes are glTF's as well (y up,
+z forward: the template already uses them). Every file is written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from app.io.atomic import atomic_write_bytes, atomic_write_text
from app.model.head.template import Template, quads_to_triangles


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


def write_glb(template: Template, path: str | Path, *, name: str = "character") -> Path:
    """Write a binary glTF 2.0 file of the neutral head: one mesh per object (the skin with
    TEXCOORD_0 and its texture embedded as PNG; the parts with their colours), positions in
    metres, smooth normals. Built with the exporters' :class:`GlbBuilder`, the same materials
    as a performance GLB."""
    import pygltflib as gl

    from app.export.glb import (
        M_PER_MM,
        SKIN_COLOR,
        _part_material,
        _skin_material,
        interior_colors,
    )
    from app.export.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder
    from app.model.common.normals import vertex_normals
    from app.model.head.interior import interior_shading

    path = Path(path)
    if path.suffix.lower() != ".glb":
        path = path.with_suffix(".glb")
    path.parent.mkdir(parents=True, exist_ok=True)
    t = template
    b = GlbBuilder()
    shading = interior_shading(t, SKIN_COLOR)
    nodes = []
    objects = [("skin", t.vertices, t.faces, None)] + [
        (n, p.vertices, p.faces, p) for n, p in t.parts.items()]
    for n, verts, faces, part in objects:
        tri = quads_to_triangles(faces)
        v = np.asarray(verts, dtype=np.float64)
        attrs = gl.Attributes(
            POSITION=b.accessor((v * M_PER_MM).astype(np.float32), gl.VEC3,
                                target=ARRAY_BUFFER, minmax=True, name=f"{n}_position"),
            NORMAL=b.accessor(vertex_normals(v, tri).astype(np.float32), gl.VEC3,
                              target=ARRAY_BUFFER, name=f"{n}_normal"))
        if part is None:
            uv = np.column_stack([t.uv[:, 0], 1.0 - t.uv[:, 1]]).astype(np.float32)  # v down
            attrs.TEXCOORD_0 = b.accessor(uv, gl.VEC2, target=ARRAY_BUFFER, name="skin_uv")
            material = _skin_material(b, t, True)
            attrs.COLOR_0 = interior_colors(b, shading.skin_shade if t.texture is not None
                                            else shading.skin_plain, "skin")
        else:
            material = _part_material(b, part)
            if n in shading.parts:
                attrs.COLOR_0 = interior_colors(b, shading.parts[n], n)
        index_type = np.uint16 if v.shape[0] < 65535 else np.uint32
        prim = gl.Primitive(attributes=attrs, material=material, mode=gl.TRIANGLES,
                            indices=b.accessor(tri.astype(index_type).ravel(), gl.SCALAR,
                                               target=ELEMENT_ARRAY_BUFFER,
                                               name=f"{n}_indices"))
        mesh = b.add("meshes", gl.Mesh(name=n, primitives=[prim]))
        nodes.append(b.add("nodes", gl.Node(name=n, mesh=mesh)))
    root = b.add("nodes", gl.Node(name=name, children=nodes))
    b.gltf.scenes = [gl.Scene(nodes=[root])]
    b.gltf.scene = 0
    atomic_write_bytes(path, b.to_bytes())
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


__all__ = ["export_character", "write_glb", "write_obj", "png_bytes"]
