"""Regions of the face for describing deformation modes: names and locality (SPEC step 5).

:func:`face_regions` splits the template's face into seven regions -- upper lip, lower lip, lip
corners, jaw/chin, cheeks, nose, brows -- from its lip regions and MPEG-4 feature points (lip
corners 8.3/8.4, nose tip 9.3, nose base 9.15, pupils 3.5/3.6). :func:`mode_locality` is the share
of a mode's displacement energy inside its most-moved region; :func:`mode_name` names a mode by
that region and the direction it moves ("jaw opening", "lip rounding", ...).

Units: mm. Axes: x to the person's left, y up, z forward.
"""

from __future__ import annotations

import numpy as np

REGIONS: tuple[str, ...] = ("upper lip", "lower lip", "lip corners", "jaw/chin", "cheeks", "nose",
                            "brows")

#: (region, direction) -> name; directions: up, down, forward, back, out (away from the midline
#: on both sides), in (towards it), left, right (the person's left and right)
_NAMES: dict[tuple[str, str], str] = {
    ("upper lip", "up"): "upper lip raise", ("upper lip", "down"): "upper lip lowering",
    ("upper lip", "forward"): "upper lip protrusion", ("upper lip", "back"): "upper lip tuck",
    ("upper lip", "out"): "upper lip stretch", ("upper lip", "in"): "upper lip narrowing",
    ("lower lip", "up"): "lower lip raise", ("lower lip", "down"): "lower lip drop",
    ("lower lip", "forward"): "lower lip protrusion", ("lower lip", "back"): "lower lip tuck",
    ("lower lip", "out"): "lower lip stretch", ("lower lip", "in"): "lower lip narrowing",
    ("lip corners", "in"): "lip rounding", ("lip corners", "out"): "lip widening",
    ("lip corners", "up"): "lip corners up", ("lip corners", "down"): "lip corners down",
    ("lip corners", "forward"): "lip corners forward", ("lip corners", "back"): "lip corners back",
    ("jaw/chin", "down"): "jaw opening", ("jaw/chin", "up"): "jaw closing",
    ("jaw/chin", "forward"): "chin forward", ("jaw/chin", "back"): "chin back",
    ("jaw/chin", "out"): "jaw widening", ("jaw/chin", "in"): "jaw narrowing",
    ("cheeks", "out"): "cheeks out", ("cheeks", "in"): "cheeks in", ("cheeks", "up"): "cheek raise",
    ("cheeks", "down"): "cheeks down", ("cheeks", "forward"): "cheeks forward",
    ("cheeks", "back"): "cheeks back",
    ("nose", "up"): "nose raise", ("nose", "down"): "nose down", ("nose", "forward"): "nose forward",
    ("nose", "back"): "nose back", ("nose", "out"): "nostril flare", ("nose", "in"): "nose narrowing",
    ("brows", "up"): "brow raise", ("brows", "down"): "brow lowering",
    ("brows", "forward"): "brows forward", ("brows", "back"): "brows back",
    ("brows", "out"): "brows apart", ("brows", "in"): "brows together",
}


def _fp(template, name: str) -> np.ndarray | None:
    i = template.feature_points.get(name)
    return None if i is None else np.asarray(template.vertices[i], dtype=np.float64)


def face_regions(template, vertices: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The seven regions of :data:`REGIONS` as disjoint (k,) int64 vertex index arrays.

    Only vertices of the template's ``face`` region are assigned (all vertices when it has
    none). ``vertices`` (n, 3) mm: the neutral shape to measure on (default: the template's).
    """
    v = np.asarray(template.vertices if vertices is None else vertices, dtype=np.float64)
    n = len(v)
    regions = getattr(template, "regions", {}) or {}

    def reg(name: str) -> np.ndarray:
        r = regions.get(name)
        return np.zeros(0, dtype=np.int64) if r is None else np.asarray(r, dtype=np.int64)

    face = reg("face")
    in_face = np.zeros(n, bool)
    in_face[face if len(face) else np.arange(n)] = True
    lips = reg("lips")
    mouth_y = float(v[lips, 1].mean()) if len(lips) else float(np.median(v[:, 1]))
    cl, cr = _fp(template, "8.3"), _fp(template, "8.4")
    if cl is None or cr is None:
        xs = v[lips, 0] if len(lips) else np.array([-25.0, 25.0])
        cl = np.array([xs.max(), mouth_y, v[:, 2].max() - 25])
        cr = np.array([xs.min(), mouth_y, v[:, 2].max() - 25])
    corner_x = 0.5 * (abs(cl[0]) + abs(cr[0]))
    nose_tip = _fp(template, "9.3")
    if nose_tip is None:
        nose_tip = v[np.argmax(np.where(in_face, v[:, 2], -np.inf))]
    nose_base = _fp(template, "9.15")
    nose_base_y = float(nose_base[1]) if nose_base is not None else mouth_y + 0.5 * (
        nose_tip[1] - mouth_y)
    eyes = [p for p in (_fp(template, "3.5"), _fp(template, "3.6")) if p is not None]
    eye_y = float(np.mean([p[1] for p in eyes])) if eyes else float(nose_tip[1] + 30)
    corner_r = max(6.0, 0.3 * corner_x)
    x, y = v[:, 0], v[:, 1]
    label = np.full(n, -1)
    near_corner = (np.linalg.norm(v - cl, axis=1) < corner_r) | (np.linalg.norm(v - cr, axis=1)
                                                                  < corner_r)
    upper = np.zeros(n, bool)
    upper[reg("upper_lip")] = True
    upper |= (y >= mouth_y) & (y < nose_base_y) & (np.abs(x) < corner_x)
    lower = np.zeros(n, bool)
    lower[reg("lower_lip")] = True
    lower |= (y < mouth_y) & (y > mouth_y - 14.0) & (np.abs(x) < corner_x)
    jaw_w = getattr(getattr(template, "jaw", None), "weights", None)
    jawish = (y < mouth_y - 14.0) & (np.abs(x) < corner_x + 25.0)
    if jaw_w is not None and len(jaw_w) == n:
        jawish |= (np.asarray(jaw_w) > 0.5) & (y < mouth_y)
    nose = (np.abs(x) < 20.0) & (y >= nose_base_y - 1.0) & (y < eye_y) & (
        np.linalg.norm(v - nose_tip, axis=1) < 40.0)
    brows = y > eye_y + 8.0
    order = [("lip corners", near_corner), ("upper lip", upper), ("lower lip", lower),
             ("jaw/chin", jawish), ("nose", nose), ("brows", brows)]
    for name, mask in order:
        label[(label < 0) & mask & in_face] = REGIONS.index(name)
    label[(label < 0) & in_face] = REGIONS.index("cheeks")
    return {name: np.nonzero(label == k)[0] for k, name in enumerate(REGIONS)}


def region_energy(mode: np.ndarray, regions: dict[str, np.ndarray]) -> dict[str, float]:
    """Share of the displacement energy (sum of squared mm) of an (n, 3) mode in each region
    (of the energy over all n vertices)."""
    e = np.sum(np.asarray(mode, dtype=np.float64) ** 2, axis=1)
    total = float(e.sum()) or 1.0
    return {name: float(e[idx].sum()) / total for name, idx in regions.items()}


def mode_locality(mode: np.ndarray, regions: dict[str, np.ndarray]) -> tuple[str, float]:
    """``(region, share)``: the most-moved region of an (n, 3) mode and the share of the mode's
    displacement energy inside it (1: entirely local)."""
    shares = region_energy(mode, regions)
    best = max(shares, key=shares.get)
    return best, shares[best]


def mode_direction(mode: np.ndarray, idx: np.ndarray, neutral: np.ndarray) -> str:
    """The main direction (up, down, forward, back, out, in, left, right) of an (n, 3) mode on
    the vertices ``idx`` of the (n, 3) ``neutral`` face: the largest of the mean vertical, depth,
    outward (x mirrored on the person's right) and sideways displacement."""
    d = np.asarray(mode, dtype=np.float64)[idx]
    x = np.asarray(neutral, dtype=np.float64)[idx, 0]
    side = np.sign(x) * (np.abs(x) > 2.0)
    comps = {"vertical": d[:, 1].mean(), "depth": d[:, 2].mean(),
             "outward": (d[:, 0] * side).mean(), "sideways": d[:, 0].mean()}
    key = max(comps, key=lambda k: abs(comps[k]))
    val = comps[key]
    return {"vertical": ("up", "down"), "depth": ("forward", "back"), "outward": ("out", "in"),
            "sideways": ("left", "right")}[key][0 if val >= 0 else 1]


def mouth_features(mode: np.ndarray, template) -> dict[str, float] | None:
    """What an (n, 3) mode does to the mouth, in mm (None without the lip and chin FPs):
    ``jaw`` chin 2.10 down; ``width`` lip corners 8.3/8.4 outwards; ``protrusion`` lip
    middles 8.1/8.2 forward; ``upper lip`` 8.1 up; ``lower lip`` 8.2 up relative to the chin."""
    fp = template.feature_points
    if not all(k in fp for k in ("8.1", "8.2", "8.3", "8.4", "2.10")):
        return None
    m = np.asarray(mode, dtype=np.float64)
    left, right = m[fp["8.3"]], m[fp["8.4"]]
    if template.vertices[fp["8.3"]][0] < template.vertices[fp["8.4"]][0]:
        left, right = right, left
    chin = m[fp["2.10"]]
    return {"jaw": -chin[1], "width": 0.5 * (left[0] - right[0]),
            "protrusion": 0.5 * (m[fp["8.1"]][2] + m[fp["8.2"]][2]),
            "upper lip": m[fp["8.1"]][1], "lower lip": m[fp["8.2"]][1] - chin[1]}


_ACTION_NAMES = {"jaw": ("jaw opening", "jaw closing"), "width": ("lip widening", "lip rounding"),
                 "protrusion": ("lip protrusion", "lip retraction"),
                 "upper lip": ("upper lip raise", "upper lip lowering"),
                 "lower lip": ("lower lip raise", "lower lip drop")}
_SHORT = {"jaw": ("jaw open", "jaw closed"), "width": ("lips wide", "lips round"),
          "protrusion": ("lips forward", "lips back"), "upper lip": ("upper lip up",
                                                                     "upper lip down"),
          "lower lip": ("lower lip up", "lower lip down")}


def mode_name(mode: np.ndarray, regions: dict[str, np.ndarray], neutral: np.ndarray,
              template=None) -> str:
    """A human name for an (n, 3) mode.

    With a template that has the lip and chin FPs and a mode that moves mostly the mouth (lips,
    corners, jaw/chin hold over half its energy): the strongest of the mouth actions of
    :func:`mouth_features` ("jaw opening", "lip rounding" = corners inwards, "lip protrusion",
    "upper lip raise", "lower lip drop", ...), plus the second one after "+" when it is at least
    60 % as strong. Otherwise its most-moved region and that region's direction.
    """
    shares = region_energy(mode, regions)
    mouthy = sum(shares.get(r, 0.0) for r in ("upper lip", "lower lip", "lip corners",
                                               "jaw/chin"))
    feats = mouth_features(mode, template) if template is not None else None
    if feats is not None and mouthy > 0.5:
        order = sorted(feats, key=lambda k: -abs(feats[k]))
        top = order[0]
        name = _ACTION_NAMES[top][0 if feats[top] >= 0 else 1]
        second = order[1]
        if abs(feats[second]) >= 0.6 * abs(feats[top]):
            name += " + " + _SHORT[second][0 if feats[second] >= 0 else 1]
        return name
    region, _ = mode_locality(mode, regions)
    direction = mode_direction(mode, regions[region], neutral)
    if direction in ("left", "right"):
        return f"{region} to the {direction}"
    return _NAMES.get((region, direction), f"{region} {direction}")


def unique_names(names: list[str]) -> tuple[str, ...]:
    """Repeated names get a number: ["jaw opening", "jaw opening"] -> [..., "jaw opening 2"]."""
    seen: dict[str, int] = {}
    out = []
    for nm in names:
        seen[nm] = seen.get(nm, 0) + 1
        out.append(nm if seen[nm] == 1 else f"{nm} {seen[nm]}")
    return tuple(out)
