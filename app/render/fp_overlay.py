"""Feature points drawn on a head: a small sphere per point (one mesh) and their names as labels.

Both are built once and follow the skin in place (:meth:`FeaturePointMarks.set_positions`).

The labels are a single textured 2D mesh: every name is rendered once into a texture atlas
(Pillow's bundled font), and before each render the visible names are placed as screen-aligned
quads in pixels. A label is shown when its anchor (``LABEL_OFFSET_MM`` out along the skin normal)
faces the camera and lies in the view, nearest labels first, and a label that would overlap one
already placed is left out, so the names stay readable. This costs a fraction of a millisecond of
numpy per render instead of re-laying out text (VTK's label placement mapper and its depth-buffer
read took a large share of every frame with software OpenGL).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv
from PIL import Image, ImageDraw, ImageFont
from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkPolyDataMapper,
    vtkPolyDataMapper2D,
    vtkTexturedActor2D,
)

FP_COLOR = (0.1, 0.45, 0.95)
LABEL_OFFSET_MM = 2.0
LABEL_FONT_PX = 12
_PAD = 3  # pixels of background around the text


def _font(px: int):
    try:
        return ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


def label_atlas(names: list[str], font_px: int = LABEL_FONT_PX) -> tuple[np.ndarray, np.ndarray]:
    """Render ``names`` into one RGBA texture (white text on a see-through grey rounded box).

    Returns ``(atlas, boxes)``: atlas (H, W, 4) uint8 with row 0 at the top, and boxes (n, 4)
    int ``(x, y, w, h)`` pixel rectangles of each label in it (y from the top).
    """
    font = _font(font_px)
    sizes = []
    for name in names:
        x0, y0, x1, y1 = font.getbbox(name)
        sizes.append((int(x1 - min(x0, 0)) + 2 * _PAD, int(font_px * 1.25) + 2 * _PAD))
    width = max((w for w, _ in sizes), default=1)
    height = sum(h + 1 for _, h in sizes) or 1
    img = Image.new("RGBA", (width, height), (0, 0, 0, 0))
    draw = ImageDraw.Draw(img)
    boxes = np.zeros((len(names), 4), dtype=np.int64)
    y = 0
    for i, (name, (w, h)) in enumerate(zip(names, sizes)):
        draw.rounded_rectangle([0, y, w - 1, y + h - 1], radius=3, fill=(128, 128, 128, 110))
        draw.text((_PAD, y + _PAD), name, font=font, fill=(255, 255, 255, 255),
                  stroke_width=1, stroke_fill=(20, 20, 24, 255))
        boxes[i] = (0, y, w, h)
        y += h + 1
    return np.asarray(img), boxes


def place_labels(display_xy: np.ndarray, depth: np.ndarray, candidates: np.ndarray,
                 sizes: np.ndarray) -> np.ndarray:
    """Greedy non-overlapping placement: nearest first, a label overlapping a placed one is
    dropped. ``display_xy`` (n, 2) pixels of the label centres, ``depth`` (n,) any monotone
    distance, ``candidates`` (n,) bool, ``sizes`` (n, 2) pixel width and height. Returns the
    (n,) bool mask of labels to draw."""
    n = len(display_xy)
    shown = np.zeros(n, dtype=bool)
    order = np.argsort(depth, kind="stable")
    order = order[np.asarray(candidates, dtype=bool)[order]]
    if not len(order):
        return shown
    lo = display_xy - sizes / 2.0
    hi = display_xy + sizes / 2.0
    # every pair's overlap at once (the candidates only), then the greedy pass over rows
    a = order
    overlap = ((lo[a, None, 0] < hi[None, a, 0]) & (lo[None, a, 0] < hi[a, None, 0]) &
               (lo[a, None, 1] < hi[None, a, 1]) & (lo[None, a, 1] < hi[a, None, 1]))
    taken = np.zeros(len(a), dtype=bool)
    for k in range(len(a)):
        if not (overlap[k] & taken).any():
            taken[k] = True
    shown[a[taken]] = True
    return shown


class FeaturePointMarks:
    """Spheres at the feature points plus their name labels, for one renderer.

    ``names`` FP names; ``radius`` sphere radius in mm. Add :attr:`actor` (3D) and
    :attr:`label_actor` (2D) to the renderer; :meth:`set_positions` moves both.
    """

    def __init__(self, renderer, names: list[str], radius: float):
        self.renderer = renderer
        self.names = list(names)
        n = len(self.names)
        sphere = pv.Sphere(radius=radius, theta_resolution=8, phi_resolution=6)
        k = sphere.n_points
        self._offsets = np.asarray(sphere.points, dtype=np.float64)
        faces = sphere.faces.reshape(-1, 4)[:, 1:]  # all triangles
        cells = faces[None] + (np.arange(n) * k)[:, None, None]
        flat = np.column_stack([np.full(n * len(faces), 3), cells.reshape(-1, 3)]).ravel()
        self.glyphs = pv.PolyData(np.zeros((n * k, 3)), flat)
        self.glyphs.point_data["Normals"] = np.tile(sphere.point_normals, (n, 1))
        self.glyphs.point_data.active_normals_name = "Normals"
        self._glyph_points = vtk_to_numpy(self.glyphs.GetPoints().GetData())
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(self.glyphs)
        mapper.ScalarVisibilityOff()
        self.actor = vtkActor()
        self.actor.SetMapper(mapper)
        prop = self.actor.GetProperty()
        prop.SetColor(FP_COLOR)
        prop.SetInterpolationToPhong()
        prop.SetSpecularPower(100.0)
        self.actor.PickableOff()

        self.anchors = np.zeros((n, 3))
        self.normals = np.zeros((n, 3))
        atlas, boxes = label_atlas(self.names)
        h_img, w_img = atlas.shape[:2]
        self._sizes = boxes[:, 2:].astype(np.float64)
        # texture coordinates: VTK's image rows run bottom-up
        u0, u1 = boxes[:, 0] / w_img, (boxes[:, 0] + boxes[:, 2]) / w_img
        v1, v0 = 1.0 - boxes[:, 1] / h_img, 1.0 - (boxes[:, 1] + boxes[:, 3]) / h_img
        tc = np.stack([np.column_stack([u0, v0]), np.column_stack([u1, v0]),
                       np.column_stack([u1, v1]), np.column_stack([u0, v1])], axis=1)
        quads = np.arange(4 * n).reshape(n, 4)
        self.quads = pv.PolyData(np.zeros((4 * n, 3)),
                                 np.column_stack([np.full(n, 4), quads]).ravel())
        tcoords = numpy_to_vtk(tc.reshape(-1, 2).astype(np.float32), deep=True)
        tcoords.SetName("TCoords")
        self.quads.GetPointData().SetTCoords(tcoords)
        self._quad_points = vtk_to_numpy(self.quads.GetPoints().GetData())
        texture = pv.Texture(np.ascontiguousarray(atlas))  # array row 0 -> top of the texture
        texture.InterpolateOff()
        mapper2d = vtkPolyDataMapper2D()
        mapper2d.SetInputData(self.quads)
        mapper2d.ScalarVisibilityOff()
        self.label_actor = vtkTexturedActor2D()
        self.label_actor.SetMapper(mapper2d)
        self.label_actor.SetTexture(texture)
        self.label_actor.PickableOff()
        self.shown = np.zeros(n, dtype=bool)  # labels drawn in the last render
        self._moved = 0                        # set_positions calls (the layout follows them)
        self._laid_out_for = None              # what the last layout was made for
        self.layouts = 0                       # (tests) layouts made
        self._observer = renderer.AddObserver("StartEvent", self._before_render)

    def detach(self) -> None:
        """Stop following the renderer (before the actors are dropped)."""
        if self._observer is not None:
            self.renderer.RemoveObserver(self._observer)
            self._observer = None

    def set_positions(self, points: np.ndarray, normals: np.ndarray) -> None:
        """(n_fp, 3) feature point positions (mm) and skin unit normals there."""
        self._glyph_points[:] = (points[:, None, :] + self._offsets[None]).reshape(-1, 3)
        self.glyphs.GetPoints().Modified()
        self.glyphs.Modified()
        self.anchors = points + LABEL_OFFSET_MM * normals
        self.normals = np.asarray(normals, dtype=np.float64)
        self._moved += 1

    def _before_render(self, *_args) -> None:
        if not self.label_actor.GetVisibility() or not len(self.names):
            return
        self.layout()

    def layout(self) -> None:
        """Place the labels for the renderer's current camera and size (called before each
        render while the labels are visible)."""
        ren = self.renderer
        w, h = ren.GetSize()
        if w < 2 or h < 2:
            return
        cam = ren.GetActiveCamera()
        m = cam.GetCompositeProjectionTransformMatrix(w / h, -1.0, 1.0)
        proj = np.empty(16)
        m.DeepCopy(proj, m)
        proj = proj.reshape(4, 4)
        key = (self._moved, w, h, ren.GetOrigin(), cam.GetParallelProjection(),
               cam.GetPosition(), proj.tobytes())
        if key == self._laid_out_for:     # nothing moved: the labels stay where they are
            return
        self._laid_out_for = key
        self.layouts += 1
        p = self.anchors
        clip = np.column_stack([p, np.ones(len(p))]) @ proj.T
        wc = clip[:, 3]
        safe = np.where(np.abs(wc) > 1e-12, wc, 1e-12)
        ndc = clip[:, :3] / safe[:, None]
        ox, oy = ren.GetOrigin()
        xy = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * w + ox, (ndc[:, 1] + 1.0) * 0.5 * h + oy])
        if cam.GetParallelProjection():
            to_cam = np.broadcast_to(np.asarray(cam.GetDirectionOfProjection()) * -1.0, p.shape)
        else:
            to_cam = np.asarray(cam.GetPosition()) - p
        facing = np.einsum("ij,ij->i", self.normals, to_cam) > 0.0
        inside = (wc > 0) & (np.abs(ndc[:, 0]) < 1.0) & (np.abs(ndc[:, 1]) < 1.0) & \
                 (np.abs(ndc[:, 2]) <= 1.0)
        centre = xy + np.array([0.0, self._sizes[:, 1].mean() * 0.5 + 2.0])  # just above
        self.shown = place_labels(centre, ndc[:, 2], facing & inside, self._sizes)
        x0 = np.floor(centre[:, 0] - self._sizes[:, 0] / 2.0)
        y0 = np.floor(centre[:, 1] - self._sizes[:, 1] / 2.0)
        x1, y1 = x0 + self._sizes[:, 0], y0 + self._sizes[:, 1]
        q = np.stack([np.column_stack([x0, y0]), np.column_stack([x1, y0]),
                      np.column_stack([x1, y1]), np.column_stack([x0, y1])], axis=1)
        q[~self.shown] = -1e4  # off screen
        self._quad_points[:, :2] = q.reshape(-1, 2)
        self.quads.GetPoints().Modified()
        self.quads.Modified()
