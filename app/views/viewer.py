"""The 3D viewer: a pyvistaqt ``QtInteractor`` showing the current head with its parts.

Toolbar and View-menu actions (with shortcuts): wireframe (W), feature points (F), feature point
labels (L), texture (T), reset camera (R), front (1), three-quarter (2) and side (3) views, and a
jaw-opening slider (degrees) that previews the template's roll-and-glide jaw model. The Parts menu
toggles each separate object (eyes, lashes, teeth, gums, tongue).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QHBoxLayout, QLabel, QMenu, QSlider, QToolBar, QVBoxLayout, QWidget
from pyvistaqt import QtInteractor

from app.model.template import Template
from app.render.head import HeadActor, set_view

MAX_JAW_DEG = 30


class HeadViewer(QWidget):
    """Viewer widget. ``set_template(t)`` shows a template; ``set_skin(v)`` shows a deformed skin."""

    jaw_changed = Signal(float)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.template: Template | None = None
        self.head: HeadActor | None = None
        self._skin: np.ndarray | None = None
        self._scalars_on = False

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
        self._scalars_on = False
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

    def set_skin_scalars(self, values: np.ndarray | None, *, cmap: str = "viridis",
                         clim: tuple[float, float] | None = None, title: str = "") -> None:
        """Colour the skin by (n,) per-vertex ``values`` (e.g. an error in mm) with a scalar bar
        titled ``title``; ``clim`` (low, high) fixes the colour range; None: back to the texture."""
        head = self.head
        if head is None:
            return
        if values is None:
            if self._scalars_on:
                self._scalars_on = False
                if self.plotter.scalar_bars:
                    self.plotter.remove_scalar_bar()
                head._add_skin()
                self.plotter.render()
            return
        v = np.asarray(values, dtype=float).reshape(-1)
        head.skin.point_data["skin_scalars"] = v
        self.plotter.remove_actor(head.skin_actor)
        lo, hi = clim if clim is not None else (float(v.min()), float(v.max()))
        if self.plotter.scalar_bars:
            self.plotter.remove_scalar_bar()
        head.skin_actor = self.plotter.add_mesh(
            head.skin, scalars="skin_scalars", cmap=cmap, clim=(lo, hi), name="skin",
            smooth_shading=True, show_edges=self.act_wire.isChecked(),
            scalar_bar_args={"title": title or "value", "vertical": True})
        self._scalars_on = True
        self.plotter.render()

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
