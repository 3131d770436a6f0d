"""The Remesh development and held-out sets: real third-party heads written the way other
scanners and apps write them (issue 26).

Sources (third-party geometry from ``../shared/data``; nothing is copied into the repository):

- the ICT Face Model's generic neutral head and identities made from its PCA identity modes
  (:func:`ict_head`): skin (face, head and neck) and eyeballs, in mm, head frame;
- the MediaPipe canonical face (:func:`mediapipe_face`): a face-only mask.

Variants (:func:`write_variant`): any of the 48 signed axis permutations (24 rotations, 24
mirror images), any unit (m, cm, mm, in), OBJ (+ MTL ``map_Kd`` PNG texture), PLY (vertex
colours) or GLB (``baseColorTexture``), with or without colour; :func:`crop_face` keeps the face
only; :func:`punch_holes` removes patches of the surface.

The colour is painted on the real geometry (the ICT model ships none): skin tone, red lips inside
the model's lip contour, dark brows along its brow landmarks, white eyeballs with a brown iris
and a black pupil at the front pole. It is what a photo texture shows at those places, in a
simplified palette; it is not the studio's texture.

The ground truth of each head (``HeadMesh.truth``: feature point name -> (3,) mm, head frame)
comes from the model's own landmarks (the 68 Multi-PIE points for ICT, the vertex numbers of
MediaPipe's landmarks), pupils from the iris centre.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from app.datasets import dataset
from app.model.head.template import FP_TO_MULTIPIE68

UNITS_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4}
SKIN_RGB = (196, 150, 124)
LIP_RGB = (168, 70, 72)
BROW_RGB = (62, 44, 34)

# ICT vertex and polygon ranges (UPSTREAM_README.md)
_ICT_SKIN_V = 11248                 # face + head and neck
_ICT_FACE_NARROW_V = 6706
_ICT_EYEBALL_V = (21451, 24591)     # sclera + iris, both eyes
_ICT_IRIS = ((22221, 23021), (23791, 24591))        # left, right
_ICT_SKIN_F = 11144
_ICT_EYEBALL_F = (21496, 24692)
#: MediaPipe landmark vertices of the feature points (person's left = +x)
MEDIAPIPE_FPS = {"9.3": (1,), "9.15": (2,), "8.3": (291,), "8.4": (61,), "2.1": (152,),
                 "3.5": (263, 362), "3.6": (33, 133), "4.3": (334,), "4.4": (105,)}


@dataclass
class HeadMesh:
    """A head in mm, head frame (x person's left, y up, z forward): ``faces`` (m, 4) (a
    triangle repeats its last index), ``uv`` (n, 2) per vertex (v = 0 at the bottom),
    ``colors`` (n, 3) uint8, ``truth`` FP name -> (3,) mm, ``name`` for reports."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    colors: np.ndarray
    truth: dict[str, np.ndarray]
    name: str
    skin_faces: int = 0          # the first ``skin_faces`` faces are skin (the rest: eyes)
    notes: list[str] = field(default_factory=list)


def signed_permutations() -> list[tuple[str, np.ndarray]]:
    """The 48 (name, (3, 3) matrix) taking head-frame coordinates to file coordinates: every
    permutation of the axes with every sign (det -1: a mirror image). The name says where the
    head's up and front went, e.g. ``"up+z_front-y"`` (``"_mirror"`` appended for det -1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            r = np.zeros((3, 3))
            for i, p in enumerate(perm):
                r[p, i] = signs[i]
            name = f"up{axis_name(r[:, 1])}_front{axis_name(r[:, 2])}"
            out.append((name + ("_mirror" if np.linalg.det(r) < 0 else ""), r))
    return out


def axis_name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


def _ict_arrays():
    d = dataset("ict-facekit")
    if d is None:
        return None
    z = np.load(d / "ict_face_model_light.npz")
    return {k: z[k] for k in ("neutral", "faces", "uv", "face_uv_idx", "identity_deltas",
                              "landmarks_multipie68")}


_ICT_CACHE: dict = {}


def ict_head(identity_seed: int | None = None, scale: float = 1.0) -> HeadMesh | None:
    """The ICT generic neutral head (``identity_seed`` None) or an identity drawn from the
    model's PCA modes (coefficients ~ N(0, 1) with that seed, which the model's modes are
    scaled for); None when the data is absent."""
    if "arrays" not in _ICT_CACHE:
        _ICT_CACHE["arrays"] = _ict_arrays()
    z = _ICT_CACHE["arrays"]
    if z is None:
        return None
    v = z["neutral"].astype(np.float64)
    if identity_seed is not None:
        c = np.random.default_rng(identity_seed).normal(0.0, 1.0, len(z["identity_deltas"]))
        v = v + np.tensordot(c, z["identity_deltas"].astype(np.float64), axes=1)
    v = v * 10.0 * scale                                       # cm -> mm
    faces = z["faces"].astype(np.int64).copy()
    faces[:, 3] = np.where(faces[:, 3] < 0, faces[:, 2], faces[:, 3])
    sel = np.r_[0:_ICT_SKIN_F, _ICT_EYEBALL_F[0]:_ICT_EYEBALL_F[1]]
    keep_v = np.r_[0:_ICT_SKIN_V, _ICT_EYEBALL_V[0]:_ICT_EYEBALL_V[1]]
    remap = -np.ones(len(v), dtype=np.int64)
    remap[keep_v] = np.arange(len(keep_v))
    f = remap[faces[sel]]
    # per-vertex UV from the per-corner one, the model's UV tiles side by side in [0, 1]
    uv_all, fuv = z["uv"].astype(np.float64), z["face_uv_idx"].astype(np.int64)
    fuv = np.where(fuv < 0, fuv[:, 2:3], fuv)
    tiles = max(1.0, float(np.ceil(uv_all[:, 0].max())))
    uv = np.zeros((len(v), 2))
    uv[faces.ravel()] = uv_all[fuv.ravel()]
    uv[:, 0] /= tiles
    lm = z["landmarks_multipie68"].astype(np.int64)
    truth = {n: v[lm[list(idx)]].mean(axis=0) for n, idx in FP_TO_MULTIPIE68.items()}
    for n, (a, b) in zip(("3.5", "3.6"), _ICT_IRIS, strict=True):
        truth[n] = _front_centre(v[a:b])
    colors = _paint(v, lm, keep_v)
    name = "ICT neutral" if identity_seed is None else f"ICT identity {identity_seed}"
    return HeadMesh(v[keep_v], f, np.clip(uv[keep_v], 0, 1), colors, truth, name,
                    skin_faces=_ICT_SKIN_F)


def _front_centre(iris: np.ndarray) -> np.ndarray:
    """The pupil: the centre of the iris's front quarter."""
    front = iris[iris[:, 2] >= np.percentile(iris[:, 2], 75)]
    return front.mean(axis=0)


def _paint(v: np.ndarray, lm: np.ndarray, keep_v: np.ndarray) -> np.ndarray:
    """Per-vertex colours of the kept ICT vertices (see the module docstring)."""
    from app.io.ict import _inside_polygon
    from app.model.remesh.scan import eyeball_colors

    col = np.tile(np.array(SKIN_RGB, dtype=np.float64), (len(v), 1))
    L = v[lm]
    face = np.arange(_ICT_FACE_NARROW_V)
    fv = v[face]
    lips = face[_inside_polygon(fv[:, :2], L[48:60, :2]) & (fv[:, 2] > L[48, 2] - 15.0)]
    col[lips] = LIP_RGB
    # brows: within 4 mm (in the frontal plane) of the brow polylines 17..21 and 22..26, above
    for a, b in ((17, 22), (22, 27)):
        poly = L[a:b]
        d = np.full(len(face), np.inf)
        for p, q in zip(poly[:-1], poly[1:], strict=True):
            ab = (q - p)[:2]
            t = np.clip(((fv[:, :2] - p[:2]) @ ab) / max(ab @ ab, 1e-12), 0, 1)
            d = np.minimum(d, np.linalg.norm(fv[:, :2] - (p[:2] + t[:, None] * ab), axis=1))
        brow = (d < 4.5) & (fv[:, 2] > poly[:, 2].min() - 12.0)
        col[face[brow]] = BROW_RGB
    for lo, hi in ((21451, 23021), (23021, 24591)):
        col[lo:hi] = eyeball_colors(v[lo:hi])
    return np.clip(np.rint(col[keep_v]), 0, 255).astype(np.uint8)


def mediapipe_face() -> HeadMesh | None:
    """The MediaPipe canonical face (cm in the file) as a face-only mask in mm, skin colour
    with red lips (inside the lip landmarks' contour) and no eyes (the mask is closed there)."""
    from app.io.scans.meshes import read_mesh

    d = dataset("mediapipe-canonical-face")
    if d is None:
        return None
    m = read_mesh(d / "canonical_face_model.obj")
    v = m.vertices * 10.0
    truth = {n: v[list(idx)].mean(axis=0) for n, idx in MEDIAPIPE_FPS.items()}
    from app.io.ict import _inside_polygon

    outer = [61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291, 375, 321, 405, 314, 17, 84, 181,
             91, 146]
    col = np.tile(np.array(SKIN_RGB, dtype=np.float64), (len(v), 1))
    lips = _inside_polygon(v[:, :2], v[outer, :2]) & (v[:, 2] > v[61, 2] - 5.0)
    lips[outer] = True
    col[lips] = LIP_RGB
    uv = m.uv if m.uv is not None and len(m.uv) == len(v) else _planar_uv(v)
    return HeadMesh(v, m.faces, uv, np.rint(col).astype(np.uint8), truth, "MediaPipe face",
                    skin_faces=len(m.faces))


def _planar_uv(v: np.ndarray) -> np.ndarray:
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    return (v[:, :2] - lo) / np.maximum(hi - lo, 1e-9)


def crop_face(head: HeadMesh, behind_mm: float = 60.0) -> HeadMesh:
    """Keep the faces whose corners all lie less than ``behind_mm`` behind the nose tip and
    above the chin minus 15 mm: a face-only scan (the app's "face mode")."""
    v = head.vertices
    z0 = head.truth["9.3"][2] - behind_mm
    y0 = head.truth["2.1"][1] - 15.0
    ok = (v[:, 2] > z0) & (v[:, 1] > y0)
    keep = ok[head.faces].all(axis=1)
    return _subset(head, keep, f"{head.name}, face only")


def punch_holes(head: HeadMesh, n: int = 4, radius_mm: float = 9.0, seed: int = 0) -> HeadMesh:
    """Remove the skin within ``radius_mm`` of ``n`` random skin points on the face (cheeks,
    forehead, temples: away from the nose tip, mouth and eyes, as a scanner loses them)."""
    rng = np.random.default_rng(seed)
    v = head.vertices
    skin_v = np.unique(head.faces[:head.skin_faces])
    nose = head.truth["9.3"]
    keyp = np.array([head.truth[k] for k in ("9.3", "8.3", "8.4", "3.5", "3.6")
                     if k in head.truth])
    cand = skin_v[(v[skin_v, 2] > nose[2] - 70.0)
                  & (np.linalg.norm(v[skin_v][:, None] - keyp[None], axis=2).min(axis=1) > 22)]
    centres = v[rng.choice(cand, size=min(n, len(cand)), replace=False)]
    fc = v[head.faces].mean(axis=1)
    hole = np.zeros(len(head.faces), dtype=bool)
    for c in centres:
        hole |= np.linalg.norm(fc - c, axis=1) < radius_mm
    hole[head.skin_faces:] = False
    return _subset(head, ~hole, f"{head.name}, {len(centres)} holes")


def _subset(head: HeadMesh, keep_faces: np.ndarray, name: str) -> HeadMesh:
    f = head.faces[keep_faces]
    used = np.unique(f)
    remap = -np.ones(len(head.vertices), dtype=np.int64)
    remap[used] = np.arange(len(used))
    skin = int(keep_faces[:head.skin_faces].sum())
    return replace(head, vertices=head.vertices[used], faces=remap[f], uv=head.uv[used],
                   colors=head.colors[used], name=name, skin_faces=skin)


def texture_image(head: HeadMesh, size: int = 512) -> np.ndarray:
    """(size, size, 3) uint8 texture: each texel the colour of the nearest vertex in UV."""
    from scipy.spatial import cKDTree

    g = (np.arange(size) + 0.5) / size
    uu, vv = np.meshgrid(g, 1.0 - g)                         # row 0 = v near 1 (top)
    _, k = cKDTree(head.uv).query(np.column_stack([uu.ravel(), vv.ravel()]))
    return head.colors[k].reshape(size, size, 3)


def write_variant(head: HeadMesh, path: str | Path, rotation: np.ndarray, unit: str,
                  colour: bool = True) -> Path:
    """Write ``head`` turned by ``rotation`` (head frame -> file axes) in ``unit`` to ``path``
    (.obj: with MTL + PNG texture; .ply: vertex colours; .glb: baseColorTexture); ``colour``
    False writes the bare geometry."""
    path = Path(path)
    v = head.vertices @ np.asarray(rotation, dtype=np.float64).T / UNITS_MM[unit]
    suf = path.suffix.lower()
    if suf == ".ply":
        from app.io.scans.meshes import write_ply

        return write_ply(path, v, head.faces, head.colors if colour else None)
    if suf == ".obj":
        return _write_obj(head, v, path, colour)
    if suf == ".glb":
        return _write_glb(head, v, path, colour)
    raise ValueError(f"unknown variant format {suf}")


def _write_obj(head: HeadMesh, v: np.ndarray, path: Path, colour: bool) -> Path:
    from PIL import Image

    lines = []
    if colour:
        Image.fromarray(texture_image(head)).save(path.with_suffix(".png"))
        path.with_suffix(".mtl").write_text(f"newmtl skin\nKd 0.8 0.8 0.8\nmap_Kd "
                                            f"{path.with_suffix('.png').name}\n")
        lines += [f"mtllib {path.with_suffix('.mtl').name}", "usemtl skin"]
    lines += [f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in v]
    if colour:
        lines += [f"vt {a:.6f} {b:.6f}" for a, b in head.uv]
    for row in head.faces + 1:
        poly = row[:3] if row[3] == row[2] else row
        lines.append("f " + " ".join(f"{i}/{i}" if colour else str(i) for i in poly))
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_glb(head: HeadMesh, v: np.ndarray, path: Path, colour: bool) -> Path:
    import pygltflib as gl

    from app.export.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, GlbBuilder

    f = head.faces
    quad = f[:, 3] != f[:, 2]
    tris = np.concatenate([f[:, :3], f[quad][:, [0, 2, 3]]]).astype(np.uint32)
    b = GlbBuilder(generator="viseme-studio tests (scan variant)")
    attrs = gl.Attributes(POSITION=b.accessor(v.astype(np.float32), gl.VEC3,
                                              target=ARRAY_BUFFER, minmax=True))
    prim = gl.Primitive(attributes=attrs, indices=b.accessor(tris.ravel(), gl.SCALAR,
                                                             target=ELEMENT_ARRAY_BUFFER))
    if colour:
        uv = np.column_stack([head.uv[:, 0], 1.0 - head.uv[:, 1]]).astype(np.float32)
        attrs.TEXCOORD_0 = b.accessor(uv, gl.VEC2, target=ARRAY_BUFFER)
        img = b.png_image(texture_image(head), "skin")
        b.add("samplers", gl.Sampler())
        tex = b.add("textures", gl.Texture(source=img, sampler=0))
        prim.material = b.add("materials", gl.Material(
            pbrMetallicRoughness=gl.PbrMetallicRoughness(
                baseColorTexture=gl.TextureInfo(index=tex), metallicFactor=0.0)))
    b.add("meshes", gl.Mesh(primitives=[prim]))
    b.add("nodes", gl.Node(mesh=0))
    b.add("scenes", gl.Scene(nodes=[0]))
    b.gltf.scene = 0
    path.write_bytes(b.to_bytes())
    return path


def in_file_frame(points_mm: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Head-frame mm points as they lie in the file (axes turned, still mm)."""
    return np.asarray(points_mm, dtype=np.float64) @ np.asarray(rotation).T
