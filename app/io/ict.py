"""Importer for the ICT Face Model Light (``ict_face_model_light.npz``, USC ICT, MIT licence).

The model is in centimetres with the same axes as ours (x to the person's left, y up, the face
looking along +z), so importing scales by 10. The parts listed in its README become:

* skin: face, head and neck, mouth socket (region ``inner_mouth``) and eye sockets;
* parts: ``eyeball_l/_r`` (sclera), ``iris_l/_r``, ``eyelashes_l/_r`` (cards meant for an alpha
  texture: drawn opaque they look like dark bands, so they carry opacity 0.15 and start hidden,
  ``shown=False``), ``upper_teeth``,
  ``lower_teeth``
  and the gums-and-tongue mesh split into ``upper_gums``, ``lower_gums`` and ``tongue`` by the
  position of each face (above the teeth gap; inside the lower dental arch);
* the 68 Multi-PIE landmarks become MPEG-4 FPs where they correspond
  (:data:`app.model.head.template.FP_TO_MULTIPIE68`; an FP defined by several landmarks takes the skin
  vertex nearest to their mean); all 68 stay available, in order, as region
  ``landmarks_multipie68``;
* the jaw: the ``jawOpen`` expression is explained as a rigid motion of the lower teeth (least
  squares); its rotation centre in the sagittal plane gives the pivots, the residual along +z
  the glide, and each skin vertex's share of that rigid motion its jaw weight.

Regions that the model does not name (lips, nostrils, eye corners, ears, neck) are derived from
the landmarks; they are approximate.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.head.template import FP_TO_MULTIPIE68, JawModel, Part, Template

# vertex ranges of the ICT Face Model Light (UPSTREAM_README.md), end exclusive
_SKIN_END = 14062           # face [0, 9409), head and neck, mouth socket, eye sockets
_FACE_NARROW = (0, 6706)
_HEAD_NECK = (9409, 11248)
_MOUTH_SOCKET = (11248, 13294)
_EYE_SOCKETS = (13294, 14062)
_GUMS_TONGUE = (14062, 17039)
_UPPER_TEETH = (17039, 19247)
_LOWER_TEETH = (19247, 21451)
_SCLERA_L = (21451, 22221)
_IRIS_L = (22221, 23021)
_SCLERA_R = (23021, 23791)
_IRIS_R = (23791, 24591)
_EYELASHES_L = (25351, 26035)
_EYELASHES_R = (26035, 26719)
_N_VERTICES = 26719
_REQUIRED_KEYS = ("neutral", "faces", "landmarks_multipie68")
#: The largest coordinate the imported head may have (mm).
MAX_COORD_MM = 1e4


def _faces_in(faces: np.ndarray, lo: int, hi: int) -> np.ndarray:
    keep = np.all((faces >= lo) & (faces < hi), axis=1)
    return faces[keep] - lo


def _kabsch(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) with q ~ R p + t in least squares."""
    pc, qc = p.mean(0), q.mean(0)
    u, _, vt = np.linalg.svd((p - pc).T @ (q - qc))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, qc - r @ pc


def _jaw_from_jaw_open(neutral: np.ndarray, delta: np.ndarray, skin_n: int, landmarks):
    """JawModel from the jawOpen shape: (pivot_l, pivot_r, glide_per_rad, weights, angle)."""
    lo, hi = _LOWER_TEETH
    p, q = neutral[lo:hi], neutral[lo:hi] + delta[lo:hi]
    r, t = _kabsch(p, q)
    angle = float(np.arctan2(r[2, 1], r[1, 1]))  # rotation about +x (opening is positive)
    # in the sagittal plane: rotation about (py, pz) plus glide g along z:
    # t = (I - R) p + g * angle * z  -> choose the pivot at the height of the ear (lm 0/16) and
    # solve py, pz, g by least squares with a weak prior that keeps the pivot near the ear.
    ear = 0.5 * (neutral[landmarks[0]] + neutral[landmarks[16]])
    m = np.eye(3) - r
    a = np.zeros((4, 3))
    b = np.zeros(4)
    a[0, :2], a[0, 2], b[0] = m[1, 1:], 0.0, t[1]
    a[1, :2], a[1, 2], b[1] = m[2, 1:], angle, t[2]
    lam = 0.02  # weak prior: pivot near (ear height, 25 mm behind the jaw contour top)
    a[2, 0], b[2] = lam, lam * (ear[1] - 25.0)
    a[3, 1], b[3] = lam, lam * (ear[2] - 25.0)
    sol = np.linalg.lstsq(a, b, rcond=None)[0]
    py, pz, glide = sol
    half_w = 0.85 * abs(neutral[landmarks[16], 0])
    pivot_l, pivot_r = np.array([half_w, py, pz]), np.array([-half_w, py, pz])
    jm = JawModel(pivot_left=pivot_l, pivot_right=pivot_r, glide_per_rad=glide,
                  weights=np.zeros(skin_n))
    rigid = jm.apply(angle, neutral[:skin_n]) - neutral[:skin_n]
    num = np.sum(delta[:skin_n] * rigid, axis=1)
    den = np.sum(rigid * rigid, axis=1)
    w = np.where(den > 1e-6, num / np.maximum(den, 1e-12), 0.0)
    jm.weights = np.clip(w, 0.0, 1.0)
    return jm, angle


def _inside_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(n,) bool: 2-D points inside the closed polygon (k, 2) (even-odd rule)."""
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), bool)
    k = len(poly)
    for i in range(k):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % k]
        cross = ((y1 > y) != (y2 > y))
        xi = x1 + (y - y1) * (x2 - x1) / np.where(y2 != y1, y2 - y1, 1e-12)
        inside ^= cross & (x < xi)
    return inside


def _regions(v: np.ndarray, lm: np.ndarray, jaw_w: np.ndarray, n: int) -> dict[str, np.ndarray]:
    L = v[lm]
    face = np.arange(*_FACE_NARROW)
    fv = v[face]
    front = fv[:, 2] > L[48, 2] - 15.0
    outer = L[48:60, :2]
    lips = face[_inside_polygon(fv[:, :2], outer) & front]
    # the inner lip line: upper contour 60..64, lower 64..67, 60
    xs = L[60:65, 0]
    order = np.argsort(xs)
    y_line = np.interp(v[lips, 0], xs[order], L[60:65, 1][order])
    upper = lips[v[lips, 1] >= y_line - 0.3]
    lower = lips[v[lips, 1] < y_line - 0.3]

    def near_polyline(cand, poly, tol):
        d = np.full(len(cand), np.inf)
        for a, b in zip(poly[:-1], poly[1:], strict=True):
            ab = b - a
            t = np.clip(((v[cand] - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
            d = np.minimum(d, np.linalg.norm(v[cand] - (a + t[:, None] * ab), axis=1))
        return cand[d < tol]

    inner_up = near_polyline(lips, L[[60, 61, 62, 63, 64]], 1.2)
    inner_lo = near_polyline(lips, L[[64, 65, 66, 67, 60]], 1.2)
    # nostrils: under the nose, between the alar landmarks, behind the tip
    nb = face[(np.abs(fv[:, 0]) < abs(L[35, 0]) * 0.9) & (fv[:, 1] < L[30, 1] - 4.0)
              & (fv[:, 1] > L[33, 1] - 1.0) & (fv[:, 2] < L[30, 2] - 4.0)
              & (fv[:, 2] > L[33, 2] - 2.0) & (np.abs(fv[:, 0]) > 2.0)]
    corners = np.concatenate([np.where(np.linalg.norm(v[:n] - L[i], axis=1) < 4.0)[0]
                              for i in (36, 39, 42, 45)])
    mouth = np.arange(*_MOUTH_SOCKET)
    sockets = np.arange(*_EYE_SOCKETS)
    ears = np.where((np.abs(v[:n, 0]) > 78.0) & (v[:n, 1] > L[8, 1] + 25) &
                    (v[:n, 1] < L[19, 1] + 15))[0]
    ears = ears[(ears >= _HEAD_NECK[0]) & (ears < _HEAD_NECK[1]) | (ears < _FACE_NARROW[1])]
    neck = np.where(v[:n, 1] < L[8, 1] - 12.0)[0]
    neck = neck[(neck < _MOUTH_SOCKET[0])]
    return {
        "lips": np.sort(lips), "upper_lip": np.sort(upper), "lower_lip": np.sort(lower),
        "inner_lip_upper": np.sort(inner_up), "inner_lip_lower": np.sort(inner_lo),
        "nostrils": np.sort(nb), "inner_mouth": mouth, "eye_corners": np.unique(corners),
        "eye_sockets": sockets,
        "cavities": np.unique(np.concatenate([nb, mouth, corners, sockets])),
        "jaw": np.where(jaw_w > 0.5)[0], "face": face, "ears": np.sort(ears),
        "neck": np.sort(neck), "landmarks_multipie68": lm.astype(np.int64),
    }


def is_ict_file(path) -> bool:
    """True if ``path`` is an ``.npz`` holding the ICT Face Model arrays (cheap: reads the names)."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return all(f"{k}.npy" in names for k in _REQUIRED_KEYS)


def load_ict_template(npz_path) -> Template:
    """Read the ICT Face Model Light ``.npz`` as a :class:`Template` (mm)."""
    from app.guarded import NpzReader

    path = Path(npz_path)
    if not path.exists():
        raise InputFileError(path, "no such file")
    with NpzReader(path, "the ICT Face Model (.npz)", max_bytes=4 << 30) as d:
        missing = [k for k in _REQUIRED_KEYS if k not in d.files]
        if missing:
            raise InputFileError(path, "not an ICT Face Model file", field=missing[0])
        neutral = d.get("neutral", kinds="fiu", shape=(_N_VERTICES, 3),
                        finite=True).astype(np.float64) * 10.0
        faces = d.get("faces", kinds="iu", ndim=2).astype(np.int64)
        lm = d.get("landmarks_multipie68", kinds="iu", shape=(68,)).astype(np.int64)
        uv_all = face_uv = None
        if "uv" in d.files and "face_uv_idx" in d.files:
            uv_all = d.get("uv", kinds="fiu", shape=(None, 2), finite=True).astype(np.float64)
            face_uv = d.get("face_uv_idx", kinds="iu", ndim=2).astype(np.int64)
        jaw_delta = None
        if "expression_names" in d.files and "expression_deltas" in d.files:
            names = [str(s) for s in d.get("expression_names", kinds="U", ndim=1)]
            dt, shp = d.header("expression_deltas")
            if len(shp) != 3 or shp[0] != len(names) or shp[1:] != (_N_VERTICES, 3):
                raise InputFileError(path, f"expected ({len(names)}, {_N_VERTICES}, 3), got "
                                           f"{shp}", field="expression_deltas")
            if "jawOpen" in names:
                deltas = d.get("expression_deltas", kinds="fiu", finite=True)
                jaw_delta = deltas[names.index("jawOpen")].astype(np.float64) * 10.0
                del deltas
    if np.abs(neutral).max() > MAX_COORD_MM:
        raise InputFileError(path, f"coordinates up to {np.abs(neutral).max():.3g} mm: a head "
                                   f"model lies within +-{MAX_COORD_MM / 10:g} cm",
                             field="neutral")
    if jaw_delta is not None and np.abs(jaw_delta).max() > MAX_COORD_MM:
        raise InputFileError(path, "jawOpen moves vertices by more than the model's size",
                             field="expression_deltas")
    if faces.ndim == 2 and faces.shape[1] == 4:
        # triangles are stored with -1 (or a repeat) as the fourth index: make them repeats
        faces[:, 3] = np.where(faces[:, 3] < 0, faces[:, 2], faces[:, 3])
    if (faces.ndim != 2 or faces.shape[1] != 4 or len(faces) == 0 or faces.min() < 0
            or faces.max() >= _N_VERTICES):
        raise InputFileError(path, "must be (m, 4) vertex indices, m >= 1", field="faces")
    if lm.min() < 0 or lm.max() >= _SKIN_END:
        raise InputFileError(path, "must be 68 skin vertex indices", field="landmarks_multipie68")
    if uv_all is not None and face_uv is not None and face_uv.shape == faces.shape:
        # -1 marks the missing fourth corner of a triangle, like in ``faces``
        if len(uv_all) == 0 or face_uv.min() < -1 or face_uv.max() >= len(uv_all):
            raise InputFileError(path, f"indices must lie in 0..{len(uv_all) - 1} (or -1)",
                                 field="face_uv_idx")
        if uv_all.min() < -1e-6 or uv_all.max() > 64:
            raise InputFileError(path, "texture coordinates must lie in [0, 64] (UV tiles)",
                                 field="uv")
    try:
        return _build_template(path, neutral, faces, lm, uv_all, face_uv, jaw_delta)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError, IndexError) as err:
        if isinstance(err, InputFileError):
            raise
        raise InputFileError(path, f"the model's geometry is inconsistent ({type(err).__name__}:"
                                   f" {str(err)[:100]})") from None


def _build_template(path: Path, neutral: np.ndarray, faces: np.ndarray, lm: np.ndarray,
                    uv_all: np.ndarray | None, face_uv: np.ndarray | None,
                    jaw_delta: np.ndarray | None) -> Template:
    """The template from the checked arrays of the model (mm)."""
    n = _SKIN_END
    skin_faces = _faces_in(faces, 0, n)
    # per-vertex UVs (the model has per-corner UVs on several tiles side by side)
    uv = np.zeros((n, 2))
    if uv_all is not None and face_uv is not None and face_uv.shape == faces.shape:
        tiles = max(1.0, float(np.ceil(uv_all[:, 0].max())))
        flat_v, flat_t = faces.ravel(), face_uv.ravel()
        sel = flat_v < n
        uv[flat_v[sel]] = uv_all[flat_t[sel]]
        uv[:, 0] /= tiles
        uv = np.clip(uv, 0.0, 1.0)

    parts: dict[str, Part] = {}

    def add(name, rng, color, follows="skull", opacity=1.0, shown=True):
        parts[name] = Part(name, neutral[rng[0]:rng[1]], _faces_in(faces, *rng), color, follows,
                           opacity, shown)

    add("eyeball_l", _SCLERA_L, (0.93, 0.92, 0.9))
    add("eyeball_r", _SCLERA_R, (0.93, 0.92, 0.9))
    add("iris_l", _IRIS_L, (0.30, 0.22, 0.14))
    add("iris_r", _IRIS_R, (0.30, 0.22, 0.14))
    # the lash cards lie in several layers and are meant for an alpha texture the model does not
    # ship: without it they show as grey smudges under the eyes and a blob past the far eye, so
    # viewers start with them hidden (faint when switched on)
    add("eyelashes_l", _EYELASHES_L, (0.16, 0.11, 0.08), opacity=0.15, shown=False)
    add("eyelashes_r", _EYELASHES_R, (0.16, 0.11, 0.08), opacity=0.15, shown=False)
    add("upper_teeth", _UPPER_TEETH, (0.93, 0.91, 0.84))
    add("lower_teeth", _LOWER_TEETH, (0.93, 0.91, 0.84), "jaw")
    # gums and tongue (one connected mesh): faces above the gap between the teeth rows are the
    # upper gums; below it, faces inside the lower dental arch are the tongue, the rest the gums
    gv = neutral[_GUMS_TONGUE[0]:_GUMS_TONGUE[1]]
    gf = _faces_in(faces, *_GUMS_TONGUE)
    ut = neutral[_UPPER_TEETH[0]:_UPPER_TEETH[1]]
    lt = neutral[_LOWER_TEETH[0]:_LOWER_TEETH[1]]
    y_split = 0.5 * (ut[:, 1].min() + lt[:, 1].max())
    cen = gv[gf].mean(axis=1)
    zs = np.linspace(lt[:, 2].min(), lt[:, 2].max(), 40)
    half = np.array([np.abs(lt[np.abs(lt[:, 2] - z) < 3.0, 0]).max(initial=0.0) for z in zs])
    half_at = np.interp(cen[:, 2], zs, half, left=half[0], right=half[-1])
    upper = cen[:, 1] > y_split
    tongue = ~upper & (np.abs(cen[:, 0]) < 0.8 * half_at - 4.0) & (cen[:, 2] < lt[:, 2].max() - 4.0)
    colors = {"upper_gums": (0.8, 0.45, 0.45), "lower_gums": (0.8, 0.45, 0.45),
              "tongue": (0.78, 0.4, 0.42)}
    for name, sel in (("upper_gums", upper), ("lower_gums", ~upper & ~tongue), ("tongue", tongue)):
        fk = gf[sel]
        if len(fk) == 0:
            continue
        used = np.unique(fk)
        remap = -np.ones(len(gv), dtype=np.int64)
        remap[used] = np.arange(len(used))
        parts[name] = Part(name, gv[used], remap[fk], colors[name],
                           "skull" if name == "upper_gums" else "jaw")

    if jaw_delta is not None:
        jaw, _ = _jaw_from_jaw_open(neutral, jaw_delta, n, lm)
    else:  # no expression data: a plausible hinge below the ears, weights from the chin
        ear = 0.5 * (neutral[lm[0]] + neutral[lm[16]])
        w = np.clip((neutral[lm[62], 1] - neutral[:n, 1]) / 15.0, 0, 1)
        jaw = JawModel(np.array([abs(ear[0]) * 0.85, ear[1] - 5, ear[2] - 25]),
                       np.array([-abs(ear[0]) * 0.85, ear[1] - 5, ear[2] - 25]), 0.0, w)

    fps: dict[str, int] = {}
    skin = neutral[:n]
    for name, idx in FP_TO_MULTIPIE68.items():
        if len(idx) == 1:
            fps[name] = int(lm[idx[0]])
        else:
            target = skin[lm[list(idx)]].mean(axis=0)
            fps[name] = int(np.argmin(np.linalg.norm(skin[:_FACE_NARROW[1]] - target, axis=1)))
    regions = _regions(neutral, lm, jaw.weights, n)
    t = Template(name="ICT Face Model (generic neutral)", vertices=skin, faces=skin_faces, uv=uv,
                 texture=None, feature_points=fps, regions=regions, parts=parts, jaw=jaw,
                 source=f"ICT Face Model Light: {path.name} (cm x 10)")
    try:
        t.validate()
    except ValueError as err:
        raise InputFileError(path, f"imported template is inconsistent: {err}") from None
    return t


def load_ict_expressions(npz_path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The ICT model's expression shapes on its skin (the vertices :func:`load_ict_template`
    keeps): ``(names (53,) ARKit-style, e.g. 'jawOpen', 'eyeBlink_L'; deltas (53, n, 3) float32
    mm; skin faces (m, 4) int64 as the template has them)``. Raises :class:`InputFileError`."""
    from app.guarded import NpzReader

    path = Path(npz_path)
    if not path.exists():
        raise InputFileError(path, "no such file")
    with NpzReader(path, "the ICT Face Model (.npz)", max_bytes=4 << 30) as d:
        for key in ("faces", "expression_names", "expression_deltas"):
            if key not in d.files:
                raise InputFileError(path, "not an ICT Face Model file with expressions",
                                     field=key)
        names = [str(s) for s in d.get("expression_names", kinds="U", ndim=1)]
        _, shp = d.header("expression_deltas")
        if len(shp) != 3 or shp[0] != len(names) or shp[1:] != (_N_VERTICES, 3):
            raise InputFileError(path, f"expected ({len(names)}, {_N_VERTICES}, 3), got {shp}",
                                 field="expression_deltas")
        deltas = d.get("expression_deltas", kinds="fiu", finite=True)[:, :_SKIN_END]
        deltas = deltas.astype(np.float32) * 10.0
        faces = d.get("faces", kinds="iu", ndim=2).astype(np.int64)
    if deltas.size and np.abs(deltas).max() > MAX_COORD_MM:
        raise InputFileError(path, "expressions move vertices by more than the model's size",
                             field="expression_deltas")
    if (faces.ndim != 2 or faces.shape[1] != 4 or len(faces) == 0 or faces.max() >= _N_VERTICES
            or faces.min() < -1):
        raise InputFileError(path, "must be (m, 4) vertex indices, m >= 1", field="faces")
    if deltas.shape != (len(names), _SKIN_END, 3):
        raise InputFileError(path, f"expected ({len(names)}, {_N_VERTICES}, 3)",
                             field="expression_deltas")
    if faces.ndim == 2 and faces.shape[1] == 4:
        faces[:, 3] = np.where(faces[:, 3] < 0, faces[:, 2], faces[:, 3])
    return names, deltas, _faces_in(faces, 0, _SKIN_END)
