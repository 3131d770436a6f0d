"""pyvista adapter for a head :class:`~app.model.head.template.Template`: skin (textured, plain or a
per-vertex heat map), its parts, optional feature-point spheres with labels; plus off-screen
rendering to PNG.

``HeadActor(plotter, template)`` adds everything to a plotter (an off-screen ``pv.Plotter`` or a
pyvistaqt ``QtInteractor``) once. Every later change is made in place on the existing VTK objects:
a new shape (``update``, ``set_frame``) overwrites the point and normal arrays of the meshes, the
feature-point spheres and the label anchors; a style toggle flips an actor property. No actor is
ever rebuilt after construction, so redrawing a frame costs one render. Nothing here renders: the
caller renders once per change.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyvista as pv
import scipy.sparse as sp
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor
from vtkmodules.vtkRenderingCore import vtkPolyDataMapper

from app.model.common.normals import weld_matrix
from app.model.head.interior import interior_shading
from app.model.head.template import Template
from app.model.remesh.scan import eyeball_colors
from app.render.draw_order import FrontToBack
from app.render.fp_overlay import FP_COLOR, FeaturePointMarks

__all__ = ["FP_COLOR", "HeadActor", "VIEWS", "quad_polydata", "render_template_png",
           "set_view"]

SKIN_COLOR = (0.87, 0.69, 0.60)
EDGE_COLOR = (0.25, 0.25, 0.3)
#: material of the teeth (enamel: a little glossy, lifted out of the mouth's shade)
TEETH_MATERIAL = {"ambient": 0.35, "diffuse": 1.0, "specular": 0.4, "specular_power": 40.0}
#: material of the gums, tongue and the cavity walls (moist: a soft highlight)
SOFT_MATERIAL = {"ambient": 0.08, "diffuse": 0.9, "specular": 0.15, "specular_power": 30.0}

#: camera set-ups: (direction from the focal point to the camera, view up)
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "three_quarter": ((0.62, 0.12, 0.78), (0.0, 1.0, 0.0)),
    "side": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "right": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, 1.0, 0.15), (0.0, 0.0, -1.0)),
    "below": ((0.0, -1.0, 0.25), (0.0, 0.0, 1.0)),
    "below_front": ((0.0, -0.62, 0.78), (0.0, 0.78, 0.62)),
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


class VertexNormals:
    """Area-weighted vertex normals of a fixed quad mesh, recomputed fast for new positions.

    The face -> vertex incidence is a sparse (n, m) matrix built once; ``__call__(points)`` takes
    (n, 3) positions and returns (n, 3) unit normals (zero for vertices no face uses). Given
    ``rest`` (n, 3) positions, vertices that coincide there (a UV seam) share one normal.
    """

    def __init__(self, faces: np.ndarray, n_vertices: int, rest: np.ndarray | None = None):
        f = np.asarray(faces, dtype=np.int64)
        self._a, self._b, self._c, self._d = f[:, 0], f[:, 1], f[:, 2], f[:, 3]
        tri = f[:, 2] == f[:, 3]
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[~tri, 3]])
        m = len(f)
        cols = np.concatenate([np.arange(m)] * 3 + [np.arange(m)[~tri]])
        self._incidence = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, m))
        if rest is not None:
            weld = weld_matrix(rest)
            if weld is not None:          # a UV seam: its two copies share one normal
                self._incidence = (weld @ self._incidence).tocsr()

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = points
        # the cross product of a quad's diagonals is twice its vector area (for a triangle
        # a, b, c, c it is the usual edge cross product)
        fn = np.cross(p[self._c] - p[self._a], p[self._d] - p[self._b])
        vn = self._incidence @ fn
        length = np.linalg.norm(vn, axis=1, keepdims=True)
        return vn / np.maximum(length, 1e-12)


class _Surface:
    """One mesh drawn by one actor whose points and normals are rewritten in place."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, smooth: bool = True):
        self.mesh = quad_polydata(vertices, faces)
        self._normals = (VertexNormals(faces, self.mesh.n_points, rest=self.mesh.points)
                         if smooth else None)
        if self._normals is not None:
            self.mesh.point_data["Normals"] = self._normals(self.mesh.points)
            self.mesh.point_data.active_normals_name = "Normals"
        self.mapper = vtkPolyDataMapper()
        self.mapper.SetInputData(self.mesh)
        self.mapper.ScalarVisibilityOff()
        self.actor = pv.Actor(mapper=self.mapper)  # a vtkActor with pyvista's .mapper/.prop
        self.prop = self.actor.GetProperty()
        self.prop.SetInterpolationToPhong()
        self.prop.SetSpecularPower(100.0)  # a tight highlight (VTK's default of 1 glows grey)

    def set_points(self, points: np.ndarray) -> None:
        """Move the (n, 3) points (mm) in place; normals follow."""
        view = self.points
        view[:] = points
        self.mesh.GetPoints().Modified()
        if self._normals is not None:
            normals = self.mesh.GetPointData().GetNormals()
            if normals is None or normals.GetNumberOfTuples() != len(view):
                self.mesh.point_data["Normals"] = self._normals(view)
                self.mesh.point_data.active_normals_name = "Normals"
            else:
                vtk_to_numpy(normals)[:] = self._normals(view)
                normals.Modified()
        self.mesh.Modified()

    @property
    def points(self) -> np.ndarray:
        """(n, 3) view of the mesh's point array (fetched each time: someone may have replaced
        the mesh's points object)."""
        return vtk_to_numpy(self.mesh.GetPoints().GetData())


class HeadActor:
    """A template drawn in a pyvista plotter, changed in place afterwards.

    ``show_texture`` uses the template texture when it has one (:attr:`has_texture`);
    ``feature_points`` draws a sphere per FP (and ``labels`` their names); ``wireframe`` shows the
    mesh edges; ``parts`` False hides the separate objects (True shows those with
    ``Part.shown``). Attributes: ``skin`` (the skin
    ``pv.PolyData``; its ``points`` are the drawn (n, 3) mm positions), ``part_meshes`` and
    ``part_actors`` by part name, ``skin_actor``.
    """

    def __init__(self, plotter, template: Template, *, jaw_angle: float = 0.0,
                 show_texture: bool = True, feature_points: bool = False, labels: bool = False,
                 wireframe: bool = False, parts: bool = True, fp_radius: float = 1.2):
        self.plotter = plotter
        self.template = template
        self._jaw_angle = float(jaw_angle)
        # the jaw angle the parts are drawn at (None: placed by set_frame)
        self._drawn_jaw: float | None = float(jaw_angle)
        self._skin_override: np.ndarray | None = None
        self._show_texture = bool(show_texture)
        self._wireframe = bool(wireframe)
        self._fp_on = bool(feature_points)
        self._labels_on = bool(labels)
        self._visible = True
        self._skin_visible = True
        self._scalars_on = False
        self._part_visible = {name: bool(parts) and part.shown
                              for name, part in template.parts.items()}
        posed = template.posed(jaw_angle)

        self._skin = _Surface(posed["skin"], template.faces)
        self.skin = self._skin.mesh
        self.skin.active_texture_coordinates = np.asarray(template.uv, dtype=np.float64)
        self._texture = None
        if template.texture is not None:
            self._texture = pv.Texture(np.ascontiguousarray(template.texture))
            self._texture.interpolate = True
        self.skin_actor = self._skin.actor
        # the inside of the mouth: per-vertex colours (the cavity darkening towards the throat,
        # the teeth off-white with a gum band) that multiply the texture or the plain colour
        shading = interior_shading(template, SKIN_COLOR)
        self.skin.point_data["shade_texture"] = rgb8(shading.skin_shade)
        self.skin.point_data["shade_plain"] = rgb8(shading.skin_plain * np.asarray(SKIN_COLOR))
        p = self._skin.prop
        p.SetSpecular(0.08)
        p.SetAmbient(0.12)
        p.SetEdgeColor(EDGE_COLOR)
        self._scalar_lut = None
        self._scalar_lut_name = ""
        self.scalar_bar = vtkScalarBarActor()
        self.scalar_bar.SetNumberOfLabels(5)
        self.scalar_bar.SetOrientationToVertical()
        self.scalar_bar.SetPosition(0.86, 0.1)
        self.scalar_bar.SetWidth(0.1)
        self.scalar_bar.SetHeight(0.6)
        self.scalar_bar.SetLabelFormat("%.3g")
        for tp in (self.scalar_bar.GetLabelTextProperty(), self.scalar_bar.GetTitleTextProperty()):
            tp.ItalicOff()
            tp.ShadowOff()
            tp.SetColor(0.92, 0.92, 0.92)
        self.scalar_bar.GetTitleTextProperty().SetFontSize(12)
        self.scalar_bar.UnconstrainedFontSizeOn()
        self.scalar_bar.GetLabelTextProperty().SetFontSize(11)
        self.scalar_bar.VisibilityOff()
        self.scalar_bar.PickableOff()

        self._parts: dict[str, _Surface] = {}
        self.part_meshes: dict[str, pv.PolyData] = {}
        self.part_actors: dict[str, pv.Actor] = {}
        no_pupils = not any(n.startswith("pupil") for n in template.parts)
        for name, part in template.parts.items():
            surf = _Surface(posed[name], part.faces)
            prop = surf.prop
            if name.startswith("eyeball") and no_pupils:
                # no pupil part (the ICT model: its iris lies behind an opaque-drawn cornea):
                # pupil and iris painted on the eyeball, as the capture studio does
                surf.mesh.point_data["rgb"] = eyeball_colors(surf.mesh.points).astype(np.uint8)
                use_point_colors(surf.mapper, "rgb")
            elif name in shading.parts:
                surf.mesh.point_data["rgb"] = rgb8(shading.parts[name] * np.asarray(part.color))
                use_point_colors(surf.mapper, "rgb")
            else:
                prop.SetColor(part.color)
            prop.SetSpecular(0.3 if "eye" in name else 0.1)
            prop.SetOpacity(part.opacity)
            prop.SetEdgeColor(EDGE_COLOR)
            material = TEETH_MATERIAL if name.endswith("teeth") else (
                SOFT_MATERIAL if name in shading.parts else None)
            if material is not None:
                apply_material(prop, material)
            if part.opacity < 1.0:
                # see-through cards (eyelashes) must not hide what lies behind them in depth
                prop.BackfaceCullingOff()
            self._parts[name] = surf
            self.part_meshes[name] = surf.mesh
            self.part_actors[name] = surf.actor

        names = sorted(template.feature_points, key=_fp_key)
        self._fp_index = np.array([template.feature_points[n] for n in names], dtype=np.int64)
        self._fp = FeaturePointMarks(plotter.renderer, names, fp_radius) if names else None
        self._fp_stale = True           # the marks lag the skin (moved only while shown)
        # the skin's faces drawn nearest first (the same picture, less shading hidden away)
        self._order = FrontToBack(plotter.renderer, self.skin, template.faces, template.vertices)

        self._apply_style()
        self._move_feature_points()
        self._actors_added = False
        self._add_actors()

    # ------------------------------------------------------------------ actors
    def _all_actors(self) -> list:
        actors = [self.skin_actor, *self.part_actors.values()]
        if self._fp is not None:
            actors += [self._fp.actor, self._fp.label_actor]
        return actors

    def _add_actors(self) -> None:
        ren = self.plotter.renderer
        for a in [self.skin_actor, *self.part_actors.values()]:
            ren.AddViewProp(a)
        if self._fp is not None:
            ren.AddViewProp(self._fp.actor)
            ren.AddViewProp(self._fp.label_actor)
        ren.AddViewProp(self.scalar_bar)
        self._actors_added = True

    def remove(self) -> None:
        """Take every actor of this head out of the plotter (the object can be added back)."""
        ren = self.plotter.renderer
        for a in [self.skin_actor, *self.part_actors.values()]:
            ren.RemoveViewProp(a)
        if self._fp is not None:
            ren.RemoveViewProp(self._fp.actor)
            ren.RemoveViewProp(self._fp.label_actor)
        ren.RemoveViewProp(self.scalar_bar)
        self._actors_added = False

    def dispose(self) -> None:
        """Remove the actors for good (the head is not used again)."""
        self.remove()
        self._order.detach()
        if self._fp is not None:
            self._fp.detach()

    def set_visible(self, visible: bool) -> None:
        """Show or hide the whole head (skin, parts, feature points, labels, scalar bar)."""
        self._visible = bool(visible)
        if self._visible and not self._actors_added:
            self._add_actors()
        self._apply_style()

    def _apply_style(self) -> None:
        vis = self._visible
        self.skin_actor.SetVisibility(vis and self._skin_visible)
        tex = self._show_texture and self._texture is not None and not self._scalars_on
        self.skin_actor.SetTexture(self._texture if tex else None)
        sp_ = self._skin.prop
        sp_.SetColor((1.0, 1.0, 1.0) if tex else SKIN_COLOR)
        sp_.SetEdgeVisibility(self._wireframe)
        m = self._skin.mapper
        if not self._scalars_on:  # the mouth's colours (a heat map sets its own array)
            use_point_colors(m, "shade_texture" if tex else "shade_plain")
        m.SetScalarVisibility(True)
        self.scalar_bar.SetVisibility(vis and self._scalars_on)
        for name, surf in self._parts.items():
            surf.actor.SetVisibility(vis and self._part_visible[name])
            surf.prop.SetEdgeVisibility(self._wireframe)
        if self._fp is not None:
            self._fp.actor.SetVisibility(vis and self._fp_on)
            self._fp.label_actor.SetVisibility(vis and self._fp_on and self._labels_on)
            if self._fp_stale:
                self._move_feature_points()

    # ------------------------------------------------------------------ style
    @property
    def has_texture(self) -> bool:
        """True if the template carries a skin texture (the texture toggle has an effect)."""
        return self._texture is not None

    def set_texture(self, on: bool) -> None:
        self._show_texture = bool(on)
        self._apply_style()

    def set_wireframe(self, on: bool) -> None:
        self._wireframe = bool(on)
        self._apply_style()

    def set_part_visible(self, name: str, visible: bool) -> None:
        if name not in self._part_visible:
            raise KeyError(f"template {self.template.name!r} has no part {name!r}; it has "
                           f"{sorted(self._part_visible)}")
        self._part_visible[name] = bool(visible)
        self._apply_style()

    def set_skin_visible(self, visible: bool) -> None:
        self._skin_visible = bool(visible)
        self._apply_style()

    def set_feature_points(self, on: bool, labels: bool = False) -> None:
        """Show the FP spheres (``on``) and their names (``labels``, only with ``on``)."""
        self._fp_on = bool(on)
        self._labels_on = bool(labels)
        self._apply_style()

    def set_scalars(self, values: np.ndarray | None, *, cmap: str = "viridis",
                    clim: tuple[float, float] | None = None, title: str = "") -> None:
        """Colour the skin by (n,) per-vertex ``values`` through ``cmap`` with a scalar bar titled
        ``title``; ``clim`` (lo, hi) fixes the colour range (default: the values' range). None
        turns the heat map off (texture or plain skin back)."""
        if values is None:
            self._scalars_on = False
            self._apply_style()
            return
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        n = self.skin.n_points
        if v.shape != (n,):
            raise ValueError(f"skin scalars must have shape ({n},), got {np.shape(values)}")
        finite = v[np.isfinite(v)]
        if clim is None:
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        else:
            lo, hi = float(clim[0]), float(clim[1])
        if clim is not None and not hi > lo:
            raise ValueError(f"clim must be (low, high) with low < high, got {clim}")
        if not hi > lo:  # constant values: any range containing them
            lo, hi = lo - 0.5, lo + 0.5
        pd = self.skin.GetPointData()
        if pd.HasArray("heat") and self.skin.point_data["heat"].shape == (n,):
            vtk_to_numpy(pd.GetArray("heat"))[:] = v
            pd.GetArray("heat").Modified()
        else:
            self.skin.point_data.set_array(v, "heat")
        if self._scalar_lut is None or self._scalar_lut_name != cmap:
            self._scalar_lut = pv.LookupTable(cmap=cmap)
            self._scalar_lut.SetNanColor(0.5, 0.5, 0.5, 1.0)
            self._scalar_lut_name = cmap
        self._scalar_lut.SetTableRange(lo, hi)
        m = self._skin.mapper
        m.SetLookupTable(self._scalar_lut)
        m.SetScalarModeToUsePointFieldData()
        m.SelectColorArray("heat")
        m.SetColorModeToMapScalars()
        m.UseLookupTableScalarRangeOff()
        m.SetScalarRange(lo, hi)
        m.InterpolateScalarsBeforeMappingOn()
        self.scalar_bar.SetLookupTable(self._scalar_lut)
        self.scalar_bar.SetTitle(title)
        self._scalars_on = True
        self._apply_style()

    # ------------------------------------------------------------------ shape
    def _move_feature_points(self) -> None:
        """Put the feature-point marks on the skin (left until shown while they are hidden)."""
        if self._fp is None:
            return
        if not (self._visible and self._fp_on):
            self._fp_stale = True
            return
        self._fp_stale = False
        normals = vtk_to_numpy(self.skin.GetPointData().GetNormals())
        self._fp.set_positions(self._skin.points[self._fp_index], normals[self._fp_index])

    def update(self, vertices: np.ndarray | None = None, jaw_angle: float | None = None) -> None:
        """Move the skin to ``vertices`` ((n, 3) mm, before the jaw) and/or open the jaw
        (``jaw_angle`` rad); parts that follow the jaw move with it. In place."""
        if vertices is not None:
            self._skin_override = np.asarray(vertices, dtype=np.float64)
        if jaw_angle is not None:
            self._jaw_angle = float(jaw_angle)
        posed = self.template.posed(self._jaw_angle, skin=self._skin_override)
        if self._drawn_jaw is None:  # parts were placed by a frame: put every one back
            pass
        elif self._jaw_angle == self._drawn_jaw:
            # the jaw stayed: only the skin moves (parts do not follow a skin change)
            posed = {"skin": posed["skin"]}
        else:  # parts on the skull never move with the jaw
            posed = {k: a for k, a in posed.items()
                     if k == "skin" or self.template.parts[k].follows == "jaw"}
        self._drawn_jaw = self._jaw_angle
        self._set_arrays(posed)

    def set_frame(self, arrays: dict[str, np.ndarray]) -> None:
        """Draw a whole posed frame ``{"skin": (n, 3), <part>: (k, 3), ...}`` (mm) as given (no
        jaw applied on top; a part left out keeps its current position). In place."""
        unknown = set(arrays) - {"skin"} - set(self._parts)
        if unknown:
            raise KeyError(f"frame has arrays the template {self.template.name!r} does not: "
                           f"{sorted(unknown)}")
        for name, arr in arrays.items():
            want = self.skin.n_points if name == "skin" else self._parts[name].mesh.n_points
            if np.shape(arr) != (want, 3):
                raise ValueError(f"frame array {name!r} must have shape ({want}, 3), got "
                                 f"{np.shape(arr)}")
        self._set_arrays(arrays)
        self._drawn_jaw = None

    def _set_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        if "skin" in arrays:
            self._skin.set_points(arrays["skin"])
            self._move_feature_points()
        for name, surf in self._parts.items():
            new = arrays.get(name)
            if new is not None and not np.array_equal(surf.points, new):
                surf.set_points(new)


def rgb8(colors: np.ndarray) -> np.ndarray:
    """(n, 3) colours 0..1 -> uint8 0..255 (a VTK direct-colour array)."""
    return np.clip(np.round(np.asarray(colors) * 255.0), 0, 255).astype(np.uint8)


def use_point_colors(mapper, array: str) -> None:
    """Draw ``mapper``'s mesh in its uint8 point array ``array`` as they are (no lookup table;
    a texture multiplies them)."""
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray(array)
    mapper.SetColorModeToDirectScalars()
    mapper.ScalarVisibilityOn()


def apply_material(prop, material: dict) -> None:
    """Set ``prop``'s ambient, diffuse and specular terms from ``material``
    (:data:`TEETH_MATERIAL`, :data:`SOFT_MATERIAL`)."""
    prop.SetAmbient(material["ambient"])
    prop.SetDiffuse(material["diffuse"])
    prop.SetSpecular(material["specular"])
    prop.SetSpecularPower(material["specular_power"])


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
