"""Procedural generator of the built-in generic head template (SPEC step 1).

The skin is a regular quad grid in cylinder coordinates: columns are angles ``theta`` about the
vertical axis (0 = straight ahead, +x at +pi/2), rows are heights ``y`` (on the cranium the rows
follow an elevation angle so that the top closes at a pole). Every grid vertex sits at radius
``R(theta, y)`` from the axis: a superellipse cross-section whose depth, width and squareness vary
with height, plus smooth feature bumps (brow ridge, eye sockets wrapped around the eyeballs, nose
with alae and nostrils, lips, chin, cheek bones, ears) and a jaw line that overhangs the neck.

Three places break the plain grid, as the template needs them:

* the lip line is two rows of vertices (upper and lower inner lip contour) that touch but are not
  connected between the mouth corners; a closed mouth cavity (rings that run back into the head,
  closed by a fan) hangs off that seam;
* each eye opening is cut: the quads between the upper and lower lid margin rows are removed, so
  the eyeball shows. The grid row between the lid margins stays as unreferenced vertices on the
  eyeball surface (region ``eye_surface``; it holds the pupil FPs 3.5 and 3.6);
* the back column (theta = +-pi) is duplicated so that the cylinder UV map has a seam there
  (regions ``back_seam_right``/``back_seam_left`` hold the two coincident columns).

Distances between features are round numbers after published adult anthropometric norms
(Farkas, *Anthropometry of the Head and Face*, 1994: intercanthal ~33 mm, biocular ~90 mm,
mouth width ~50 mm, nose width ~34 mm, upper lip height sn-sto ~22 mm, nasion-menton ~113 mm,
head width ~150 mm, head length ~190 mm, ear length ~60 mm). Units mm; axes as in
:mod:`app.model.head.template`. Everything is deterministic; the only random numbers (skin texture
grain) come from a seeded generator.
"""

from __future__ import annotations

import numpy as np

from app.model.common.progress import ProgressFn, report
from app.model.head.grid import (
    _BAG_RINGS,
    _CAP_RINGS,
    _build_grid,
    _grid_faces,
    _mouth_bag,
    _neck_cap,
)
from app.model.head.jaw import _jaw_weights
from app.model.head.paint import _texture, _uv
from app.model.head.parts import _parts
from app.model.head.points import _feature_points, _regions
from app.model.head.shape import HeadParams, P, radius
from app.model.head.template import JawModel, Template

__all__ = ["GENERATOR_VERSION", "HeadParams", "P", "build_generic_head", "radius"]

GENERATOR_VERSION = "headgen 1.0"


# ----------------------------------------------------------------------------- entry point
def build_generic_head(texture_size: int = 512, seed: int = 0,
                       progress: ProgressFn | None = None) -> Template:
    """Generate the built-in generic head template (deterministic for a given seed)."""
    report(progress, 0.0, "skin grid")
    g, info = _build_grid()
    faces = _grid_faces(g, info)
    n_grid = g.nr * g.nc
    top = g.pos[-1]
    pole = np.array([[0.0, P.y_top, float(np.mean(top[:, 2]))]])
    report(progress, 0.3, "mouth cavity")
    bag_v, bag_f, bag_sign, rings = _mouth_bag(g, info, n_grid + 1)
    cap_v, cap_f = _neck_cap(g, n_grid + 1 + len(bag_v))
    verts = np.concatenate([g.pos.reshape(-1, 3), pole, bag_v, cap_v])
    faces = np.concatenate([faces, bag_f, cap_f])
    bag = np.arange(n_grid + 1, n_grid + 1 + len(bag_v))
    report(progress, 0.45, "parts")
    parts = _parts(g, info)
    weights = _jaw_weights(verts, faces, n_grid, g, info, bag, bag_sign)
    regions = _regions(g, info, verts, faces, bag, rings, weights)
    fps = _feature_points(g, info, verts, faces, regions)
    report(progress, 0.6, "texture")
    uv, u_cols, v_rows = _uv(g, info, bag_sign, len(_BAG_RINGS), len(_CAP_RINGS))
    tex = _texture(g, info, u_cols, v_rows, texture_size, seed)
    lx, ly, lz = P.condyle
    jaw = JawModel(pivot_left=np.array([lx, ly, lz]), pivot_right=np.array([-lx, ly, lz]),
                   glide_per_rad=P.glide_per_rad, weights=weights)
    t = Template(name="generic head", vertices=verts, faces=faces, uv=uv, texture=tex,
                 feature_points=fps, regions=regions, parts=parts, jaw=jaw,
                 source=f"{GENERATOR_VERSION} (app.model.head.generate, seed {seed}, "
                        f"texture {texture_size}px)")
    t.validate()
    report(progress, 1.0, "done")
    return t
