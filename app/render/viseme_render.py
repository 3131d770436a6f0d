"""Off-screen pictures of Viseme Space: faces side by side, optionally as displacement heat maps.

:func:`render_faces_png` draws one panel per skin (the character's template, skin replaced, its
jaw parts opened by the angle the chin's motion implies), with a title under each, into one PNG.
Used by ``viseme-space show`` and by the benchmark's picture of the 16 modes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv

from app.model.head.interior import interior_shading
from app.render.head import (
    SKIN_COLOR,
    SOFT_MATERIAL,
    TEETH_MATERIAL,
    VIEWS,
    apply_material,
    quad_polydata,
    rgb8,
    use_point_colors,
)

HEAT_CMAP = "YlOrRd"   # light (no motion) to dark red (most motion)


def jaw_angle_for(template, neutral: np.ndarray, skin: np.ndarray) -> float:
    """Jaw opening (rad) that the motion of the chin FP 2.10 from ``neutral`` to ``skin``
    implies (0 when the template has no chin FP)."""
    i = template.feature_points.get("2.10")
    if i is None:
        return 0.0
    return float(template.jaw.angle_from_chin(np.asarray(neutral)[i], np.asarray(skin)[i]))


def add_face(plotter, template, skin: np.ndarray, *, neutral: np.ndarray | None = None,
             heat: np.ndarray | None = None, clim: tuple[float, float] | None = None,
             texture: bool = True, parts: bool = True) -> dict:
    """Add a face (skin (n, 3) mm, parts posed for its jaw) to ``plotter``; ``heat`` (n,) mm
    colours the skin instead of the texture. Returns ``{"skin": actor, "mesh": polydata}``."""
    neutral = template.vertices if neutral is None else neutral
    angle = jaw_angle_for(template, neutral, skin)
    posed = template.posed(angle)
    mesh = quad_polydata(np.asarray(skin, dtype=np.float64), template.faces)
    # the inside of the mouth in shade, as the viewer draws it (app.model.head.interior)
    shading = interior_shading(template, SKIN_COLOR)
    if heat is not None:
        mesh.point_data["displacement (mm)"] = np.asarray(heat, dtype=np.float64)
        actor = plotter.add_mesh(mesh, scalars="displacement (mm)", cmap=HEAT_CMAP, clim=clim,
                                 smooth_shading=True, show_scalar_bar=False, specular=0.05)
    else:
        tex = None
        if texture and template.texture is not None:
            mesh.active_texture_coordinates = np.asarray(template.uv, dtype=np.float64)
            tex = pv.Texture(template.texture)
            tex.interpolate = True
        actor = plotter.add_mesh(mesh, texture=tex, color=None if tex is not None else SKIN_COLOR,
                                 smooth_shading=True, specular=0.08, ambient=0.12)
        _direct_colors(actor, mesh, shading.skin_shade if tex is not None
                       else shading.skin_plain * np.asarray(SKIN_COLOR))
    if parts:
        for name, part in template.parts.items():
            pmesh = quad_polydata(posed[name], part.faces)
            pactor = plotter.add_mesh(pmesh, color=part.color, smooth_shading=True,
                                      opacity=part.opacity)
            if name in shading.parts:
                _direct_colors(pactor, pmesh, shading.parts[name] * np.asarray(part.color))
                apply_material(pactor.GetProperty(),
                               TEETH_MATERIAL if name.endswith("teeth") else SOFT_MATERIAL)
    return {"skin": actor, "mesh": mesh}


def _direct_colors(actor, mesh, colors: np.ndarray) -> None:
    """Draw ``mesh`` in the (n, 3) per-vertex ``colors`` (0..1; a texture multiplies them)."""
    mesh.point_data["mouth_rgb"] = rgb8(colors)
    use_point_colors(actor.GetMapper(), "mouth_rgb")


def face_view(plotter, template, view: str = "front", height_mm: float = 170.0) -> None:
    """Point the camera at the lower face (centred a little above the mouth) from a named view
    of :data:`app.render.head.VIEWS`, showing about ``height_mm`` of the face."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; choose from {sorted(VIEWS)}")
    direction, up = VIEWS[view]
    lips = template.regions.get("lips")
    v = template.vertices
    centre = (v[lips].mean(axis=0) if lips is not None and len(lips) else v.mean(axis=0)) + \
        np.array([0.0, 16.0, -8.0])
    centre[0] = 0.0
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    dist = 0.5 * height_mm / np.tan(np.radians(15.0))
    plotter.camera_position = [tuple(centre + d * dist), tuple(centre), tuple(up)]
    plotter.camera.view_angle = 30.0
    plotter.reset_camera_clipping_range()


def render_faces_png(template, skins: list[np.ndarray], out, *, titles: list[str] | None = None,
                     heats: list[np.ndarray] | None = None, neutral: np.ndarray | None = None,
                     cols: int | None = None, panel: tuple[int, int] = (320, 360),
                     view: str = "front", height_mm: float = 170.0,
                     clim: tuple[float, float] | None = None) -> Path:
    """One PNG with a panel per skin (row-major, ``cols`` per row). ``heats``: per-vertex mm
    to colour each panel (common colour range ``clim``, default 0..largest). ``height_mm``: how
    much of the face each panel shows, centred between the nose and the chin."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        out = out.with_suffix(".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    k = len(skins)
    if k == 0:
        raise ValueError("nothing to draw")
    cols = cols or min(k, 4)
    rows = int(np.ceil(k / cols))
    if heats is not None and clim is None:
        clim = (0.0, max(float(np.max(h)) for h in heats) or 1.0)
    plotter = pv.Plotter(off_screen=True, shape=(rows, cols),
                         window_size=[panel[0] * cols, panel[1] * rows], border=False)
    try:
        for i, skin in enumerate(skins):
            plotter.subplot(i // cols, i % cols)
            plotter.set_background((0.93, 0.94, 0.96))
            add_face(plotter, template, skin, neutral=neutral,
                     heat=None if heats is None else heats[i], clim=clim)
            plotter.enable_lightkit()
            face_view(plotter, template, view, height_mm=height_mm)
            if titles:
                plotter.add_text(titles[i], position="upper_edge", font_size=7,
                                 color=(0.1, 0.1, 0.1))
        plotter.render()
        plotter.screenshot(str(out))
    finally:
        plotter.close()
    return out
