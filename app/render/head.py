"""pyvista adapter for a head :class:`~app.model.template.Template`: skin (textured or plain), its
parts, optional feature-point spheres with labels; plus off-screen rendering to PNG.

``HeadActor(plotter, template)`` adds everything to a plotter (an off-screen ``pv.Plotter`` or
a pyvistaqt ``QtInteractor``); ``update(vertices)`` moves the skin (and, with ``jaw_angle``, the
jaw-driven parts) without rebuilding actors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv

from app.model.scan import eyeball_colors
from app.model.template import Template

SKIN_COLOR = (0.87, 0.69, 0.60)
FP_COLOR = (0.1, 0.45, 0.95)

#: camera set-ups: (direction from the focal point to the camera, view up)
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "three_quarter": ((0.62, 0.12, 0.78), (0.0, 1.0, 0.0)),
    "side": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, 1.0, 0.15), (0.0, 0.0, -1.0)),
}


def quad_polydata(vertices: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    """PolyData of (n, 3) vertices and (m, 4) quads (a triangle repeats its last index: it becomes
    a 3-vertex cell)."""
    f = np.asarray(faces, dtype=np.int64)
    tri = f[:, 2] == f[:, 3]
    cells = []
    if np.any(~tri):
        q = f[~tri]
        cells.append(np.column_stack([np.full(len(q), 4), q]).ravel())
    if np.any(tri):
        t = f[tri][:, :3]
        cells.append(np.column_stack([np.full(len(t), 3), t]).ravel())
    flat = np.concatenate(cells) if cells else np.zeros(0, dtype=np.int64)
    return pv.PolyData(np.asarray(vertices, dtype=np.float64), flat)


class HeadActor:
    """A template drawn in a pyvista plotter.

    ``show_texture`` uses the template texture when it has one; ``feature_points`` draws a sphere
    per FP (and ``labels`` their names); ``wireframe`` shows the mesh edges.
    """

    def __init__(self, plotter, template: Template, *, jaw_angle: float = 0.0,
                 show_texture: bool = True, feature_points: bool = False, labels: bool = False,
                 wireframe: bool = False, parts: bool = True, fp_radius: float = 1.2):
        self.plotter = plotter
        self.template = template
        self._jaw_angle = float(jaw_angle)
        self._skin_override: np.ndarray | None = None
        posed = template.posed(jaw_angle)
        self.skin = quad_polydata(posed["skin"], template.faces)
        self.skin.active_texture_coordinates = np.asarray(template.uv, dtype=np.float64)
        self._texture = (pv.Texture(template.texture)
                         if template.texture is not None else None)
        if self._texture is not None:
            self._texture.interpolate = True
        self.skin_actor = None
        self.part_meshes: dict[str, pv.PolyData] = {}
        self.part_actors: dict[str, object] = {}
        self._fp_actor = None
        self._label_actor = None
        self._fp_radius = fp_radius
        self._show_texture = show_texture
        self._wireframe = wireframe
        self._add_skin()
        for name, part in template.parts.items():
            mesh = quad_polydata(posed[name], part.faces)
            self.part_meshes[name] = mesh
            paint = name.startswith("eyeball") and not any(
                n.startswith("pupil") for n in template.parts)
            if paint:
                # no pupil part (the ICT model: its iris lies behind an opaque-drawn cornea):
                # pupil and iris painted on the eyeball, as the capture studio does
                mesh.point_data["rgb"] = eyeball_colors(mesh.points).astype(np.uint8)
            self.part_actors[name] = plotter.add_mesh(
                mesh, color=None if paint else part.color, scalars="rgb" if paint else None,
                rgb=paint, smooth_shading=True, name=f"part:{name}", show_edges=wireframe,
                specular=0.3 if "eye" in name else 0.1, opacity=part.opacity)
            if not parts:
                self.part_actors[name].SetVisibility(False)
        if feature_points:
            self.set_feature_points(True, labels=labels)

    # ------------------------------------------------------------------ skin
    def _add_skin(self) -> None:
        if self.skin_actor is not None:
            self.plotter.remove_actor(self.skin_actor)
        use_tex = self._show_texture and self._texture is not None
        self.skin_actor = self.plotter.add_mesh(
            self.skin, texture=self._texture if use_tex else None,
            color=None if use_tex else SKIN_COLOR, smooth_shading=True, name="skin",
            show_edges=self._wireframe, edge_color=(0.25, 0.25, 0.3), specular=0.08,
            ambient=0.12)

    def set_texture(self, on: bool) -> None:
        self._show_texture = bool(on)
        self._add_skin()

    def set_wireframe(self, on: bool) -> None:
        self._wireframe = bool(on)
        self._add_skin()
        for actor in self.part_actors.values():
            actor.GetProperty().SetEdgeVisibility(bool(on))

    def set_part_visible(self, name: str, visible: bool) -> None:
        self.part_actors[name].SetVisibility(bool(visible))

    def set_skin_visible(self, visible: bool) -> None:
        self.skin_actor.SetVisibility(bool(visible))

    # ------------------------------------------------------------------ feature points
    def set_feature_points(self, on: bool, labels: bool = False) -> None:
        for attr in ("_fp_actor", "_label_actor"):
            a = getattr(self, attr)
            if a is not None:
                self.plotter.remove_actor(a)
                setattr(self, attr, None)
        if not on:
            return
        names = sorted(self.template.feature_points, key=_fp_key)
        pts = self.skin.points[[self.template.feature_points[n] for n in names]]
        cloud = pv.PolyData(np.asarray(pts))
        glyphs = cloud.glyph(geom=pv.Sphere(radius=self._fp_radius), scale=False, orient=False)
        self._fp_actor = self.plotter.add_mesh(glyphs, color=FP_COLOR, name="feature_points")
        if labels:
            # anchored 2 mm out along the skin normal and depth-tested, so the labels of points
            # on the far side of the head (hidden by the skin) are not drawn over the near side
            normals = self.skin.compute_normals(point_normals=True, cell_normals=False,
                                                split_vertices=False, auto_orient_normals=False,
                                                consistent_normals=False)["Normals"]
            idx = [self.template.feature_points[n] for n in names]
            anchors = np.asarray(pts) + 2.0 * np.asarray(normals)[idx]
            self._label_actor = self.plotter.add_point_labels(
                anchors, names, font_size=10, point_size=1, shape_opacity=0.3,
                always_visible=False, name="fp_labels")

    # ------------------------------------------------------------------ animation
    def update(self, vertices: np.ndarray | None = None, jaw_angle: float | None = None) -> None:
        """Move the skin to ``vertices`` ((n, 3), before the jaw) and/or open the jaw."""
        if vertices is not None:
            self._skin_override = np.asarray(vertices, dtype=np.float64)
        if jaw_angle is not None:
            self._jaw_angle = float(jaw_angle)
        posed = self.template.posed(self._jaw_angle, skin=self._skin_override)
        self.skin.points = posed["skin"]
        for name, mesh in self.part_meshes.items():
            mesh.points = posed[name]
        if self._fp_actor is not None:
            self.set_feature_points(True, labels=self._label_actor is not None)


def _fp_key(name: str):
    try:
        a, b = name.split(".")
        return int(a), int(b)
    except ValueError:
        return 999, name


def set_view(plotter, template: Template, view: str, zoom: float = 1.0) -> None:
    """Point the camera at the head from a named view (see :data:`VIEWS`)."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; choose from {sorted(VIEWS)}")
    direction, up = VIEWS[view]
    v = template.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = 0.5 * (lo + hi)
    centre[1] = lo[1] + 0.52 * (hi[1] - lo[1])
    size = float(np.linalg.norm(hi - lo))
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    plotter.camera_position = [tuple(centre + d * size * 1.9), tuple(centre), tuple(up)]
    plotter.camera.view_angle = 30.0
    plotter.reset_camera_clipping_range()
    if zoom != 1.0:
        plotter.camera.zoom(zoom)


def render_template_png(t: Template, out_path, views=("front", "three_quarter"),
                        jaw_angle: float = 0.0, size=(800, 800), *, show_texture: bool = True,
                        feature_points: bool = False, labels: bool = False,
                        wireframe: bool = False) -> list[Path]:
    """Render ``t`` off screen, one PNG per view: ``out.png`` -> ``out_front.png``,
    ``out_three_quarter.png`` ... (a single view writes ``out_path`` itself). Returns the paths."""
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".png":
        out_path = out_path.with_suffix(".png")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    try:
        plotter.set_background((0.93, 0.94, 0.96))
        HeadActor(plotter, t, jaw_angle=jaw_angle, show_texture=show_texture,
                  feature_points=feature_points, labels=labels, wireframe=wireframe)
        plotter.enable_lightkit()
        for view in views:
            set_view(plotter, t, view, zoom=1.25)
            p = out_path if len(views) == 1 else out_path.with_name(
                f"{out_path.stem}_{view}{out_path.suffix}")
            plotter.render()
            plotter.screenshot(str(p))
            written.append(p)
    finally:
        plotter.close()
    return written
