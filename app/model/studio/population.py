"""The face population of the reference library: neutral shapes and textures on one topology.

**Shape model.** A face is the template deformed by a *space warp*: a sum of smooth, local,
anatomically named displacement fields (``ANATOMY``: nose length and width, jaw width, chin,
cheek fullness, cheekbones, lip thickness, brow ridge, forehead slope, jowls ...), each a Gaussian
window around a landmark of the template (mirrored left/right, so the fields are symmetric about
x = 0) times a direction, plus a few small asymmetric fields and a handful of random symmetric
low-frequency bumps for individuality. Because the warp is a function of 3D position, the
separate parts (eyeballs, teeth, tongue) are warped by the same function and stay seated.

The field coefficients are drawn as ``mean(gender, age) + roundness * ROUND + individual``:
``GENDER`` and ``AGE`` give how much each field moves per unit of gender (0 female .. 1 male)
and per 20 years of age, so the labels genuinely correlate with shape; ``ROUND`` is the
round-vs-bony axis (full cheeks and soft jaw vs. hollow temples and prominent cheekbones).

**Texture model.** The template's default texture (or flat skin) recoloured per person: skin
tone on a light-to-dark scale, redness of cheeks and lips, low-frequency blotchiness, freckles,
moles, eyebrow darkness, beard shadow for some men, age lines for older people. Texels are
located in 3D through the template's UVs so features land on the right part of the face.

**ICT population.** :func:`ict_coefficients` draws identity coefficients of a linear
morphable model (the ICT Face Model's 100 identity modes): unit-variance individual variation
plus a gender/age mean shift obtained by projecting the same anatomical gender/age fields onto
the identity modes (least squares), so labels predict shape there too.

Everything is deterministic from a seed. Units mm; x to the person's left, y up, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
from scipy.ndimage import gaussian_filter, zoom

# ------------------------------------------------------------------------------------- anchors


def anchors(template) -> dict[str, np.ndarray]:
    """Landmark positions (3,) mm that the anatomical fields hang on, from the template's MPEG-4
    feature points, with geometric fall-backs for the ones a template does not name.

    Keys: eye_l, eye_r, eyes (midpoint), nose_tip, nostril_l/_r, bridge, mouth_l/_r, mouth,
    upper_lip, lower_lip, chin, jaw_l/_r, cheek_l/_r, cheekbone_l/_r, brow_l/_r, forehead,
    temple_l/_r, jowl_l/_r, head_centre; and "scale": eyes-to-chin distance (mm, (1,) array).
    """
    v = np.asarray(template.vertices, dtype=float)
    fps = getattr(template, "feature_points", {}) or {}

    def fp(*names):
        for n in names:
            if n in fps:
                return v[int(fps[n])].copy()
        return None

    a: dict[str, np.ndarray] = {}
    nose = fp("9.3")
    if nose is None:                       # the most forward vertex of the face
        nose = v[np.argmax(v[:, 2])].copy()
    a["nose_tip"] = nose
    eye_l, eye_r = fp("3.5", "3.9", "3.7"), fp("3.6", "3.10", "3.8")
    if eye_l is None or eye_r is None:
        eye_l = nose + np.array([32.0, 38.0, -30.0])
        eye_r = nose + np.array([-32.0, 38.0, -30.0])
    a["eye_l"], a["eye_r"] = eye_l, eye_r
    eyes = 0.5 * (eye_l + eye_r)
    a["eyes"] = eyes
    chin = fp("2.10", "2.1")
    if chin is None:
        chin = nose + np.array([0.0, -70.0, -15.0])
    a["chin"] = chin
    s = float(np.linalg.norm(eyes - chin))
    a["scale"] = np.array([s])
    k = s / 110.0                          # offsets below are for an eyes-to-chin of 110 mm
    ml, mr = fp("8.3", "2.4"), fp("8.4", "2.5")
    if ml is None or mr is None:
        m = nose + np.array([0.0, -30.0, -5.0]) * k
        ml, mr = m + np.array([25.0, 0, -8.0]) * k, m + np.array([-25.0, 0, -8.0]) * k
    a["mouth_l"], a["mouth_r"] = ml, mr
    a["mouth"] = 0.5 * (ml + mr)
    a["upper_lip"] = fp("8.1") if fp("8.1") is not None else a["mouth"] + np.array([0, 4.0, 3.0]) * k
    a["lower_lip"] = fp("8.2") if fp("8.2") is not None else a["mouth"] + np.array([0, -5.0, 2.0]) * k
    nl, nr = fp("9.1", "9.15"), fp("9.2", "9.16")
    if nl is None or nr is None:
        nl = nose + np.array([14.0, -8.0, -12.0]) * k
        nr = nose + np.array([-14.0, -8.0, -12.0]) * k
    a["nostril_l"], a["nostril_r"] = nl, nr
    a["bridge"] = np.array([0.0, eyes[1], 0.0]) + np.array([0, 0, nose[2] - 18.0 * k])
    jl, jr = fp("2.13"), fp("2.14")
    if jl is None or jr is None:
        jl = np.array([60.0 * k, chin[1] + 30.0 * k, chin[2] - 70.0 * k])
        jr = jl * np.array([-1.0, 1.0, 1.0])
    a["jaw_l"], a["jaw_r"] = jl, jr
    for side, sx in (("l", 1.0), ("r", -1.0)):
        eye = a[f"eye_{side}"]
        cheek = fp("5.1" if side == "l" else "5.2")
        if cheek is None:
            cheek = np.array([sx * 42.0 * k, 0.5 * (eye[1] + a["mouth"][1]) - 4 * k,
                              nose[2] - 38.0 * k])
        a[f"cheek_{side}"] = cheek
        bone = fp("5.3" if side == "l" else "5.4")
        if bone is None:
            bone = np.array([sx * 50.0 * k, eye[1] - 18.0 * k, eye[2] - 8.0 * k])
        a[f"cheekbone_{side}"] = bone
        brow = fp("4.3" if side == "l" else "4.4")
        if brow is None:
            brow = eye + np.array([0.0, 14.0 * k, 8.0 * k])
        a[f"brow_{side}"] = brow
        a[f"temple_{side}"] = np.array([sx * 62.0 * k, eye[1] + 12.0 * k, eye[2] - 35.0 * k])
        a[f"jowl_{side}"] = np.array([sx * 45.0 * k, a["mouth"][1] - 12.0 * k,
                                      a["mouth"][2] - 28.0 * k])
    fh = fp("11.1")
    if fh is None:
        fh = np.array([0.0, eyes[1] + 55.0 * k, eyes[2] + 2.0 * k])
    a["forehead"] = fh
    a["head_centre"] = np.array([0.0, eyes[1], eyes[2] - 80.0 * k])
    return a


# ------------------------------------------------------------------------------- field catalogue
@dataclass(frozen=True)
class FieldSpec:
    """One anatomical field: Gaussian window(s) around ``anchor`` (s.d. ``sigma`` (3,) mm, times
    the face scale) and a displacement of ``amplitude`` mm (at coefficient 1) along ``direction``.

    direction: "x", "y", "z" (mirrored copies flip x), "radial" (outwards from the vertical axis
    of the head, in the xz plane), "scale" (away from the anchor, relative: amplitude = fraction),
    "scale_x" / "scale_y" (one axis of that). ``mirrored``: the anchor has _l/_r versions and
    both are used with x mirrored; ``symmetric=False`` marks the small asymmetric fields.
    """

    name: str
    anchor: str
    sigma: tuple[float, float, float]
    direction: str
    amplitude: float
    mirrored: bool = False
    symmetric: bool = True
    vector: tuple[float, float, float] | None = None


ANATOMY: tuple[FieldSpec, ...] = (
    FieldSpec("head_size", "head_centre", (400, 400, 400), "scale", 0.025),
    FieldSpec("face_width", "mouth", (60, 45, 60), "scale_x", 0.05),
    FieldSpec("lower_face_length", "chin", (55, 35, 60), "y", -4.5),
    FieldSpec("jaw_width", "jaw", (22, 25, 30), "x", 4.5, mirrored=True),
    FieldSpec("chin_forward", "chin", (18, 14, 18), "z", 3.5),
    FieldSpec("chin_width", "chin", (20, 14, 18), "scale_x", 0.12),
    FieldSpec("nose_length", "nose_tip", (12, 16, 14), "z", 3.5),
    FieldSpec("nose_width", "nostril", (8, 8, 10), "x", 2.5, mirrored=True),
    FieldSpec("nose_bridge", "bridge", (9, 18, 10), "z", 2.0),
    FieldSpec("nose_tip_up", "nose_tip", (12, 10, 12), "y", 2.0),
    FieldSpec("cheek_fullness", "cheek", (16, 18, 16), "radial", 4.5, mirrored=True),
    FieldSpec("cheekbones", "cheekbone", (16, 12, 14), "radial", 2.5, mirrored=True),
    FieldSpec("upper_lip_thickness", "upper_lip", (16, 6, 7), None, 1.5,
              vector=(0.0, 0.45, 0.9)),
    FieldSpec("lower_lip_thickness", "lower_lip", (16, 6, 7), None, 1.8,
              vector=(0.0, -0.45, 0.9)),
    FieldSpec("mouth_width", "mouth", (8, 9, 10), "x", 2.5, mirrored=True),
    FieldSpec("brow_ridge", "brow", (18, 9, 12), "z", 3.0, mirrored=True),
    FieldSpec("forehead_slope", "forehead", (45, 25, 25), "z", -5.0),
    FieldSpec("jowls", "jowl", (14, 12, 16), None, 3.0, mirrored=True, vector=(0.3, -0.95, 0.0)),
    FieldSpec("temple_hollow", "temple", (14, 16, 16), "radial", -2.0, mirrored=True),
    # small asymmetries (person's left side only or a lateral shift)
    FieldSpec("nose_deviation", "nose_tip", (10, 22, 14), "x", 1.5, symmetric=False),
    FieldSpec("chin_deviation", "chin", (25, 16, 20), "x", 1.5, symmetric=False),
    FieldSpec("cheek_asymmetry", "cheek_l", (18, 20, 18), "radial", 1.5, symmetric=False),
    FieldSpec("brow_asymmetry", "brow_l", (14, 6, 10), "y", 1.5, symmetric=False),
)
FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in ANATOMY)

# Mean coefficient shift per unit gender (0 female .. 1 male, centred at 0.5) ...
GENDER: dict[str, float] = {
    "head_size": 1.6, "face_width": 0.6, "lower_face_length": 0.9, "jaw_width": 1.3,
    "chin_forward": 0.7, "chin_width": 0.8, "nose_length": 0.8, "nose_width": 0.9,
    "nose_bridge": 1.0, "cheek_fullness": -0.8, "cheekbones": 0.3,
    "upper_lip_thickness": -0.6, "lower_lip_thickness": -0.5, "mouth_width": 0.4,
    "brow_ridge": 1.8, "forehead_slope": 1.2, "temple_hollow": 0.3,
}
# ... per 20 years of age above 40 ...
AGE: dict[str, float] = {
    "nose_length": 0.9, "nose_tip_up": -1.0, "upper_lip_thickness": -1.1,
    "lower_lip_thickness": -0.9, "cheek_fullness": -0.5, "cheekbones": 0.5, "jowls": 1.6,
    "temple_hollow": 1.2, "lower_face_length": 0.4, "brow_ridge": 0.3,
}
# ... and per unit of "roundness" (round, full face > 0; bony, angular face < 0).
ROUND: dict[str, float] = {
    "cheek_fullness": 1.0, "cheekbones": -0.8, "temple_hollow": -0.7, "jaw_width": 0.4,
    "chin_forward": -0.3, "face_width": 0.5,
}
ASYMMETRY_SD = 0.35          # s.d. of the asymmetric coefficients (symmetric ones: 1.0 * INDIVIDUAL_SD)
INDIVIDUAL_SD = 0.9
N_BUMPS = 8                  # random symmetric low-frequency bumps per face
BUMP_SIGMA_MM = 18.0
BUMP_AMPLITUDE_MM = 1.2


def _window(points: np.ndarray, centre: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    d = (points - centre[None]) / sigma[None]
    return np.exp(-0.5 * (d ** 2).sum(axis=1))


def field_basis(template, points: np.ndarray | None = None) -> np.ndarray:
    """(F, n, 3) displacement of ``points`` (n, 3) (default: the skin) at coefficient 1 of each
    field of ``ANATOMY`` (mm), for the template's landmarks."""
    a = anchors(template)
    p = np.asarray(template.vertices if points is None else points, dtype=float)
    k = float(a["scale"][0]) / 110.0
    out = np.zeros((len(ANATOMY), p.shape[0], 3))
    centre_axis = a["head_centre"]
    for i, f in enumerate(ANATOMY):
        sig = np.asarray(f.sigma, dtype=float) * k
        if f.mirrored:
            copies = [(a[f"{f.anchor}_l"], 1.0), (a[f"{f.anchor}_r"], -1.0)]
        else:
            copies = [(a[f.anchor], 1.0)]
        for c, sx in copies:
            w = _window(p, c, sig)
            if f.direction == "x":
                d = np.tile([sx, 0.0, 0.0], (p.shape[0], 1))
            elif f.direction == "y":
                d = np.tile([0.0, 1.0, 0.0], (p.shape[0], 1))
            elif f.direction == "z":
                d = np.tile([0.0, 0.0, 1.0], (p.shape[0], 1))
            elif f.direction == "radial":
                r = p - centre_axis[None]
                r[:, 1] = 0.0
                d = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-9)
            elif f.direction in ("scale", "scale_x", "scale_y"):
                d = p - c[None]
                if f.direction == "scale_x":
                    d[:, 1:] = 0.0
                elif f.direction == "scale_y":
                    d[:, [0, 2]] = 0.0
            else:
                vec = np.asarray(f.vector, dtype=float)
                vec = vec / np.linalg.norm(vec) * np.array([sx, 1.0, 1.0])
                d = np.tile(vec, (p.shape[0], 1))
            out[i] += f.amplitude * w[:, None] * d
    return out


# ---------------------------------------------------------------------------------- face params
@dataclass
class FaceParams:
    """Everything that defines one face (compact; the shape and texture derive from it).

    coefficients: (F,) field coefficients in ``FIELD_NAMES`` order; bumps: (N_BUMPS, 4) rows of
    (vertex index of the bump centre on the person's left, amplitude mm, sigma mm, unused 0);
    texture: the texture parameters (see :func:`sample_texture_params`).
    """

    gender: float
    age: float
    roundness: float
    coefficients: np.ndarray
    bumps: np.ndarray
    texture: dict = field(default_factory=dict)


def mean_coefficients(gender: float, age: float, roundness: float = 0.0) -> np.ndarray:
    """(F,) the coefficients the labels predict (no individual variation)."""
    g = 2.0 * (float(gender) - 0.5)
    t = (float(age) - 40.0) / 20.0
    return np.array([GENDER.get(n, 0.0) * g + AGE.get(n, 0.0) * t + ROUND.get(n, 0.0) * roundness
                     for n in FIELD_NAMES])


def sample_face(rng: np.random.Generator, template_n: int, *, gender: float, age: float,
                face_vertices: np.ndarray | None = None) -> FaceParams:
    """One random face with the given labels. ``face_vertices``: vertex indices on the
    person's left half of the face where random bumps may sit (default: any vertex)."""
    roundness = float(np.clip(rng.normal(0.0, 1.0), -2.2, 2.2))
    coef = mean_coefficients(gender, age, roundness)
    sd = np.array([INDIVIDUAL_SD if f.symmetric else ASYMMETRY_SD for f in ANATOMY])
    coef = coef + rng.normal(0.0, 1.0, size=coef.size) * sd
    pool = np.arange(template_n) if face_vertices is None or len(face_vertices) == 0 else \
        np.asarray(face_vertices)
    centres = rng.choice(pool, size=N_BUMPS, replace=True)
    bumps = np.zeros((N_BUMPS, 4))
    bumps[:, 0] = centres
    bumps[:, 1] = rng.normal(0.0, BUMP_AMPLITUDE_MM, size=N_BUMPS)
    bumps[:, 2] = BUMP_SIGMA_MM * rng.uniform(0.7, 1.4, size=N_BUMPS)
    return FaceParams(gender=float(gender), age=float(age), roundness=roundness,
                      coefficients=coef, bumps=bumps,
                      texture=sample_texture_params(rng, gender=gender, age=age))


def warp_points(template, params: FaceParams, points: np.ndarray,
                basis: np.ndarray | None = None) -> np.ndarray:
    """``points`` (m, 3) moved by the face's space warp (the same warp as the skin)."""
    p = np.asarray(points, dtype=float)
    if basis is None:
        basis = field_basis(template, p)
    out = p + np.einsum("f,fnd->nd", params.coefficients, basis)
    a = anchors(template)
    centre_axis = a["head_centre"]
    v = np.asarray(template.vertices, dtype=float)
    k = float(a["scale"][0]) / 110.0
    for vi, amp, sig, _ in params.bumps:
        c = v[int(vi)]
        for cc in (c, c * np.array([-1.0, 1.0, 1.0])):
            w = _window(p, cc, np.full(3, sig * k))
            r = p - centre_axis[None]
            r[:, 1] = 0.0
            d = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-9)
            out += amp * w[:, None] * d
    return out


def face_shape(template, params: FaceParams, basis: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) neutral skin of the face (mm)."""
    return warp_points(template, params, template.vertices, basis)


def left_face_vertices(template) -> np.ndarray:
    """Skin vertices on the person's left half of the face region (bump centres)."""
    v = np.asarray(template.vertices, dtype=float)
    face = (getattr(template, "regions", {}) or {}).get("face")
    idx = np.arange(len(v)) if face is None or len(face) == 0 else np.asarray(face)
    return idx[v[idx, 0] > 2.0]


# ------------------------------------------------------------------------------------ textures
SKIN_TONES = np.array([      # light .. dark, sRGB (a Fitzpatrick-like scale)
    [246, 214, 192], [234, 190, 160], [214, 160, 124], [180, 124, 88],
    [134, 88, 60], [92, 60, 42],
], dtype=float)


def sample_texture_params(rng: np.random.Generator, *, gender: float, age: float) -> dict:
    """Texture parameters of one person (plain floats, JSON-ready)."""
    male = float(gender) >= 0.5
    return {
        "tone": float(rng.uniform(0.0, 1.0)),
        "redness": float(rng.uniform(0.0, 1.0)),
        "blotch": float(rng.uniform(0.2, 1.0)),
        "freckles": float(rng.uniform(0.0, 1.0) ** 3),
        "moles": float(rng.integers(0, 6)),
        "brow_darkness": float(rng.uniform(0.3, 1.0)),
        "beard": float(rng.uniform(0.2, 1.0) if male and rng.uniform() < 0.7 else 0.0),
        "lines": float(np.clip((float(age) - 30.0) / 45.0, 0.0, 1.0)),
        "seed": int(rng.integers(0, 2 ** 31 - 1)),
    }


def _skin_reference(texture: np.ndarray) -> np.ndarray:
    """(3,) typical skin colour of a texture: the median of its bright, reddish texels."""
    t = texture.reshape(-1, 3)
    lum = t.mean(axis=1)
    cand = t[(lum > np.quantile(lum, 0.4)) & (t[:, 0] >= t[:, 2])]
    return np.median(cand if len(cand) else t, axis=0)


_TEXEL_CACHE: dict[tuple, np.ndarray] = {}


def texel_positions(template, size: tuple[int, int]) -> np.ndarray:
    """(h, w, 3) rest 3D position of every texel (through the template UVs; texels outside the
    UV layout get the nearest vertex). Cached per template and size."""
    key = (id(template), getattr(template, "name", ""), size)
    if key in _TEXEL_CACHE:
        return _TEXEL_CACHE[key]
    h, w = size
    uv = np.asarray(template.uv, dtype=float)
    v = np.asarray(template.vertices, dtype=float)
    gu, gv = np.meshgrid((np.arange(w) + 0.5) / w, 1.0 - (np.arange(h) + 0.5) / h)
    q = np.stack([gu.ravel(), gv.ravel()], axis=1)
    lin = LinearNDInterpolator(uv, v)(q)
    bad = ~np.isfinite(lin[:, 0])
    if bad.any():
        lin[bad] = NearestNDInterpolator(uv, v)(q[bad])
    out = lin.reshape(h, w, 3)
    _TEXEL_CACHE.clear()
    _TEXEL_CACHE[key] = out
    return out


def face_texture(template, params: FaceParams, size: tuple[int, int] | None = None) -> np.ndarray:
    """(h, w, 3) uint8 texture of the face (same UV layout as the template).

    ``size`` defaults to the template texture's size (or 256 x 256 without one)."""
    tex0 = getattr(template, "texture", None)
    if size is None:
        size = tex0.shape[:2] if tex0 is not None else (256, 256)
    h, w = size
    tp = params.texture
    rng = np.random.default_rng(int(tp.get("seed", 0)))
    pos = texel_positions(template, (h, w))
    a = anchors(template)
    k = float(a["scale"][0]) / 110.0
    tone = float(tp.get("tone", 0.3)) * (len(SKIN_TONES) - 1)
    i0 = int(min(np.floor(tone), len(SKIN_TONES) - 2))
    base = SKIN_TONES[i0] + (tone - i0) * (SKIN_TONES[i0 + 1] - SKIN_TONES[i0])
    if tex0 is not None:
        t0 = np.asarray(tex0, dtype=float)
        if t0.shape[:2] != (h, w):
            t0 = zoom(t0, (h / t0.shape[0], w / t0.shape[1], 1), order=1)
        # recolour the skin, keep the painted detail (brows, lips) as a relative modulation and
        # leave what is much darker than skin (hair) alone
        skin_ref = _skin_reference(t0)
        recol = t0 / np.maximum(skin_ref, 1.0)[None, None] * base[None, None]
        rel = t0.mean(axis=-1) / max(float(skin_ref.mean()), 1.0)
        keep = np.clip((0.55 - rel) / 0.15, 0.0, 1.0)[..., None]         # 1 on (dark) hair
        img = keep * t0 + (1.0 - keep) * recol
    else:
        img = np.tile(base, (h, w, 1))
    flat = pos.reshape(-1, 3)

    def win(name, sigma):
        return _window(flat, a[name], np.asarray(sigma, dtype=float) * k).reshape(h, w)

    # blotchiness: low-frequency luminance noise
    noise = zoom(rng.normal(0, 1, (16, 16)), (h / 16, w / 16), order=3)[:h, :w]
    img *= (1.0 + 0.035 * float(tp.get("blotch", 0.5)) * noise)[..., None]
    # cheeks and lips redness
    red = float(tp.get("redness", 0.5))
    cheeks = win("cheek_l", (18, 16, 18)) + win("cheek_r", (18, 16, 18))
    lips = win("mouth", (20, 7, 12))
    if tex0 is not None:
        # only where the template paints the red lip: a window alone tints the skin around the
        # mouth, which shows as lip colour spreading towards the chin when the lips move
        red0 = t0[..., 0] - t0[..., 1]
        lips = lips * np.clip((red0 - (skin_ref[0] - skin_ref[1]) - 15.0) / 20.0, 0.0, 1.0)
    tint = np.array([1.0, 0.82, 0.82])
    for m, s in ((cheeks, 0.10 * red), (lips, 0.22 + 0.1 * red)):
        img *= (1.0 + m[..., None] * s * (tint[None, None] - 1.0) / 0.18)
    # eyebrows: darker band above the eyes
    brows = win("brow_l", (16, 3.5, 12)) + win("brow_r", (16, 3.5, 12))
    img *= (1.0 - 0.45 * float(tp.get("brow_darkness", 0.6)) * np.clip(brows, 0, 1))[..., None]
    # beard shadow: chin, jaw and upper lip, below the mouth corners' cheeks
    beard = float(tp.get("beard", 0.0))
    if beard > 0:
        bw = np.clip(win("chin", (40, 28, 40)) + 0.7 * win("upper_lip", (22, 6, 14))
                     + win("jowl_l", (16, 18, 20)) + win("jowl_r", (16, 18, 20)), 0, 1)
        grain = np.clip(rng.normal(1.0, 0.35, (h, w)), 0.3, 1.7)
        shade = np.array([0.62, 0.64, 0.7])
        img *= 1.0 - (bw * grain * 0.6 * beard)[..., None] * (1.0 - shade[None, None])
    # age lines on the forehead and crow's feet
    lines = float(tp.get("lines", 0.0))
    if lines > 0:
        fh = win("forehead", (40, 14, 30))
        stripes = 0.5 + 0.5 * np.cos(2 * np.pi * (flat[:, 1].reshape(h, w) - a["forehead"][1])
                                     / (6.0 * k))
        img *= (1.0 - 0.08 * lines * fh * stripes ** 6)[..., None]
    # freckles and moles: small dark spots around the nose/cheeks, anywhere on the face
    face_w = win("nose_tip", (55, 45, 60))
    n_fr = int(400 * float(tp.get("freckles", 0.0)))
    spots = np.zeros((h, w))
    if n_fr:
        cand = np.flatnonzero(rng.uniform(size=h * w) < (win("nose_tip", (35, 20, 40)).ravel()
                                                         * n_fr / (h * w) * 8))
        spots.flat[cand] = rng.uniform(0.3, 0.8, size=cand.size)
    for _ in range(int(tp.get("moles", 0))):
        cand = np.flatnonzero(face_w.ravel() > 0.4)
        if cand.size:
            spots.flat[rng.choice(cand)] = 3.0
    if spots.any():
        spots = np.clip(gaussian_filter(spots, 0.8 * max(h, w) / 512), 0, 1)
        img *= (1.0 - 0.35 * spots[..., None] * np.array([0.8, 1.0, 1.1])[None, None])
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------- population
def draw_labels(n: int, rng: np.random.Generator) -> list[tuple[float, float]]:
    """(gender, age) for ``n`` faces: alternating female/male, ages 18..75 spread over the list
    (stratified, then jittered) so every subset of consecutive faces is balanced."""
    out = []
    for i in range(n):
        gender = float(i % 2)
        stratum = (i // 2) % 5
        age = 18.0 + (stratum + rng.uniform()) * (75.0 - 18.0) / 5.0
        out.append((gender, float(round(age, 1))))
    return out


def ict_coefficients(rng: np.random.Generator, gender: float, age: float,
                     label_directions: np.ndarray, *, n_modes: int, roundness: float = 0.0,
                     individual_sd: float = 0.8) -> np.ndarray:
    """(n_modes,) identity coefficients of a linear morphable model for one labelled face:
    ``label_directions`` (3, n_modes) rows = coefficients per unit gender / per 20 years of age /
    per unit roundness (from :func:`label_directions_in_modes`) plus ``individual_sd`` noise."""
    g = 2.0 * (float(gender) - 0.5)
    t = (float(age) - 40.0) / 20.0
    return (np.array([g, t, float(roundness)]) @ label_directions
            + rng.normal(0.0, individual_sd, n_modes))


def label_directions_in_modes(template, modes: np.ndarray, *, ridge: float = 1e-2) -> np.ndarray:
    """(3, M) identity coefficients that best reproduce the gender, age and roundness
    displacement of the anatomical fields on the template, by ridge least squares onto the
    identity modes ``modes`` (M, n, 3) mm (displacements per unit coefficient)."""
    basis = field_basis(template)                                          # (F, n, 3)
    targets = np.stack([
        np.einsum("f,fnd->nd", np.array([GENDER.get(n, 0.0) for n in FIELD_NAMES]), basis),
        np.einsum("f,fnd->nd", np.array([AGE.get(n, 0.0) for n in FIELD_NAMES]), basis),
        np.einsum("f,fnd->nd", np.array([ROUND.get(n, 0.0) for n in FIELD_NAMES]), basis),
    ])                                                                      # (3, n, 3)
    a = modes.reshape(modes.shape[0], -1)                                   # (M, 3n)
    gram = a @ a.T
    lam = ridge * np.trace(gram) / gram.shape[0]
    rhs = a @ targets.reshape(3, -1).T                                      # (M, 3)
    return np.linalg.solve(gram + lam * np.eye(gram.shape[0]), rhs).T
