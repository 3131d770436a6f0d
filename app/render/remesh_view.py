"""What the Remesh tab draws in the 3D viewer: the scan, the fitted head (optionally as a heat
map of its distance to the scan) and the landmarks (coloured by confidence, labelled, draggable).

Everything is drawn in the scan's frame (mm). Fed from model objects
(:class:`app.model.remesh.scan.CylindricalScan`, :class:`app.model.remesh.fit.FitResult`).

The landmark labels are 2D text placed in pixels before every render (:func:`place_labels`):
beside their point, never over a scale bar or its title (the heat map's bar keeps its text
inside its box, so the box is what labels avoid), and apart from each other where there is
room.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyvista as pv

from app.render.head import quad_polydata

#: colour of a landmark by confidence: low red, middle amber, high green
_LOW, _MID, _HIGH = np.array([0.9, 0.2, 0.15]), np.array([0.95, 0.7, 0.1]), np.array(
    [0.2, 0.8, 0.3])


#: the fit's heat map (and its scalar bar's title)
FIT_SCALARS = "distance to scan (mm)"
#: the heat map's scale bar: bottom centre, its title and tick labels sized to fit inside it
FIT_BAR = {"title": FIT_SCALARS, "vertical": False, "position_x": 0.3, "position_y": 0.02,
           "width": 0.4, "height": 0.09, "n_labels": 5, "fmt": "%.1f"}
LABEL_FONT_PX = 11
#: pixels between a label and its point, a scale bar or the view's edge
LABEL_GAP_PX = 4

Box = tuple[float, float, float, float]          # x0, y0, x1, y1 display pixels, y up


def _hits(box: Box, others) -> bool:
    x0, y0, x1, y1 = box
    return any(x0 < b[2] and b[0] < x1 and y0 < b[3] and b[1] < y1 for b in others)


def place_labels(anchors: np.ndarray, sizes: np.ndarray, blocked: list[Box],
                 viewport: tuple[float, float], gap: float = LABEL_GAP_PX) -> list[Box]:
    """Boxes for labels of size ``sizes`` (n, 2) px beside their ``anchors`` (n, 2) display
    px (y up) in a ``viewport`` (w, h): right-above the point, else left-above, right-below,
    left-below; never over a ``blocked`` box (a scale bar), moved just above or below it when
    the point itself lies under one; apart from the labels placed before where one of those
    places is free (top labels first). Every box stays inside the viewport."""
    w_view, h_view = viewport
    order = np.argsort(-np.asarray(anchors, dtype=float)[:, 1], kind="stable")
    out: list[Box | None] = [None] * len(anchors)
    placed: list[Box] = []

    def clamp(x: float, y: float, w: float, h: float) -> Box:
        x = min(max(x, 0.0), max(w_view - w, 0.0))
        y = min(max(y, 0.0), max(h_view - h, 0.0))
        return (x, y, x + w, y + h)

    for i in order:
        ax, ay = (float(v) for v in anchors[i])
        w, h = (float(v) for v in sizes[i])
        cands = [(ax + gap, ay + gap), (ax - gap - w, ay + gap), (ax + gap, ay - gap - h),
                 (ax - gap - w, ay - gap - h)]
        for b in blocked:                            # beside the bar when the point is under it
            cands += [(ax + gap, b[3] + gap + k * (h + 1)) for k in range(4)]
            cands += [(ax + gap, b[1] - gap - h - k * (h + 1)) for k in range(4)]
        boxes = [clamp(x, y, w, h) for x, y in cands]
        free = [b for b in boxes if not _hits(b, blocked)] or boxes
        best = next((b for b in free if not _hits(b, placed)), free[0])
        out[i] = best
        placed.append(best)
    return out


def confidence_color(c: float) -> tuple[float, float, float]:
    c = float(np.clip(c, 0.0, 1.0))
    rgb = _LOW + (_MID - _LOW) * (c / 0.5) if c < 0.5 else _MID + (_HIGH - _MID) * ((c - 0.5)
                                                                                   / 0.5)
    return tuple(float(x) for x in rgb)


class RemeshScene:
    """Actors of the Remesh tab in ``plotter`` (add once; ``clear`` removes them)."""

    def __init__(self, plotter):
        self.plotter = plotter
        self._actors: dict[str, object] = {}
        self._scan_mesh: pv.PolyData | None = None
        self.show_scan = True
        self.show_fit = True
        self.heat = True
        #: (3,) mm the scan is drawn shifted by (side by side with the fit), zero = overlaid
        self.scan_offset = np.zeros(3)
        self.drag_callback: Callable[[str, np.ndarray], None] | None = None
        self._widget_names: list[str] = []
        #: False while another tab has the shared view: nothing of this scene is drawn
        self.shown = True
        #: actor key -> (3,) mm point of each landmark label
        self._label_points: dict[str, np.ndarray] = {}
        self._observer = None
        #: the labels' boxes as last placed (display px, y up)
        self.label_boxes: list[Box] = []

    # ------------------------------------------------------------------ content
    def set_scan(self, scan) -> None:
        """Draw a cylindrical scan as a coloured surface (its own colours)."""
        v, q, _uv = scan.to_mesh()
        self._scan_points = v
        mesh = quad_polydata(v + self.scan_offset, q)
        mesh.point_data["rgb"] = scan.texture[scan.valid].astype(np.uint8)
        self._scan_mesh = mesh
        self._replace("scan", lambda: self.plotter.add_mesh(
            mesh, scalars="rgb", rgb=True, name="remesh-scan", pickable=True,
            opacity=0.55 if self._overlaid() else 1.0, smooth_shading=True, render=False))
        self._set_visible("scan", self.show_scan)

    def set_fit(self, template, skin_scan: np.ndarray, distance: np.ndarray | None) -> None:
        """Draw the fitted skin (scan frame); with ``heat``, coloured by the signed distance (mm)
        from each vertex to the scan along its ray (grey where the scan has no data)."""
        mesh = quad_polydata(skin_scan, template.faces)
        kw = {}
        if self.heat and distance is not None:
            d = np.where(np.isfinite(distance), distance, np.nan)
            mesh.point_data[FIT_SCALARS] = d
            kw = dict(scalars=FIT_SCALARS, cmap="coolwarm", clim=(-3.0, 3.0),
                      nan_color="lightgrey", scalar_bar_args=dict(FIT_BAR))
        else:
            kw = dict(color=(0.85, 0.72, 0.62))
        self._replace("fit", lambda: self.plotter.add_mesh(
            mesh, name="remesh-fit", pickable=False, smooth_shading=True, render=False, **kw))
        bars = getattr(self.plotter, "scalar_bars", None) or {}
        bar = bars[FIT_SCALARS] if FIT_SCALARS in bars.keys() else None
        if bar is not None:
            # text sized to fit the bar's box (pyvista's fixed sizes let the title run over the
            # tick labels and out of the box the labels keep clear of)
            bar.SetUnconstrainedFontSize(False)
        self._set_visible("fit", self.show_fit)

    def set_landmarks(self, landmarks: dict, errors: dict | None = None,
                      selected: str | None = None) -> None:
        """Landmarks name -> Feature (position, confidence, cue): spheres coloured by confidence,
        labels with the name and confidence; the selected one larger."""
        for k in [k for k in self._actors if k.startswith("lm:")]:
            self._remove(self._actors.pop(k))
        self._label_points = {}
        for name, f in landmarks.items():
            r = 2.2 if name == selected else 1.4
            sphere = pv.Sphere(radius=r, center=np.asarray(f.position, dtype=float))
            self._actors[f"lm:{name}"] = self.plotter.add_mesh(
                sphere, color=confidence_color(f.confidence), name=f"remesh-lm-{name}",
                pickable=False, render=False)
            err = f" {errors[name]:.1f} mm" if errors and name in errors else ""
            self._actors[f"lm:label:{name}"] = self._label_actor(
                f"{name} {f.confidence:.2f}{err}")
            self._label_points[f"lm:label:{name}"] = np.asarray(f.position, dtype=float)
        self._watch_renders()
        if not self.shown:
            for k in self._actors:
                if k.startswith("lm:"):
                    self._actors[k].SetVisibility(False)

    # ------------------------------------------------------------------ labels
    def _label_actor(self, text: str):
        from vtkmodules.vtkRenderingCore import vtkTextActor

        a = vtkTextActor()
        a.SetInput(text)
        tp = a.GetTextProperty()
        tp.SetFontSize(LABEL_FONT_PX)
        tp.SetColor(0.0, 0.0, 0.0)
        tp.SetBackgroundColor(0.5, 0.5, 0.5)
        tp.SetBackgroundOpacity(0.4)
        a.PickableOff()
        self.plotter.renderer.AddViewProp(a)
        return a

    def _watch_renders(self) -> None:
        """Place the labels before every render of the view (the camera may have moved)."""
        if getattr(self, "_observer", None) is None:
            self._observer = self.plotter.renderer.AddObserver(
                "StartEvent", lambda *_: self.place_labels())

    def _blocked_boxes(self) -> list[Box]:
        """Display boxes (px) of the visible scale bars, a gap around each."""
        ren = self.plotter.renderer
        out = []
        for bar in (getattr(self.plotter, "scalar_bars", None) or {}).values():
            if not bar.GetVisibility():
                continue
            x0, y0 = bar.GetPositionCoordinate().GetComputedDisplayValue(ren)
            x1, y1 = bar.GetPosition2Coordinate().GetComputedDisplayValue(ren)
            g = LABEL_GAP_PX
            out.append((min(x0, x1) - g, min(y0, y1) - g, max(x0, x1) + g, max(y0, y1) + g))
        return out

    def place_labels(self) -> list[Box]:
        """Move the landmark labels to where :func:`place_labels` puts them for the current
        camera; returns their boxes (display px, y up)."""
        keys = [k for k in self._label_points if k in self._actors]
        actors = [self._actors[k] for k in keys]
        if not actors or not self.shown:
            return []
        ren = self.plotter.renderer
        anchors = np.zeros((len(actors), 2))
        sizes = np.zeros((len(actors), 2))
        bbox = [0.0] * 4
        for i, (a, k) in enumerate(zip(actors, keys, strict=True)):
            ren.SetWorldPoint(*self._label_points[k], 1.0)
            ren.WorldToDisplay()
            anchors[i] = ren.GetDisplayPoint()[:2]
            # the text (left and bottom justified: it starts at the actor's position) and its
            # background; only the size is used, the box's corner is the position
            a.GetBoundingBox(ren, bbox)
            sizes[i] = (bbox[1] - bbox[0] + 2, bbox[3] - bbox[2] + 2)
        w, h = ren.GetSize()
        boxes = place_labels(anchors, sizes, self._blocked_boxes(), (w, h))
        for a, b in zip(actors, boxes, strict=True):
            a.SetPosition(b[0] + 1, b[1] + 1)
        self.label_boxes = boxes
        return boxes

    def enable_dragging(self, landmarks: dict, callback: Callable[[str, np.ndarray], None]) -> None:
        """Sphere widgets on the landmarks; dropping one calls ``callback(name, centre)``."""
        names = list(landmarks)
        centres = [np.asarray(landmarks[n].position, dtype=float) for n in names]
        if names and names == self._widget_names:
            # the same landmarks: move the existing handles (switching widgets on and off
            # renders the whole scene each time)
            helper = getattr(self.plotter, "widgets", None)
            widgets = helper.sphere_widgets if helper is not None and hasattr(
                helper, "sphere_widgets") else self.plotter.sphere_widgets
            for w, c in zip(widgets, centres, strict=False):
                w.SetCenter(*c)
            self._widget_centres = dict(zip(names, centres, strict=True))
            self.drag_callback = callback
            return
        self.disable_dragging()
        if not names:
            return
        self._widget_names = names
        self._widget_centres = dict(zip(names, centres, strict=True))

        def moved(centre, index=0):
            self.drag_callback_fired(names[int(index)], np.asarray(centre, dtype=float))

        self.drag_callback = callback
        with self._no_render():
            self.plotter.add_sphere_widget(moved, center=centres, radius=1.6, color="white",
                                           style="wireframe", interaction_event="end",
                                           pass_widget=False)

    def _no_render(self):
        """Switching VTK widgets on or off renders the scene each time: hold that off (one
        render follows when the tab redraws)."""
        from contextlib import contextmanager

        @contextmanager
        def hold():
            iren = getattr(getattr(self.plotter, "iren", None), "interactor", None)
            if iren is None:
                yield
                return
            iren.EnableRenderOff()
            try:
                yield
            finally:
                iren.EnableRenderOn()

        return hold()

    def drag_callback_fired(self, name: str, centre: np.ndarray) -> None:
        """A sphere was dropped at ``centre``; one that did not move is no edit."""
        before = getattr(self, "_widget_centres", {}).get(name)
        if before is not None and np.linalg.norm(np.asarray(centre) - before) < 0.05:
            return
        if self.drag_callback is not None:
            self.drag_callback(name, centre)

    def disable_dragging(self) -> None:
        if self._widget_names:
            with self._no_render():
                self.plotter.clear_sphere_widgets()
            self._widget_names = []

    # ------------------------------------------------------------------ visibility
    def set_visibility(self, *, scan: bool | None = None, fit: bool | None = None,
                       heat: bool | None = None) -> None:
        if scan is not None:
            self.show_scan = scan
            self._set_visible("scan", scan)
        if fit is not None:
            self.show_fit = fit
            self._set_visible("fit", fit)
            if "scan" in self._actors:
                self._actors["scan"].GetProperty().SetOpacity(0.55 if self._overlaid() else 1.0)
        if heat is not None:
            self.heat = heat

    def set_shown(self, on: bool) -> None:
        """Show the whole scene (scan, fit and landmarks as their switches say) or nothing of
        it, scalar bar included (another tab has the view)."""
        self.shown = bool(on)
        for k, a in self._actors.items():
            if k == "scan":
                a.SetVisibility(self.shown and self.show_scan)
            elif k == "fit":
                a.SetVisibility(self.shown and self.show_fit)
            else:
                a.SetVisibility(self.shown)
        bars = getattr(self.plotter, "scalar_bars", None) or {}
        for title in list(bars.keys()):
            if title == FIT_SCALARS:
                bars[title].SetVisibility(self.shown and self.show_fit and self.heat)

    def _overlaid(self) -> bool:
        return self.show_fit and not np.any(self.scan_offset)

    def label_actors(self) -> list:
        """The 2D actors of the landmark labels."""
        return [self._actors[k] for k in self._label_points if k in self._actors]

    def _remove(self, actor) -> None:
        if actor.IsA("vtkActor2D"):
            self.plotter.renderer.RemoveViewProp(actor)
        else:
            self.plotter.remove_actor(actor, render=False)

    def is_scan_actor(self, actor) -> bool:
        return actor is not None and actor is self._actors.get("scan")

    def _set_visible(self, key: str, on: bool) -> None:
        a = self._actors.get(key)
        if a is not None:
            a.SetVisibility(bool(on) and self.shown)

    def _replace(self, key: str, make) -> None:
        old = self._actors.pop(key, None)
        if old is not None:
            self._remove(old)
        self._actors[key] = make()

    def clear(self) -> None:
        self.disable_dragging()
        for a in self._actors.values():
            self._remove(a)
        self._actors.clear()
        if getattr(self, "_observer", None) is not None:
            self.plotter.renderer.RemoveObserver(self._observer)
            self._observer = None

    def pick_on_scan(self, point: np.ndarray) -> np.ndarray | None:
        """The scan vertex nearest a picked 3D point (None without a scan)."""
        if self._scan_mesh is None:
            return None
        i = self._scan_mesh.find_closest_point(np.asarray(point, dtype=float) + self.scan_offset)
        return np.asarray(self._scan_points[i], dtype=float)
