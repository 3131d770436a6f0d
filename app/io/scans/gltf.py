"""Reading glTF 2.0 (``.gltf`` with its buffers beside it, or binary ``.glb``) head meshes:
every mesh instance of the default scene with its node transforms, texture coordinates with
``KHR_texture_transform``, the base-colour texture (embedded, in a buffer view or a file
beside) or vertex colours, and the plain colour of untextured materials.

:func:`read_gltf` is called by :func:`app.io.scans.meshes.read_mesh`, which checks the file
first and validates the mesh after; use that. Problems raise
:class:`app.errors.InputFileError` naming the file and field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.io.scans.meshes import MAX_ELEMENTS, MAX_MESH_BYTES, MeshData, decode_image, read_image


class _Node:
    """Attribute access to a glTF JSON object (``prim.attributes.POSITION``); a missing key is
    None, nested objects and lists of objects are wrapped too."""

    __slots__ = ("_d",)

    def __init__(self, d: dict):
        self._d = d

    def __getattr__(self, name: str):
        return _wrap(self._d.get(name))


def _wrap(v):
    if isinstance(v, dict):
        return _Node(v)
    if isinstance(v, list):
        return [_wrap(x) for x in v]
    return v


def _gltf_document(path: Path) -> tuple[dict, bytes | None]:
    """(the glTF JSON, the GLB's binary chunk or None) of a .glb or .gltf file, with the JSON
    limits of :mod:`app.guarded` (size, nesting, numbers)."""
    import struct

    from app.guarded import parse_json, read_regular_bytes

    raw = read_regular_bytes(path, "a glTF file", max_bytes=MAX_MESH_BYTES)
    blob = None
    if raw[:4] == b"glTF":
        if len(raw) < 20:
            raise InputFileError(path, "truncated GLB file (no chunks)")
        version, length = struct.unpack_from("<II", raw, 4)
        if version != 2:
            raise InputFileError(path, f"GLB version {version}: only glTF 2.0 is read")
        if length > len(raw) or length < 20:
            raise InputFileError(path, f"the GLB header declares {length} bytes, the file has "
                                       f"{len(raw)}: truncated or damaged")
        chunks, pos = [], 12
        while pos + 8 <= length:
            n, kind = struct.unpack_from("<II", raw, pos)
            if pos + 8 + n > length:
                raise InputFileError(path, f"a GLB chunk of {n} bytes runs past the end of the "
                                           f"file: truncated or damaged")
            chunks.append((kind, raw[pos + 8:pos + 8 + n]))
            pos += 8 + n + (-n % 4 if pos + 8 + n + (-n % 4) <= length else 0)
        if not chunks or chunks[0][0] != 0x4E4F534A:
            raise InputFileError(path, "the GLB's first chunk is not its JSON")
        text = chunks[0][1]
        blob = next((c for k, c in chunks[1:] if k == 0x004E4942), None)
    else:
        if path.suffix.lower() == ".glb":
            # a .glb starts with the bytes "glTF": this one is something else (text, another
            # format, renamed): say so and what to do, not that its JSON is broken
            raise InputFileError(path, "not a GLB file: a binary glTF starts with 'glTF' "
                                 f"(this one with {raw[:8]!r}); export the mesh again as glTF "
                                 "binary (.glb), or as .gltf, .obj or .ply")
        text = raw
    doc = parse_json(text, path)
    if not isinstance(doc, dict):
        raise InputFileError(path, "the glTF JSON is not an object")
    return doc, blob


def read_gltf(path: Path) -> MeshData:
    """The mesh of a .gltf or .glb file (file units and axes; see the module docstring)."""
    doc, blob = _gltf_document(path)
    g = _Node(doc)
    if not g.meshes or not isinstance(doc.get("meshes"), list):
        raise InputFileError(path, "the file holds no mesh", field="meshes")
    buffers: dict[int, bytes] = {}

    def item(what: str, i):
        """``doc[what][i]`` (wrapped), or InputFileError: a reference to nothing."""
        lst = doc.get(what)
        if not isinstance(lst, list) or type(i) is not int or not 0 <= i < len(lst) \
                or not isinstance(lst[i], dict):
            raise InputFileError(path, f"refers to {what} {str(i)[:20]}, which does not exist",
                                 field=what)
        return _Node(lst[i])

    def buffer_bytes(i: int) -> bytes:
        if i not in buffers:
            buffers[i] = _gltf_buffer(path, item("buffers", i), blob, i)
        return buffers[i]

    comp = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
    ncomp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}

    def accessor(i: int) -> np.ndarray:
        a = item("accessors", i)
        bv = item("bufferViews", a.bufferView)
        raw = buffer_bytes(bv.buffer)
        if a.componentType not in comp or a.type not in ncomp:
            raise InputFileError(path, f"accessor {i}: unknown component type "
                                       f"{str(a.componentType)[:20]} / {str(a.type)[:20]}",
                                 field="accessors")
        dt = np.dtype("<" + comp[a.componentType])
        k = ncomp[a.type]
        view0, view_len = int(bv.byteOffset or 0), int(bv.byteLength or 0)
        if view0 < 0 or view_len < 0 or view0 + view_len > len(raw):
            raise InputFileError(path, f"buffer view {a.bufferView} lies beyond its buffer: "
                                       f"truncated or damaged file", field="bufferViews")
        raw = memoryview(raw)[view0:view0 + view_len]
        start = int(a.byteOffset or 0)
        stride = bv.byteStride or dt.itemsize * k
        count = int(a.count)
        if count < 0 or count > MAX_ELEMENTS or stride < dt.itemsize * k or start < 0:
            raise InputFileError(path, f"accessor {i}: {count} items of stride {stride} from "
                                       f"byte {start}: damaged file", field="accessors")
        if count and start + (count - 1) * stride + dt.itemsize * k > len(raw):
            raise InputFileError(path, f"accessor {i} reads past the end of its buffer: "
                                       f"truncated or damaged file", field="accessors")
        arr = np.ndarray((count, k), dt, buffer=raw, offset=start,
                         strides=(stride, dt.itemsize))
        if a.normalized and dt.kind in "ui":
            arr = arr / float(np.iinfo(dt).max)
        return arr.astype(np.float64)

    verts, faces, uvs, cols, textured, fcols = [], [], [], [], [], []
    tex = None
    off = 0
    for mesh_index, world in _gltf_instances(doc, path):
        mesh = item("meshes", mesh_index)
        for prim in mesh.primitives or []:
            if prim.mode not in (None, 4):
                continue
            at = prim.attributes
            v = accessor(at.POSITION)
            if world is not None:
                v = v @ world[:3, :3].T + world[:3, 3]
            n = len(v)
            idx = accessor(prim.indices).astype(np.int64).ravel() if prim.indices is not None \
                else np.arange(n)
            t = idx.reshape(-1, 3) + off
            if world is not None and np.linalg.det(world[:3, :3]) < 0:
                t = t[:, ::-1]
            faces.append(np.column_stack([t, t[:, 2]]))
            verts.append(v)
            ptex = None
            factor = np.array([0.8, 0.8, 0.8])
            tref = None
            if prim.material is not None:
                mat = item("materials", prim.material)
                pbr = mat.pbrMetallicRoughness
                if pbr is not None and pbr.baseColorFactor is not None:
                    factor = np.asarray(pbr.baseColorFactor[:3], dtype=np.float64)
                tref = _base_color_ref(mat)
                if tex is None and tref is not None:
                    ptex = _gltf_texture(g, tref, buffer_bytes, path)
                    tex = ptex
                elif tref is not None and tex is not None:
                    ptex = tex
            set_k = int(tref.texCoord or 0) if tref is not None and type(tref.texCoord) is int \
                else 0
            uv_acc = getattr(at, f"TEXCOORD_{set_k}") if set_k < 8 else None
            puv = accessor(uv_acc)[:, :2] if uv_acc is not None else np.zeros((n, 2))
            if tref is not None and uv_acc is not None:
                puv = _texture_transform(puv, tref)
            uvs.append(puv)
            vc = (accessor(at.COLOR_0)[:, :3] * 255.0 if at.COLOR_0 is not None
                  else np.full((n, 3), np.nan))
            cols.append(vc)
            off += n
            is_tex = ptex is not None and uv_acc is not None
            textured.append(np.full(len(t), is_tex))
            fc = (np.nanmean(vc[t - off + n], axis=1) if np.isfinite(vc).all()
                  else np.tile(factor * 255.0, (len(t), 1)))
            fcols.append(fc)
    if not verts:
        raise InputFileError(path, "no triangle primitives", field="meshes")
    m = MeshData(np.vstack(verts), np.vstack(faces).astype(np.int64), uv_origin="top")
    uv = np.vstack(uvs)
    c = np.vstack(cols)
    tx = np.concatenate(textured)
    if tex is not None and tx.any():
        m.texture, m.uv = tex, uv
        if not tx.all():
            m.textured = tx
    if np.isfinite(c).all():
        m.vertex_colors = np.clip(np.rint(c), 0, 255).astype(np.uint8)
    m.face_colors = np.clip(np.rint(np.vstack(fcols)), 0, 255).astype(np.uint8)
    return m


def _base_color_ref(mat):
    """A material's base-colour texture reference (``{index, texCoord, extensions}``): the
    metallic-roughness ``baseColorTexture`` or, in files written with the older
    specular-glossiness extension, its ``diffuseTexture``; None when untextured."""
    try:
        pbr = mat.pbrMetallicRoughness
        if pbr is not None and pbr.baseColorTexture is not None:
            return pbr.baseColorTexture
        ext = mat.extensions
        sg = ext.KHR_materials_pbrSpecularGlossiness if ext is not None else None
        if sg is not None and sg.diffuseTexture is not None:
            return sg.diffuseTexture
    except AttributeError:   # a damaged material (a list where an object belongs): untextured
        return None
    return None


def _texture_transform(uv: np.ndarray, ref) -> np.ndarray:
    """Texture coordinates through a ``KHR_texture_transform`` (offset, rotation, scale) of
    the texture reference, if it has one."""
    try:
        ext = ref.extensions
        tt = ext.KHR_texture_transform if ext is not None else None
        if tt is None:
            return uv
        off = np.asarray(tt.offset if tt.offset is not None else (0.0, 0.0), dtype=np.float64)
        sc = np.asarray(tt.scale if tt.scale is not None else (1.0, 1.0), dtype=np.float64)
        rot = float(tt.rotation or 0.0)
    except (AttributeError, TypeError, ValueError):
        return uv
    if off.shape != (2,) or sc.shape != (2,) or not np.all(np.isfinite(np.r_[off, sc, rot])):
        return uv
    c, s = np.cos(rot), np.sin(rot)
    u, v = uv[:, 0] * sc[0], uv[:, 1] * sc[1]
    return np.column_stack([c * u + s * v + off[0], -s * u + c * v + off[1]])


def _node_matrix(node: dict) -> np.ndarray:
    """A glTF node's local (4, 4) transform: ``matrix`` (column-major) or T * R * S."""
    m = node.get("matrix")
    if m is not None:
        a = np.asarray(m, dtype=np.float64)
        if a.shape != (16,) or not np.all(np.isfinite(a)):
            raise ValueError("a node matrix must be 16 finite numbers")
        return a.reshape(4, 4).T
    out = np.eye(4)
    t = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64)
    q = np.asarray(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64)
    sc = np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,) or sc.shape != (3,) \
            or not np.all(np.isfinite(np.r_[t, q, sc])):
        raise ValueError("a node's translation, rotation or scale is not 3, 4, 3 numbers")
    x, y, z, w = q / max(np.linalg.norm(q), 1e-12)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    out[:3, :3] = r * sc[None, :]
    out[:3, 3] = t
    return out


def _gltf_instances(doc: dict, path: Path) -> list[tuple[int, np.ndarray | None]]:
    """(mesh index, world transform) of every mesh the default scene shows, the node
    transforms applied as a viewer would (a file made in a Z-up app usually carries its turn to
    Y-up, and often a scale, in a root node). A file without nodes: every mesh, untransformed."""
    nodes = doc.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        return [(k, None) for k in range(len(doc["meshes"]))]
    scenes = doc.get("scenes")
    scene = doc.get("scene", 0)
    roots = None
    if isinstance(scenes, list) and scenes and type(scene) is int and 0 <= scene < len(scenes) \
            and isinstance(scenes[scene], dict):
        roots = scenes[scene].get("nodes")
    if not isinstance(roots, list):               # no scene: the nodes nobody parents
        kids = {c for n in nodes if isinstance(n, dict)
                for c in (n.get("children") or []) if type(c) is int}
        roots = [k for k in range(len(nodes)) if k not in kids]
    out: list[tuple[int, np.ndarray | None]] = []
    stack = [(r, np.eye(4), 0) for r in reversed(roots) if type(r) is int]   # in file order
    seen = 0
    while stack:
        k, parent, depth = stack.pop()
        seen += 1
        if not 0 <= k < len(nodes) or not isinstance(nodes[k], dict) or depth > 64 \
                or seen > 100_000:
            raise InputFileError(path, f"node {str(k)[:20]}: missing, or the node tree is "
                                       f"cyclic or too deep", field="nodes")
        node = nodes[k]
        try:
            world = parent @ _node_matrix(node)
        except (TypeError, ValueError) as err:
            raise InputFileError(path, f"node {k}: {err}", field="nodes") from None
        mesh = node.get("mesh")
        if type(mesh) is int:
            out.append((mesh, None if np.allclose(world, np.eye(4)) else world))
        kids = node.get("children") or []
        for c in reversed(kids if isinstance(kids, list) else []):
            stack.append((c, world, depth + 1))
    if not out:                                   # nodes without meshes: read the meshes
        return [(k, None) for k in range(len(doc["meshes"]))]
    return out


def _gltf_texture(g, ref, buffer_bytes, path: Path) -> np.ndarray | None:
    """The image of a texture reference, or None (missing, damaged: read untextured)."""
    try:
        img = g.images[g.textures[ref.index].source]
        if img.bufferView is not None:
            bv = g.bufferViews[img.bufferView]
            raw = buffer_bytes(bv.buffer)[(bv.byteOffset or 0):(bv.byteOffset or 0) + bv.byteLength]
            return decode_image(bytes(raw))
        if img.uri:
            if img.uri.startswith("data:"):
                import base64

                return decode_image(base64.b64decode(img.uri.split(",", 1)[1]))
            rel = Path(img.uri)
            if rel.is_absolute() or ".." in rel.parts or "\x00" in img.uri:
                return None
            return read_image(path.parent / rel, path)
    except Exception:  # a damaged image reference: the mesh is read untextured
        return None
    return None


def _gltf_buffer(path: Path, b, blob: bytes | None, i: int) -> bytes:
    """The bytes of glTF buffer ``i``: the GLB's own chunk, a data: URI, or a regular file in
    the glTF's folder (at most MAX_MESH_BYTES; no absolute paths, no '..')."""
    import base64
    import binascii
    from urllib.parse import unquote

    from app.guarded import read_regular_bytes

    if b.uri is None:
        return blob or b""
    uri = str(b.uri)
    if uri.startswith("data:"):
        if "," not in uri:
            raise InputFileError(path, f"buffer {i}: a data URI without data", field="buffers")
        try:
            return base64.b64decode(uri.split(",", 1)[1], validate=False)
        except (binascii.Error, ValueError):
            raise InputFileError(path, f"buffer {i}: damaged base64 data",
                                 field="buffers") from None
    rel = Path(unquote(uri))
    if rel.is_absolute() or ".." in rel.parts or "\x00" in uri or ":" in uri.split("/")[0]:
        raise InputFileError(path, f"buffer {i}: {uri[:60]!r} is not a file beside the glTF",
                             field="buffers")
    return read_regular_bytes(path.parent / rel, "a glTF buffer", max_bytes=MAX_MESH_BYTES)
