"""Reading head meshes as scanning and photogrammetry apps write them: OBJ (+ MTL texture), PLY
(ASCII or binary, vertex colours, optional texture coordinates) and glTF 2.0 / GLB (base-colour
texture or vertex colours).

:func:`read_mesh` returns a :class:`MeshData` in the file's own units and axes; the Remesh
importer (:mod:`app.io.scan_import`) works out units and orientation. Problems raise
:class:`app.errors.InputFileError` naming the file (and the line or field).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError

MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb")


@dataclass
class MeshData:
    """A triangle/quad mesh as read from a file (file units and axes).

    ``vertices`` (n, 3) float64; ``faces`` (m, 3) or (m, 4) int64 (a triangle in a quad array
    repeats its last index); ``uv`` (n, 2) per vertex or (q, 2) indexed by ``face_uv`` (m, 3|4);
    ``texture`` (h, w, 3) uint8 or None; ``vertex_colors`` (n, 3) uint8 or None; ``uv_origin``
    "bottom" (OBJ, PLY) or "top" (glTF); ``textured`` (m,) bool, faces whose material uses the
    texture (None: all of them when there is a texture), ``face_colors`` (m, 3) uint8, the plain
    material colour of the other faces (eyes, teeth ... in a character file).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    face_uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    uv_origin: str = "bottom"
    textured: np.ndarray | None = None
    face_colors: np.ndarray | None = None
    source: str = ""
    notes: list[str] = field(default_factory=list)


def read_mesh(path: str | Path) -> MeshData:
    """Read an OBJ, PLY, glTF or GLB file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such file")
    suf = path.suffix.lower()
    if suf == ".obj":
        m = _read_obj(path)
    elif suf == ".ply":
        m = _read_ply(path)
    elif suf in (".gltf", ".glb"):
        m = _read_gltf(path)
    else:
        raise InputFileError(path, f"not a mesh file this program reads (use one of "
                                   f"{', '.join(MESH_SUFFIXES)})")
    m.source = str(path)
    _validate(m, path)
    return m


def _validate(m: MeshData, path: Path) -> None:
    v, f = m.vertices, m.faces
    if len(v) == 0 or len(f) == 0:
        raise InputFileError(path, "the mesh is empty (no vertices or no faces)")
    if not np.all(np.isfinite(v)):
        raise InputFileError(path, "vertex positions contain NaN or infinite values")
    if f.min() < 0 or f.max() >= len(v):
        raise InputFileError(path, f"face indices out of range 0..{len(v) - 1}")
    if np.ptp(v, axis=0).max() <= 0:
        raise InputFileError(path, "all vertices coincide")


def _read_image(path: Path, where: Path) -> np.ndarray | None:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (OSError, ValueError):
        return None


# --------------------------------------------------------------------------------------- OBJ
def _read_obj(path: Path) -> MeshData:
    verts, cols, uvs, faces, fuv, fmat = [], [], [], [], [], []
    mtllib, material = None, ""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputFileError(path, f"cannot read ({err.strerror})") from None
    for ln, line in enumerate(text.splitlines(), 1):
        if not line or line[0] == "#":
            continue
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        try:
            if tag == "v":
                verts.append([float(x) for x in parts[1:4]])
                if len(parts) >= 7:
                    cols.append([float(x) for x in parts[4:7]])
            elif tag == "vt":
                uvs.append([float(x) for x in parts[1:3]])
            elif tag == "f":
                idx, tix = [], []
                for c in parts[1:]:
                    s = c.split("/")
                    i = int(s[0])
                    idx.append(i - 1 if i > 0 else len(verts) + i)
                    if len(s) > 1 and s[1]:
                        t = int(s[1])
                        tix.append(t - 1 if t > 0 else len(uvs) + t)
                if len(idx) < 3:
                    raise ValueError("a face needs three vertices")
                # fan-triangulate polygons with more than four corners
                for k in range(1, len(idx) - 1, 2 if len(idx) == 4 else 1):
                    fmat.append(material)
                    if len(idx) == 4:
                        faces.append(idx)
                        fuv.append(tix if len(tix) == 4 else None)
                        break
                    faces.append([idx[0], idx[k], idx[k + 1], idx[k + 1]])
                    fuv.append([tix[0], tix[k], tix[k + 1], tix[k + 1]]
                               if len(tix) == len(idx) else None)
            elif tag == "usemtl":
                material = line.split(None, 1)[1].strip() if len(parts) > 1 else ""
            elif tag == "mtllib" and len(parts) > 1:
                mtllib = line.split(None, 1)[1].strip()
        except (ValueError, IndexError) as err:
            raise InputFileError(path, f"line {ln}: cannot read {tag!r} ({err})") from None
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 4) if faces else np.zeros((0, 4), np.int64)
    m = MeshData(v, f)
    mats = _read_mtl(path.parent / mtllib) if mtllib else {}
    if mtllib and not mats:
        m.notes.append(f"material file {mtllib} not found or empty: untextured")
    tex_name = next((mt["map_Kd"] for mt in mats.values() if mt.get("map_Kd")), None)
    if tex_name:
        m.texture = _read_image(path.parent / tex_name, path)
        if m.texture is None:
            m.notes.append(f"texture {tex_name} not found or unreadable: untextured")
    has_uv = np.array([x is not None for x in fuv], dtype=bool)
    textured = has_uv & np.array([bool(mats.get(n, {}).get("map_Kd")) or not mats
                                  for n in fmat], dtype=bool)
    if m.texture is not None and uvs and textured.any():
        m.uv = np.asarray(uvs, dtype=np.float64)
        m.face_uv = np.asarray([x if x is not None else [0, 0, 0, 0] for x in fuv],
                               dtype=np.int64).reshape(-1, 4)
        if m.face_uv.max() >= len(m.uv) or m.face_uv.min() < 0:
            raise InputFileError(path, "texture coordinate indices out of range")
        if not textured.all():
            m.textured = textured
    else:
        m.texture = None
    if mats:
        kd = np.array([mats.get(n, {}).get("Kd", (0.8, 0.8, 0.8)) for n in fmat]).reshape(-1, 3)
        m.face_colors = np.clip(np.rint(kd * 255.0), 0, 255).astype(np.uint8)
    if len(cols) == len(verts) and cols:
        c = np.asarray(cols)
        m.vertex_colors = np.clip(np.rint(c * (255.0 if c.max() <= 1.0 else 1.0)), 0,
                                  255).astype(np.uint8)
    return m


def _read_mtl(mtl: Path) -> dict[str, dict]:
    """Material name -> {"Kd": (r, g, b) in 0..1, "map_Kd": file name or None}."""
    if not mtl.is_file():
        return {}
    mats: dict[str, dict] = {}
    cur = None
    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
        p = line.strip().split()
        if not p:
            continue
        key = p[0].lower()
        if key == "newmtl":
            cur = mats.setdefault(line.strip().split(None, 1)[1] if len(p) > 1 else "", {})
        elif cur is not None and key == "kd" and len(p) >= 4:
            try:
                cur["Kd"] = tuple(float(x) for x in p[1:4])
            except ValueError:
                pass
        elif cur is not None and key == "map_kd" and len(p) >= 2:
            cur["map_Kd"] = p[-1]
    return mats


# --------------------------------------------------------------------------------------- PLY
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _read_ply(path: Path) -> MeshData:
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise InputFileError(path, "not a PLY file (no 'ply' ... 'end_header' header)")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = data[nl + 1:]
    fmt, elements = None, []
    for line in header:
        p = line.split()
        if not p:
            continue
        if p[0] == "format":
            fmt = p[1]
        elif p[0] == "element":
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property" and elements:
            if p[1] == "list":
                elements[-1][2].append((p[4], "list", _PLY_TYPES.get(p[2]), _PLY_TYPES.get(p[3])))
            else:
                elements[-1][2].append((p[2], _PLY_TYPES.get(p[1]), None, None))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputFileError(path, f"unknown PLY format {fmt!r}", field="format")
    out: dict[str, dict[str, np.ndarray]] = {}
    if fmt == "ascii":
        tokens = body.decode("ascii", errors="replace").split()
        pos = 0
        for name, count, props in elements:
            cols: dict[str, list] = {p[0]: [] for p in props}
            for _ in range(count):
                for pname, typ, _ct, _it in props:
                    if typ == "list":
                        n = int(tokens[pos])
                        cols[pname].append([float(x) for x in tokens[pos + 1:pos + 1 + n]])
                        pos += 1 + n
                    else:
                        cols[pname].append(float(tokens[pos]))
                        pos += 1
            out[name] = {k: np.asarray(v, dtype=object if v and isinstance(v[0], list)
                                        else np.float64) for k, v in cols.items()}
    else:
        bo = "<" if fmt == "binary_little_endian" else ">"
        pos = 0
        for name, count, props in elements:
            if all(p[1] != "list" for p in props):
                dt = np.dtype([(p[0], bo + p[1]) for p in props])
                arr = np.frombuffer(body, dtype=dt, count=count, offset=pos)
                pos += dt.itemsize * count
                out[name] = {p[0]: arr[p[0]].astype(np.float64) for p in props}
                continue
            cols = {p[0]: [] for p in props}
            for _ in range(count):
                for pname, typ, ct, it in props:
                    if typ == "list":
                        n = int(np.frombuffer(body, bo + ct, 1, pos)[0])
                        pos += np.dtype(ct).itemsize
                        cols[pname].append(np.frombuffer(body, bo + it, n, pos).tolist())
                        pos += np.dtype(it).itemsize * n
                    else:
                        cols[pname].append(float(np.frombuffer(body, bo + typ, 1, pos)[0]))
                        pos += np.dtype(typ).itemsize
            out[name] = {k: np.asarray(v, dtype=object if v and isinstance(v[0], list)
                                        else np.float64) for k, v in cols.items()}
    vx = out.get("vertex")
    if vx is None or not all(k in vx for k in "xyz"):
        raise InputFileError(path, "no vertex element with x, y, z", field="vertex")
    v = np.column_stack([vx["x"], vx["y"], vx["z"]]).astype(np.float64)
    faces = []
    fe = out.get("face", {})
    lists = fe.get("vertex_indices", fe.get("vertex_index"))
    if lists is not None:
        for poly in lists:
            poly = [int(i) for i in poly]
            if len(poly) == 3:
                faces.append(poly + [poly[2]])
            elif len(poly) == 4:
                faces.append(poly)
            else:
                for k in range(1, len(poly) - 1):
                    faces.append([poly[0], poly[k], poly[k + 1], poly[k + 1]])
    m = MeshData(v, np.asarray(faces, dtype=np.int64).reshape(-1, 4))
    names = [("red", "green", "blue"), ("r", "g", "b")]
    for rn, gn, bn in names:
        if rn in vx and gn in vx and bn in vx:
            c = np.column_stack([vx[rn], vx[gn], vx[bn]])
            if c.max() <= 1.0:
                c = c * 255.0
            m.vertex_colors = np.clip(np.rint(c), 0, 255).astype(np.uint8)
            break
    for un, vn in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if un in vx and vn in vx:
            m.uv = np.column_stack([vx[un], vx[vn]])
            break
    return m


# --------------------------------------------------------------------------------------- glTF
def _read_gltf(path: Path) -> MeshData:
    import pygltflib

    try:
        g = pygltflib.GLTF2().load(str(path))
    except Exception as err:  # pygltflib raises many kinds on broken files
        raise InputFileError(path, f"not a readable glTF file ({err})") from None
    if g is None or not g.meshes:
        raise InputFileError(path, "the file holds no mesh", field="meshes")
    blob = g.binary_blob() if path.suffix.lower() == ".glb" else None

    def buffer_bytes(i: int) -> bytes:
        b = g.buffers[i]
        if b.uri is None:
            return blob or b""
        if b.uri.startswith("data:"):
            import base64

            return base64.b64decode(b.uri.split(",", 1)[1])
        return (path.parent / b.uri).read_bytes()

    comp = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
    ncomp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}

    def accessor(i: int) -> np.ndarray:
        a = g.accessors[i]
        bv = g.bufferViews[a.bufferView]
        raw = buffer_bytes(bv.buffer)
        dt = np.dtype("<" + comp[a.componentType])
        k = ncomp[a.type]
        start = (bv.byteOffset or 0) + (a.byteOffset or 0)
        stride = bv.byteStride or dt.itemsize * k
        if stride == dt.itemsize * k:
            arr = np.frombuffer(raw, dt, a.count * k, start).reshape(a.count, k)
        else:
            rows = [np.frombuffer(raw, dt, k, start + j * stride) for j in range(a.count)]
            arr = np.array(rows)
        if a.normalized and dt.kind in "ui":
            arr = arr / float(np.iinfo(dt).max)
        return arr.astype(np.float64)

    verts, faces, uvs, cols, textured, fcols = [], [], [], [], [], []
    tex = None
    off = 0
    for mesh in g.meshes:
        for prim in mesh.primitives:
            if prim.mode not in (None, 4):
                continue
            at = prim.attributes
            v = accessor(at.POSITION)
            n = len(v)
            idx = accessor(prim.indices).astype(np.int64).ravel() if prim.indices is not None \
                else np.arange(n)
            t = idx.reshape(-1, 3) + off
            faces.append(np.column_stack([t, t[:, 2]]))
            verts.append(v)
            uvs.append(accessor(at.TEXCOORD_0)[:, :2] if at.TEXCOORD_0 is not None
                       else np.zeros((n, 2)))
            vc = (accessor(at.COLOR_0)[:, :3] * 255.0 if at.COLOR_0 is not None
                  else np.full((n, 3), np.nan))
            cols.append(vc)
            off += n
            ptex = None
            factor = np.array([0.8, 0.8, 0.8])
            if prim.material is not None:
                pbr = g.materials[prim.material].pbrMetallicRoughness
                if pbr is not None and pbr.baseColorFactor is not None:
                    factor = np.asarray(pbr.baseColorFactor[:3], dtype=np.float64)
                if tex is None:
                    ptex = _gltf_texture(g, prim.material, buffer_bytes, path)
                    tex = ptex
                elif pbr is not None and pbr.baseColorTexture is not None:
                    ptex = tex
            is_tex = ptex is not None and at.TEXCOORD_0 is not None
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


def _gltf_texture(g, material_index: int, buffer_bytes, path: Path) -> np.ndarray | None:
    import io

    from PIL import Image

    mat = g.materials[material_index]
    pbr = mat.pbrMetallicRoughness
    if pbr is None or pbr.baseColorTexture is None:
        return None
    img = g.images[g.textures[pbr.baseColorTexture.index].source]
    try:
        if img.bufferView is not None:
            bv = g.bufferViews[img.bufferView]
            raw = buffer_bytes(bv.buffer)[(bv.byteOffset or 0):(bv.byteOffset or 0) + bv.byteLength]
            with Image.open(io.BytesIO(raw)) as im:
                return np.asarray(im.convert("RGB"), dtype=np.uint8)
        if img.uri:
            if img.uri.startswith("data:"):
                import base64

                raw = base64.b64decode(img.uri.split(",", 1)[1])
                with Image.open(io.BytesIO(raw)) as im:
                    return np.asarray(im.convert("RGB"), dtype=np.uint8)
            return _read_image(path.parent / img.uri, path)
    except (OSError, ValueError):
        return None
    return None


# --------------------------------------------------------------------------------------- writing
def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
              vertex_colors: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY of (n, 3) ``vertices``, (m, 3|4) ``faces`` (a quad repeating its
    last index is written as a triangle) and optional (n, 3) uint8 colours; atomic."""
    from app.io.atomic import atomic_write_bytes

    v = np.asarray(vertices, dtype="<f4")
    f = np.asarray(faces, dtype=np.int64)
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}",
            "property float x", "property float y", "property float z"]
    if vertex_colors is not None:
        head += ["property uchar red", "property uchar green", "property uchar blue"]
    head += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    dt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if vertex_colors is not None:
        dt += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.zeros(len(v), dtype=dt)
    rec["x"], rec["y"], rec["z"] = v[:, 0], v[:, 1], v[:, 2]
    if vertex_colors is not None:
        c = np.asarray(vertex_colors, dtype=np.uint8)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    chunks = [("\n".join(head) + "\n").encode("ascii"), rec.tobytes()]
    for row in f:
        poly = row[:3] if (len(row) == 4 and row[3] == row[2]) or len(row) == 3 else row
        chunks.append(np.uint8(len(poly)).tobytes() + np.asarray(poly, "<i4").tobytes())
    path = Path(path)
    atomic_write_bytes(path, b"".join(chunks))
    return path
