"""The 3D viewer: a pyvistaqt ``QtInteractor`` showing the current head with its parts.

Toolbar and View-menu actions (with shortcuts): wireframe (W), feature points (Shift+F),
feature point labels (Shift+L), texture (T), reset camera (R), front (1), three-quarter (2) and
side (3) views (F and L alone belong to the Animate timeline: fit and loop); under the view a
jaw-opening slider (degrees) that previews the template's roll-and-glide jaw model.
The Parts menu toggles each separate object (eyes, lashes, teeth, gums, tongue).

Drawing is in place (:class:`app.render.head.HeadActor`): a new shape rewrites the point arrays of
the existing actors, a toggle flips an actor property, a template seen before is shown from a
cache; every change asks for one render, made when the event loop next runs (so several changes
made together cost one render) or at once by :meth:`HeadViewer.flush` -- the jaw slider and the
Animate tab's frames do that, so that the face and the widgets changed with it reach the screen
in one window update. Keys typed in the 3D view go to the application's shortcuts only, never to
VTK's built-in key bindings.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QHBoxLayout, QLabel, QMenu, QSlider, QToolBar, QVBoxLayout, QWidget
from pyvistaqt import QtInteractor

from app.model.head.template import Template
from app.render.head import HeadActor, set_view

MAX_JAW_DEG = 30
#: how many templates keep their actors ready for an instant switch back
TEMPLATE_CACHE_SIZE = 4
#: milliseconds without a change before the view is redrawn anti-aliased
REFINE_MS = 300


def _drop_back_lights(renderer) -> None:
    """Remove the light kit's back lights (positioned behind the head, -z)."""
    lights = renderer.GetLights()
    for light in [lights.GetItemAsObject(i) for i in range(lights.GetNumberOfItems())]:
        if light.GetPosition()[2] < 0.0 and not light.LightTypeIsHeadlight():
            renderer.RemoveLight(light)


class _Interactor(QtInteractor):
    """The pyvistaqt widget without VTK's keyboard bindings.

    VTK's interactor style and pyvista bind plain keys (``w``/``s`` wireframe/surface, ``3``
    stereo, ``v`` isometric camera, ``q`` quit, ...) that bypass the application's actions and
    leave its toolbar out of step. Key events are not forwarded to VTK; Qt passes them on to the
    parent widgets and the window's shortcuts instead. Mouse interaction is unchanged.
    """

    interacted = Signal()  # a mouse drag or wheel step moved the camera

    def keyPressEvent(self, event) -> None:  # noqa: N802 - Qt API
        event.ignore()

    def keyReleaseEvent(self, event) -> None:  # noqa: N802 - Qt API
        event.ignore()

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().mouseReleaseEvent(event)
        self.interacted.emit()

    def wheelEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().wheelEvent(event)
        self.interacted.emit()


class HeadViewer(QWidget):
    """Viewer widget showing one head template, drawn in place.

    Public API (what the tabs use; each call asks for one render, made when the event loop runs;
    :meth:`flush` renders a pending change now):

    * ``set_template(template)`` -- show a :class:`~app.model.head.template.Template` at rest; a
      template shown before comes back from a cache (its actors are kept), no rebuild.
    * ``set_skin(skin)`` -- show a deformed skin, (n, 3) mm in the template's vertex order, or
      None for the rest shape; the jaw preview slider applies on top.
    * ``set_frame(arrays)`` -- show a whole posed frame ``{"skin": (n, 3), <part name>: (k, 3),
      ...}`` in mm, as :meth:`app.model.animation.clip.AnimationClip.frame` returns (skin, jaw-driven
      parts, tongue), drawn as given (the jaw preview is not added; moving the jaw slider goes
      back to the ``set_skin`` shape). Arrays left out keep their current positions.
    * ``set_skin_scalars(values, *, cmap="viridis", clim=None, title="")`` -- a per-vertex heat
      map ((n,) values, e.g. an error in mm) on the skin with a scalar bar titled ``title``;
      ``clim`` (low, high) fixes the colour range (default: the values' range); None turns it
      off and the texture comes back. It stays on across shape changes until turned off.
    * ``screenshot(path)`` -- render the current view (to ``path`` as PNG when given); returns
      the (h, w, 3) uint8 image.
    * ``set_view(name)`` ("front", "three_quarter", "side"), ``reset_camera()``,
      ``jaw_angle()`` (rad); signal ``jaw_changed(float)`` (rad) when the slider moves.
    * Own overlays (dots, landmarks): add them to ``plotter`` with ``render=False``, update
      their arrays in place, then call ``request_render()`` (one render for everything changed
      in this turn of the event loop). Do not call ``plotter.clear()``: it would drop the cached
      heads' actors.
    """

    jaw_changed = Signal(float)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.template: Template | None = None
        self.head: HeadActor | None = None
        self._heads: OrderedDict[int, tuple[Template, HeadActor]] = OrderedDict()
        self._skin: np.ndarray | None = None
        self.render_count = 0  # renders made (tests and benchmarks check one per change)

        # Frames drawn while something changes skip anti-aliasing (4x MSAA made every frame
        # 2.5x dearer with software OpenGL, FXAA adds a third); once nothing has changed for
        # REFINE_MS the view is drawn once more with FXAA, as are screenshots.
        # A plain background and three lights (the light kit without its two back lights, which
        # only rim the silhouette): each extra full-window pass or per-pixel light costs a few
        # milliseconds a frame with software OpenGL.
        self.plotter = _Interactor(self, auto_update=False, multi_samples=0)
        self.plotter.set_background("#35383e")
        self.plotter.enable_lightkit()
        _drop_back_lights(self.plotter.renderer)
        # The only see-through parts are thin lash strips: plain alpha blending draws them the
        # same (pixel for pixel) as order-independent transparency, whose extra full-window
        # passes cost about 9 ms a frame
        self.plotter.renderer.SetUseOIT(False)
        self._render_timer = QTimer(self)
        self._render_timer.setSingleShot(True)
        self._render_timer.setInterval(0)
        self._render_timer.timeout.connect(self.flush)
        self._refine_timer = QTimer(self)
        self._refine_timer.setSingleShot(True)
        self._refine_timer.setInterval(REFINE_MS)
        self._refine_timer.timeout.connect(self._render_refined)
        self.plotter.interacted.connect(self._refine_timer.start)

        self.toolbar = QToolBar("View")
        self.toolbar.setObjectName("viewerToolbar")
        self.act_wire = self._toggle("Wireframe", "W", False, self._on_wireframe_change,
                                     "Show the quad mesh edges")
        self.act_fp = self._toggle("Feature points", "Shift+F", False, self._on_points_change,
                                   "Show the MPEG-4 feature points")
        self.act_labels = self._toggle("Labels", "Shift+L", False, self._on_points_change,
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
        # short toolbar texts (the View menu keeps the full ones), so the toolbar fits a
        # 480 px wide view
        self.act_fp.setIconText("Points")
        self.act_reset.setIconText("Reset")
        for act in self.view_actions():
            self.toolbar.addAction(act)
        self.parts_menu = QMenu("&Parts", self)
        self.parts_menu.setToolTipsVisible(True)
        self._part_actions: dict[str, QAction] = {}

        self.jaw_slider = QSlider(Qt.Horizontal)
        self.jaw_slider.setRange(0, MAX_JAW_DEG * 10)
        self.jaw_slider.setToolTip("Jaw opening preview in degrees (roll about the hinge pivots "
                                   "plus forward glide)")
        self.jaw_label = QLabel("Jaw 0.0°")
        self.jaw_label.setMinimumWidth(self.jaw_label.fontMetrics().horizontalAdvance("Jaw 30.0°")
                                       + 6)
        self.jaw_slider.valueChanged.connect(self._on_jaw_change)
        self.jaw_bar = QWidget()
        self.jaw_bar.setObjectName("jawBar")
        jl = QHBoxLayout(self.jaw_bar)
        jl.setContentsMargins(6, 2, 6, 2)
        jl.addWidget(self.jaw_label)
        jl.addWidget(self.jaw_slider, 1)

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.toolbar)
        lay.addWidget(self.plotter, 1)
        lay.addWidget(self.jaw_bar)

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

    # ------------------------------------------------------------------ rendering
    def request_render(self) -> None:
        """Ask for one render when the event loop next runs (calls made meanwhile share it)."""
        if not self._render_timer.isActive():
            self._render_timer.start()

    _request_render = request_render

    def _can_render(self) -> bool:
        # never render a hidden or closed view: its GL context may be gone, and rendering it
        # can crash the other views sharing the context (a shown view renders when it is shown)
        return (self.plotter.render_window is not None
                and not getattr(self.plotter, "_closed", False) and self.plotter.isVisible())

    def flush(self) -> bool:
        """Render a pending change now (otherwise it is rendered when the event loop runs).
        Returns True when it rendered (False: nothing was pending, or the view is hidden or
        closed)."""
        if not self._render_timer.isActive():
            return False
        self._render_timer.stop()
        if not self._can_render():
            return False
        self.render_count += 1
        self.plotter._render()
        self._refine_timer.start()
        return True

    def _render_refined(self) -> None:
        """Draw the unchanged view once more, anti-aliased."""
        self._refine_timer.stop()
        if not self._can_render():
            return
        ren = self.plotter.renderer
        ren.SetUseFXAA(True)
        try:
            self.plotter._render()
        finally:
            ren.SetUseFXAA(False)

    # ------------------------------------------------------------------ model -> view
    def set_template(self, template: Template) -> None:
        """Show ``template`` (rest pose), replacing whatever was shown; cached per template."""
        if self.head is not None:
            self.head.set_visible(False)
        key = id(template)
        if key in self._heads:
            self._heads.move_to_end(key)
            head = self._heads[key][1]
            head.set_visible(True)
        else:
            head = HeadActor(self.plotter, template,
                             show_texture=self.act_texture.isChecked(),
                             wireframe=self.act_wire.isChecked(),
                             feature_points=self.act_fp.isChecked(),
                             labels=self.act_labels.isChecked())
            self._heads[key] = (template, head)
            while len(self._heads) > TEMPLATE_CACHE_SIZE:
                _, (_, old) = self._heads.popitem(last=False)
                old.dispose()
        self.template = template
        self.head = head
        self._skin = None
        # a cached head keeps its own style: bring it in line with the toolbar (and show its
        # skin: a tab may have hidden it under its own objects)
        head.set_skin_visible(True)
        head.set_texture(self.act_texture.isChecked())
        head.set_wireframe(self.act_wire.isChecked())
        head.set_feature_points(self.act_fp.isChecked(), labels=self.act_labels.isChecked())
        head.set_scalars(None)
        self.act_texture.setEnabled(head.has_texture)
        self.act_texture.setToolTip(
            "Show the skin texture (off: plain shaded skin) (T)" if head.has_texture
            else "This template has no skin texture")
        self._rebuild_parts_menu()
        self._apply_pose()
        self._set_camera("front")

    def set_skin(self, skin: np.ndarray | None) -> None:
        """Show a deformed skin ``(n, 3)`` mm (None: the rest shape); the jaw preview applies on
        top."""
        if skin is not None:
            skin = np.asarray(skin, dtype=float)
            if self.template is not None and skin.shape != self.template.vertices.shape:
                raise ValueError(f"skin must have shape {self.template.vertices.shape}, got "
                                 f"{skin.shape}")
        self._skin = skin
        self._apply_pose()

    def set_frame(self, arrays: dict[str, np.ndarray]) -> None:
        """Show a posed frame ``{"skin": (n, 3), <part>: (k, 3), ...}`` (mm) as given."""
        if self.head is None:
            raise RuntimeError("set_frame needs a template: call set_template first")
        self.head.set_frame(arrays)
        self._request_render()

    def set_skin_scalars(self, values: np.ndarray | None, *, cmap: str = "viridis",
                         clim: tuple[float, float] | None = None, title: str = "") -> None:
        """Colour the skin by (n,) per-vertex ``values`` with a scalar bar; None turns it off."""
        if self.head is None:
            raise RuntimeError("set_skin_scalars needs a template: call set_template first")
        self.head.set_scalars(values, cmap=cmap, clim=clim, title=title)
        self._request_render()

    def jaw_angle(self) -> float:
        """Current jaw preview angle in radians."""
        return np.deg2rad(self.jaw_slider.value() / 10.0)

    def _apply_pose(self) -> None:
        if self.head is None or self.template is None:
            return
        self.head.update(self._skin if self._skin is not None else self.template.vertices,
                         jaw_angle=self.jaw_angle())
        self._request_render()

    def _rebuild_parts_menu(self) -> None:
        self.parts_menu.clear()
        self._part_actions.clear()
        if self.template is None:
            return
        for name, part in self.template.parts.items():
            label = name.replace("_", " ")
            act = self.parts_menu.addAction(label)
            act.setCheckable(True)
            act.setChecked(part.shown)
            act.setToolTip(f"Show or hide the {label}" if part.shown else
                           f"Show or hide the {label} (hidden at first: this template does not "
                           "carry the texture they need, so they draw as plain see-through cards)")
            act.toggled.connect(lambda on, n=name: self._on_part_toggle(n, on))
            self._part_actions[name] = act
            if self.head is not None:
                self.head.set_part_visible(name, part.shown)

    def _on_part_toggle(self, name: str, on: bool) -> None:
        if self.head is not None:
            self.head.set_part_visible(name, on)
            self._request_render()

    def _restyle(self, apply) -> None:
        """Apply one style change to the head (an actor property, nothing rebuilt); redraw."""
        if self.head is not None:
            apply(self.head)
            self._request_render()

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
        # drawn now: the new face and the new label reach the screen in one window update
        # (a render left to the event loop comes after Qt has shown the label: two updates)
        self.flush()
        self.jaw_changed.emit(self.jaw_angle())

    # ------------------------------------------------------------------ camera
    def reset_camera(self) -> None:
        self.plotter.renderer.ResetCamera()
        self._request_render()

    def _set_camera(self, name: str) -> None:
        if self.template is not None:
            set_view(self.plotter.renderer, self.template, name)
        self._request_render()

    def set_view(self, name: str) -> None:
        """``"front"``, ``"three_quarter"`` or ``"side"``."""
        self._set_camera(name)

    def screenshot(self, path) -> np.ndarray:
        """Render the current view (to ``path`` as PNG when given); returns the (h, w, 3) image."""
        self._render_timer.stop()
        self._render_refined()
        self.render_count += 1
        return self.plotter.screenshot(str(path) if path is not None else None)

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        self._refine_timer.start()  # the resized view was drawn without anti-aliasing

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        self._render_timer.stop()
        self._refine_timer.stop()
        self.plotter.close()
        super().closeEvent(event)
