"""The viewer as it was before the in-place redraw (frozen copy, for benchmarks/bench_viewer.py only).

Every feature-point update rebuilds the glyphs and labels, every style toggle re-adds the skin,
a template switch clears the plotter and rebuilds everything. Kept so the benchmark measures the
old path and the new one in the same run, on the same machine and load.
"""
# ruff: noqa


from pathlib import Path

import numpy as np
import pyvista as pv

from app.model.remesh.scan import eyeball_colors
from app.model.head.template import Template
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QHBoxLayout, QLabel, QMenu, QSlider, QToolBar, QVBoxLayout, QWidget
from pyvistaqt import QtInteractor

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


MAX_JAW_DEG = 30


class OldHeadViewer(QWidget):
    """Viewer widget. ``set_template(t)`` shows a template; ``set_skin(v)`` shows a deformed skin."""

    jaw_changed = Signal(float)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.template: Template | None = None
        self.head: HeadActor | None = None
        self._skin: np.ndarray | None = None

        self.plotter = QtInteractor(self)
        self.plotter.set_background("#2b2d31", top="#4a4f57")

        self.toolbar = QToolBar("View")
        self.toolbar.setObjectName("viewerToolbar")
        self.act_wire = self._toggle("Wireframe", "W", False, self._on_wireframe_change,
                                     "Show the quad mesh edges")
        self.act_fp = self._toggle("Feature points", "F", False, self._on_points_change,
                                   "Show the MPEG-4 feature points")
        self.act_labels = self._toggle("Labels", "L", False, self._on_points_change,
                                       "Label the feature points with their MPEG-4 names")
        self.act_texture = self._toggle("Texture", "T", True, self._on_texture_change,
                                        "Show the skin texture (off: plain shaded skin)")
        self.act_reset = self._plain("Reset camera", "R", self.reset_camera,
                                     "Frame the whole head")
        self.act_front = self._plain("Front", "1", lambda: self.set_view("front"),
                                     "Look at the face from the front")
        self.act_three_quarter = self._plain("3/4", "2", lambda: self.set_view("three_quarter"),
                                             "Three-quarter view")
        self.act_side = self._plain("Side", "3", lambda: self.set_view("side"),
                                    "Look from the person's left side")
        for act in self.view_actions():
            self.toolbar.addAction(act)
        self.toolbar.addSeparator()
        self.parts_menu = QMenu("&Parts", self)
        self.parts_menu.setToolTipsVisible(True)
        self._part_actions: dict[str, QAction] = {}

        self.jaw_slider = QSlider(Qt.Horizontal)
        self.jaw_slider.setRange(0, MAX_JAW_DEG * 10)
        self.jaw_slider.setToolTip("Jaw opening preview in degrees (roll about the hinge pivots "
                                   "plus forward glide)")
        self.jaw_slider.setMaximumWidth(180)
        self.jaw_label = QLabel("Jaw 0.0°")
        self.jaw_slider.valueChanged.connect(self._on_jaw_change)
        jaw_box = QWidget()
        jl = QHBoxLayout(jaw_box)
        jl.setContentsMargins(4, 0, 4, 0)
        jl.addWidget(self.jaw_label)
        jl.addWidget(self.jaw_slider)
        self.toolbar.addWidget(jaw_box)

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.toolbar)
        lay.addWidget(self.plotter, 1)

    # ------------------------------------------------------------------ actions
    def _toggle(self, text, key, checked, slot, tip) -> QAction:
        act = QAction(text, self)
        act.setCheckable(True)
        act.setChecked(checked)
        act.setShortcut(QKeySequence(key))
        act.setToolTip(f"{tip} ({key})")
        act.toggled.connect(slot)
        self.addAction(act)
        return act

    def _plain(self, text, key, slot, tip) -> QAction:
        act = QAction(text, self)
        act.setShortcut(QKeySequence(key))
        act.setToolTip(f"{tip} ({key})")
        act.triggered.connect(slot)
        self.addAction(act)
        return act

    def view_actions(self) -> list[QAction]:
        return [self.act_wire, self.act_fp, self.act_labels, self.act_texture, self.act_reset,
                self.act_front, self.act_three_quarter, self.act_side]

    # ------------------------------------------------------------------ model -> view
    def set_template(self, template: Template) -> None:
        """Show ``template`` (rest pose), replacing whatever was shown."""
        self.template = template
        self._skin = None
        self.plotter.clear()
        self.head = HeadActor(self.plotter, template,
                              show_texture=self.act_texture.isChecked(),
                              wireframe=self.act_wire.isChecked(),
                              feature_points=self.act_fp.isChecked(),
                              labels=self.act_labels.isChecked())
        self.plotter.enable_lightkit()
        self._rebuild_parts_menu()
        self._apply_pose()
        self.set_view("front")

    def set_skin(self, skin: np.ndarray | None) -> None:
        """Show a deformed skin ``(n, 3)`` (None: the rest shape); the jaw preview applies on top."""
        self._skin = None if skin is None else np.asarray(skin, dtype=float)
        self._apply_pose()

    def jaw_angle(self) -> float:
        """Current jaw preview angle in radians."""
        return np.deg2rad(self.jaw_slider.value() / 10.0)

    def _apply_pose(self) -> None:
        if self.head is None or self.template is None:
            return
        self.head.update(self._skin if self._skin is not None else self.template.vertices,
                         jaw_angle=self.jaw_angle())
        self.plotter.render()

    def _rebuild_parts_menu(self) -> None:
        self.parts_menu.clear()
        self._part_actions.clear()
        if self.template is None:
            return
        for name in self.template.parts:
            act = self.parts_menu.addAction(name.replace("_", " "))
            act.setCheckable(True)
            act.setChecked(True)
            act.setToolTip(f"Show or hide the {name.replace('_', ' ')}")
            act.toggled.connect(lambda on, n=name: self._on_part_toggle(n, on))
            self._part_actions[name] = act

    def _on_part_toggle(self, name: str, on: bool) -> None:
        if self.head is not None:
            self.head.set_part_visible(name, on)
            self.plotter.render()

    def _restyle(self, apply) -> None:
        """Apply one style change to the head (rebuilding only what it touches) and redraw."""
        if self.head is not None:
            apply(self.head)
            self.plotter.render()

    def _on_wireframe_change(self, on: bool) -> None:
        self._restyle(lambda h: h.set_wireframe(on))

    def _on_texture_change(self, on: bool) -> None:
        self._restyle(lambda h: h.set_texture(on))

    def _on_points_change(self, *_args) -> None:
        self._restyle(lambda h: h.set_feature_points(self.act_fp.isChecked(),
                                                     labels=self.act_labels.isChecked()))

    def _on_jaw_change(self, value: int) -> None:
        self.jaw_label.setText(f"Jaw {value / 10.0:.1f}°")
        self._apply_pose()
        self.jaw_changed.emit(self.jaw_angle())

    # ------------------------------------------------------------------ camera
    def reset_camera(self) -> None:
        self.plotter.reset_camera()
        self.plotter.render()

    def set_view(self, name: str) -> None:
        """``"front"``, ``"three_quarter"`` or ``"side"``."""
        if self.template is not None:
            set_view(self.plotter, self.template, name)
        self.plotter.render()

    def screenshot(self, path) -> np.ndarray:
        """Render the current view (to ``path`` as PNG when given); returns the (h, w, 3) image."""
        return self.plotter.screenshot(str(path) if path is not None else None)

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        self.plotter.close()
        super().closeEvent(event)
