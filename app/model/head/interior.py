"""Colours of the inside of the mouth, computed from a template's rest shape (no geometry changes).

A renderer or an exporter multiplies its usual colours by these per-vertex factors:

* the skin: 1 outside the mouth; inside the mouth cavity (region ``inner_mouth``) the colour
  darkens with the depth behind the inner lip contour, to near black at the throat (the light
  that reaches into a mouth falls off quickly). Without a texture the cavity also takes a
  mucosa colour instead of the plain skin colour (:attr:`InteriorShading.skin_plain`).
* the teeth: off-white crowns with a gum-coloured band at the root end of every tooth (the top
  of an upper tooth, the bottom of a lower one), darker towards the molars;
* the gums and the tongue: their own colour, darker the deeper they lie in the mouth.

Every factor is in [0, 1] and applies to the part's :attr:`~app.model.head.template.Part.color`
(or the skin's texture / plain colour), so ``part.color * factor`` is the drawn colour and a
glTF ``COLOR_0`` of the factors times the material's base colour gives the same one. The factors
follow the vertices: a part moved by the jaw keeps its colours. Works on any template that names
the required regions (the built-in head and the ICT Face Model).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from app.model.head.template import Template

__all__ = ["CAVITY_FLOOR", "GUM_COLOR", "MUCOSA_COLOR", "InteriorShading", "cavity_shade",
           "interior_shading"]

#: the plain (untextured) colour of the mouth lining, 0..1
MUCOSA_COLOR = (0.62, 0.27, 0.29)
#: the gum colour painted at the root end of the teeth, 0..1
GUM_COLOR = (0.80, 0.45, 0.45)
#: how dark the deepest part of the cavity gets (share of its lit colour)
CAVITY_FLOOR = 0.10
#: depth (mm behind the inner lip contour) over which the cavity's light falls to 1/e
CAVITY_FALLOFF_MM = 22.0
#: the same for the teeth, gums and tongue (they stand in front of the cavity walls)
PART_FALLOFF_MM = 30.0
PART_FLOOR = 0.30
#: the soft parts (gums, tongue) lie in the mouth's shade even at the front
SOFT_SHADE = 0.78
#: the gum band: share of a tooth's height (from its root end) that is gum-coloured
GUM_BAND = 0.12

_TEETH = ("upper_teeth", "lower_teeth")
_SOFT = ("upper_gums", "lower_gums", "tongue")


@dataclass
class InteriorShading:
    """Per-vertex colour factors of a template (see the module docstring).

    ``skin_shade`` (n, 3) factors for the skin's texture; ``skin_plain`` (n, 3) factors of the
    plain skin colour for an untextured skin (inside the mouth they also turn the skin colour
    into :data:`MUCOSA_COLOR`); ``parts`` name -> (k, 3) factors of ``part.color`` (only the
    parts inside the mouth).
    """

    skin_shade: np.ndarray
    skin_plain: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)


def cavity_shade(depth_mm: np.ndarray) -> np.ndarray:
    """(k,) light factor of the mouth cavity at ``depth_mm`` behind the inner lip contour: 1 at
    the lips, falling to :data:`CAVITY_FLOOR` deep inside."""
    d = np.maximum(np.asarray(depth_mm, dtype=np.float64), 0.0)
    return CAVITY_FLOOR + (1.0 - CAVITY_FLOOR) * np.exp(-d / CAVITY_FALLOFF_MM)


def _part_shade(depth_mm: np.ndarray) -> np.ndarray:
    d = np.maximum(np.asarray(depth_mm, dtype=np.float64), 0.0)
    return PART_FLOOR + (1.0 - PART_FLOOR) * np.exp(-d / PART_FALLOFF_MM)


def _lip_front(t: Template) -> float | None:
    """z (mm) of the front of the inner lip contour at rest, None without lip regions."""
    idx = [t.regions[k] for k in ("inner_lip_upper", "inner_lip_lower")
           if k in t.regions and len(t.regions[k])]
    if not idx:
        return None
    return float(t.vertices[np.concatenate(idx), 2].max())


def _components(n: int, faces: np.ndarray) -> np.ndarray:
    """(n,) label of the connected piece each vertex belongs to (every tooth its own)."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return np.arange(n)
    i = np.concatenate([f[:, k] for k in range(4)])
    j = np.concatenate([f[:, (k + 1) % 4] for k in range(4)])
    graph = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    s = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _teeth_factors(name: str, part, z_front: float) -> np.ndarray:
    v = part.vertices
    labels = _components(len(v), part.faces)
    # height of each vertex within its tooth, 0 at the biting edge, 1 at the root end
    root = np.zeros(len(v))
    upper = name.startswith("upper")
    for lab in np.unique(labels):
        sel = labels == lab
        y = v[sel, 1]
        lo, hi = float(y.min()), float(y.max())
        h = (y - lo) / max(hi - lo, 1e-9)
        root[sel] = h if upper else 1.0 - h
    gum = _smoothstep(1.0 - 1.6 * GUM_BAND, 1.0 - 0.4 * GUM_BAND, root)[:, None]
    base = np.asarray(part.color, dtype=np.float64)
    gum_factor = np.clip(np.asarray(GUM_COLOR) / np.maximum(base, 1e-6), 0.0, 1.0)
    f = (1.0 - gum) + gum * gum_factor[None, :]
    return f * _part_shade(z_front - v[:, 2])[:, None]


def interior_shading(t: Template, skin_color=(0.87, 0.69, 0.60)) -> InteriorShading:
    """The colour factors of ``t`` at rest (see :class:`InteriorShading`); ``skin_color`` is the
    plain colour an untextured skin is drawn in (0..1)."""
    n = t.n_vertices
    shade = np.ones((n, 3))
    mucosa = np.zeros(n)
    z_lip = _lip_front(t)
    mouth = t.regions.get("inner_mouth")
    if z_lip is not None and mouth is not None and len(mouth):
        mouth = np.asarray(mouth, dtype=np.int64)
        depth = z_lip - t.vertices[mouth, 2]
        shade[mouth] = cavity_shade(depth)[:, None]
        # the lining colour takes over a few mm behind the lips (the inner lip stays lip-red)
        mucosa[mouth] = _smoothstep(0.5, 4.0, depth)
    to_mucosa = np.clip(np.asarray(MUCOSA_COLOR) / np.maximum(np.asarray(skin_color, float), 1e-6),
                        0.0, 1.0)
    plain = ((1.0 - mucosa[:, None]) + to_mucosa[None, :] * mucosa[:, None]) * shade
    parts: dict[str, np.ndarray] = {}
    if z_lip is not None:
        teeth = [t.parts[k] for k in _TEETH if k in t.parts]
        # the front of the teeth: their depth is measured from the incisors, not the lips
        z_teeth = max((float(p.vertices[:, 2].max()) for p in teeth), default=z_lip)
        for name in _TEETH:
            if name in t.parts:
                parts[name] = _teeth_factors(name, t.parts[name], z_teeth)
        for name in _SOFT:
            if name in t.parts:
                p = t.parts[name]
                f = SOFT_SHADE * _part_shade(z_teeth - p.vertices[:, 2])
                parts[name] = np.repeat(f[:, None], 3, axis=1)
    return InteriorShading(skin_shade=shade, skin_plain=np.clip(plain, 0.0, 1.0), parts=parts)
