"""Reading head meshes as scanning and photogrammetry apps write them: OBJ (+ MTL texture), PLY
(ASCII or binary, vertex colours, optional texture coordinates) and glTF 2.0 / GLB (base-colour
texture or vertex colours).

:func:`read_mesh` returns a :class:`MeshData` in the file's own units and axes (glTF is read by
:mod:`app.io.scans.gltf`); the Remesh importer (:mod:`app.io.scans.load`) works out units and
orientation. Problems raise :class:`app.errors.InputFileError` naming the file (and the line
or field).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError

MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb")
#: The largest mesh file (and side file: material, texture, external glTF buffer) read (bytes).
MAX_MESH_BYTES = 1 << 30
#: The most vertices or faces a mesh may declare (a dense photogrammetry head has a few million).
MAX_ELEMENTS = 50_000_000
#: The largest coordinate (file units) of a head mesh in any unit (micrometres included).
MAX_COORD = 1e7
#: The largest texture read (pixels): 8192 x 8192.
MAX_TEXTURE_PIXELS = 8192 * 8192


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
    from app.guarded import check_regular

    path = Path(path)
    suf = path.suffix.lower()
    from app.io.scans.gltf import read_gltf

    readers = {".obj": _read_obj, ".ply": _read_ply, ".gltf": read_gltf, ".glb": read_gltf}
    if suf not in readers:
        raise InputFileError(path, f"not a mesh file this program reads (use one of "
                                   f"{', '.join(MESH_SUFFIXES)})")
    check_regular(path, "a mesh file", max_bytes=MAX_MESH_BYTES)
    try:
        m = readers[suf](path)
    except InputFileError:
        raise
    except MemoryError:
        raise InputFileError(path, "too large to read (out of memory)") from None
    except RecursionError:
        raise InputFileError(path, "damaged file: nested too deeply") from None
    except Exception as err:  # IndexError, ValueError, TypeError ... from a damaged file
        raise InputFileError(path, f"damaged or unsupported {suf[1:].upper()} file "
                                   f"({_why(err)})") from None
    m.source = str(path)
    _validate(m, path)
    return m


def _why(err: BaseException) -> str:
    text = str(err).splitlines()[0][:100] if str(err) else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _check_count(path: Path, what: str, count: int, available: int) -> None:
    """A declared element count must be non-negative, under MAX_ELEMENTS and fit the data."""
    if count < 0 or count > MAX_ELEMENTS:
        raise InputFileError(path, f"declares {count} {what} (at most {MAX_ELEMENTS})")
    if count > available:
        raise InputFileError(path, f"declares {count} {what} but holds data for at most "
                                   f"{available}: truncated or damaged")


def _validate(m: MeshData, path: Path) -> None:
    v, f = m.vertices, m.faces
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] not in (3, 4):
        raise InputFileError(path, f"vertices {v.shape} and faces {f.shape}: expected (n, 3) "
                                   f"and (m, 3 or 4)")
    if len(v) == 0 or len(f) == 0:
        raise InputFileError(path, "the mesh is empty (no vertices or no faces)")
    if len(v) > MAX_ELEMENTS or len(f) > MAX_ELEMENTS:
        raise InputFileError(path, f"{len(v)} vertices and {len(f)} faces: more than this "
                                   f"program reads ({MAX_ELEMENTS})")
    if not np.all(np.isfinite(v)):
        raise InputFileError(path, "vertex positions contain NaN or infinite values")
    if np.abs(v).max() > MAX_COORD:
        raise InputFileError(path, f"coordinates up to {np.abs(v).max():.3g}: not a head mesh "
                                   f"in any unit")
    if f.min() < 0 or f.max() >= len(v):
        raise InputFileError(path, f"face indices out of range 0..{len(v) - 1}")
    if np.ptp(v, axis=0).max() <= 0:
        raise InputFileError(path, "all vertices coincide")
    if m.uv is not None:
        if m.uv.ndim != 2 or m.uv.shape[1] != 2 or not np.all(np.isfinite(m.uv)):
            raise InputFileError(path, "texture coordinates must be finite (u, v) pairs")
        if m.face_uv is None and len(m.uv) != len(v):  # per-vertex coordinates
            raise InputFileError(path, f"{len(m.uv)} texture coordinates for {len(v)} vertices")
    if m.vertex_colors is not None and m.vertex_colors.shape != (len(v), 3):
        raise InputFileError(path, f"{len(m.vertex_colors)} vertex colours for {len(v)} "
                                   f"vertices")


def read_image(path: Path, where: Path) -> np.ndarray | None:
    """A texture file as (h, w, 3) uint8, or None when it is missing, not a regular file, too
    large or unreadable (the mesh is then read untextured, with a note)."""
    from app.guarded import read_regular_bytes

    try:
        raw = read_regular_bytes(path, "a texture image", max_bytes=MAX_MESH_BYTES)
    except InputFileError:
        return None
    return decode_image(raw)


def decode_image(raw: bytes) -> np.ndarray | None:
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(io.BytesIO(raw)) as im:
                if im.size[0] * im.size[1] > MAX_TEXTURE_PIXELS:
                    return None
                return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except Exception:  # PIL raises many kinds (OSError, SyntaxError, DecompressionBombError ...)
        return None


def _text(path: Path, what: str) -> str:
    """A text mesh file (regular, at most MAX_MESH_BYTES), undecodable bytes replaced."""
    from app.guarded import read_regular_bytes

    raw = read_regular_bytes(path, what, max_bytes=MAX_MESH_BYTES)
    if not raw.strip():
        raise InputFileError(path, f"the file is empty: expected {what}")
    if b"\x00" in raw[:4096]:
        raise InputFileError(path, f"a binary file, not {what} (text)")
    return raw.decode("utf-8", errors="replace")


# --------------------------------------------------------------------------------------- OBJ
def read_obj_vertices(path: str | Path) -> np.ndarray:
    """The ``v`` lines of an OBJ file in file order, (n, 3) float64 (faces and materials are not
    read: for a character on a known topology). InputFileError naming the file and line."""
    from app.guarded import check_regular

    path = Path(path)
    check_regular(path, "an OBJ mesh", max_bytes=MAX_MESH_BYTES)
    verts = []
    for ln, line in enumerate(_text(path, "an OBJ mesh").splitlines(), 1):
        if not line.startswith("v "):
            continue
        parts = line.split()
        if len(parts) < 4:
            raise InputFileError(path, "a vertex with fewer than 3 coordinates", line=ln)
        try:
            xyz = [float(x) for x in parts[1:4]]
        except ValueError:
            raise InputFileError(path, "a vertex with a non-numeric coordinate",
                                 line=ln) from None
        if not all(abs(c) <= MAX_COORD for c in xyz):  # also NaN and infinity
            raise InputFileError(path, f"a vertex at {parts[1][:20]} {parts[2][:20]} "
                                       f"{parts[3][:20]}: not a finite head coordinate", line=ln)
        verts.append(xyz)
    if not verts:
        raise InputFileError(path, "no vertices ('v x y z' lines): not an OBJ mesh")
    return np.asarray(verts, dtype=np.float64)


def _read_obj(path: Path) -> MeshData:
    verts, cols, uvs, faces, fuv, fmat = [], [], [], [], [], []
    mtllib, material = None, ""
    text = _text(path, "an OBJ mesh")
    for ln, line in enumerate(text.splitlines(), 1):
        if not line or line[0] == "#":
            continue
        parts = line.split()
        if not parts:
            continue
        tag = parts[0]
        try:
            if tag == "v":
                if len(parts) < 4:
                    raise ValueError("a vertex needs x, y and z")
                verts.append([float(x) for x in parts[1:4]])
                if len(parts) >= 7:
                    cols.append([float(x) for x in parts[4:7]])
            elif tag == "vt":
                if len(parts) < 3:
                    raise ValueError("a texture coordinate needs u and v")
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
            raise InputFileError(path, f"cannot read {tag[:20]!r} ({str(err)[:80]})",
                                 line=ln) from None
    if len(cols) not in (0, len(verts)):
        cols = []
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 4) if faces else np.zeros((0, 4), np.int64)
    m = MeshData(v, f)
    mats = _read_mtl(path.parent / mtllib) if mtllib and "\x00" not in mtllib else {}
    if mtllib and not mats:
        m.notes.append(f"material file {mtllib} not found or empty: untextured")
    tex_name = next((mt["map_Kd"] for mt in mats.values() if mt.get("map_Kd")), None)
    if tex_name and "\x00" not in tex_name:
        m.texture = read_image(path.parent / tex_name, path)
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
    from app.guarded import read_regular_bytes

    try:
        text = read_regular_bytes(mtl, "a material file", max_bytes=64 << 20).decode(
            "utf-8", errors="replace")
    except InputFileError:
        return {}
    mats: dict[str, dict] = {}
    cur = None
    for line in text.splitlines():
        p = line.strip().split()
        if not p:
            continue
        key = p[0].lower()
        if key == "newmtl":
            cur = mats.setdefault(line.strip().split(None, 1)[1] if len(p) > 1 else "", {})
        elif cur is not None and key == "kd" and len(p) >= 4:
            try:
                kd = tuple(float(x) for x in p[1:4])
            except ValueError:
                continue
            if all(np.isfinite(kd)):
                cur["Kd"] = kd
        elif cur is not None and key == "map_kd" and len(p) >= 2:
            cur["map_Kd"] = p[-1]
    return mats


# --------------------------------------------------------------------------------------- PLY
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _read_ply(path: Path) -> MeshData:
    from app.guarded import read_regular_bytes

    data = read_regular_bytes(path, "a PLY mesh", max_bytes=MAX_MESH_BYTES)
    end = data.find(b"end_header", 0, 1 << 20)
    if not data.startswith(b"ply") or end < 0:
        raise InputFileError(path, "not a PLY file (no 'ply' ... 'end_header' header)")
    nl = data.find(b"\n", end)
    header = data[:end].decode("ascii", errors="replace").splitlines()
    body = memoryview(data)[nl + 1:] if nl >= 0 else memoryview(b"")
    fmt, elements = None, []
    for number, line in enumerate(header, 1):
        p = line.split()
        if not p:
            continue
        if p[0] == "format" and len(p) >= 2:
            fmt = p[1]
        elif p[0] == "element":
            if len(p) < 3 or not p[2].isdigit() or len(p[2]) > 12:
                raise InputFileError(path, f"header line {number}: expected 'element NAME "
                                           f"COUNT', got {line.strip()[:60]!r}")
            elements.append([p[1], int(p[2]), []])
        elif p[0] == "property" and elements:
            if len(p) >= 5 and p[1] == "list":
                ct, it = _PLY_TYPES.get(p[2]), _PLY_TYPES.get(p[3])
                if ct is None or it is None or ct[0] == "f":
                    raise InputFileError(path, f"header line {number}: unknown list types "
                                               f"{p[2][:20]!r} {p[3][:20]!r}")
                elements[-1][2].append((p[4], "list", ct, it))
            elif len(p) >= 3 and p[1] != "list":
                if p[1] not in _PLY_TYPES:
                    raise InputFileError(path, f"header line {number}: unknown property type "
                                               f"{p[1][:20]!r}")
                elements[-1][2].append((p[2], _PLY_TYPES[p[1]], None, None))
            else:
                raise InputFileError(path, f"header line {number}: cannot read "
                                           f"{line.strip()[:60]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputFileError(path, f"unknown PLY format {str(fmt)[:30]!r}", field="format")
    out: dict[str, dict[str, np.ndarray]] = {}
    if fmt == "ascii":
        tokens = bytes(body).split()
        pos = 0
        for name, count, props in elements:
            _check_count(path, f"'{name[:30]}' elements", count,
                         (len(tokens) - pos) // max(1, len(props)) if props else count)
            cols: dict[str, list] = {p[0]: [] for p in props}
            for _ in range(count):
                for pname, typ, _ct, _it in props:
                    if pos >= len(tokens):
                        raise InputFileError(path, f"the data ends inside the '{name[:30]}' "
                                                   f"elements: truncated file")
                    if typ == "list":
                        n = int(tokens[pos])
                        if n < 0 or pos + 1 + n > len(tokens):
                            raise InputFileError(path, f"a list of {n} items in '{name[:30]}' "
                                                       f"runs past the end: truncated file")
                        cols[pname].append([float(x) for x in tokens[pos + 1:pos + 1 + n]])
                        pos += 1 + n
                    else:
                        cols[pname].append(float(tokens[pos]))
                        pos += 1
            out[name] = {k: _column(v) for k, v in cols.items()}
    else:
        bo = "<" if fmt == "binary_little_endian" else ">"
        pos = 0
        for name, count, props in elements:
            if all(p[1] != "list" for p in props):
                dt = np.dtype([(p[0], bo + p[1]) for p in props])
                _check_count(path, f"'{name[:30]}' elements", count,
                             (len(body) - pos) // max(1, dt.itemsize))
                arr = np.frombuffer(body, dtype=dt, count=count, offset=pos)
                pos += dt.itemsize * count
                out[name] = {p[0]: arr[p[0]].astype(np.float64) for p in props}
                continue
            least = sum(np.dtype(p[2] if p[1] == "list" else p[1]).itemsize for p in props)
            _check_count(path, f"'{name[:30]}' elements", count, (len(body) - pos) // least)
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
            out[name] = {k: _column(v) for k, v in cols.items()}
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
            if not np.all(np.isfinite(c)):
                m.notes.append("vertex colours that are not numbers: ignored")
                break
            if c.max() <= 1.0:
                c = c * 255.0
            m.vertex_colors = np.clip(np.rint(c), 0, 255).astype(np.uint8)
            break
    for un, vn in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if un in vx and vn in vx:
            m.uv = np.column_stack([vx[un], vx[vn]])
            break
    return m


def _column(values: list) -> np.ndarray:
    """A PLY property column: floats, or an object array of index lists."""
    if values and isinstance(values[0], list):
        col = np.empty(len(values), dtype=object)
        col[:] = values
        return col
    return np.asarray(values, dtype=np.float64)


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
