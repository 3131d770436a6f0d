"""Off-screen rendering of an :class:`~app.model.animation.clip.AnimationClip`, frame by frame, in the
head style of :mod:`app.render.head` (same actors, lights and camera set-ups).

``ClipRenderer(clip, size=(640, 640), view="front")`` owns an off-screen plotter;
``render(i)`` returns frame ``i`` as an ``(h, w, 3) uint8`` image (row 0 at the top). The skin
of each frame comes from the clip (its jaw motion is inside the morph targets), the parts from
``clip.frame(i)`` (jaw parts moved rigidly, the tongue bent). An optional caption shows the
time and the word and viseme under way (from ``clip.meta``).
"""

from __future__ import annotations

import numpy as np
import pyvista as pv

from app.model.common.normals import vertex_normals
from app.model.head.template import quads_to_triangles
from app.render.head import VIEWS, HeadActor, set_view

BACKGROUND = (0.93, 0.94, 0.96)


def _label_at(items, t: float) -> str:
    for item in items or ():
        name, start, end = item[0], float(item[1]), float(item[2])
        if start <= t < end:
            return str(name)
    return ""


class ClipRenderer:
    """Renders frames of ``clip`` off screen; use as a context manager (or call ``close``).

    ``size`` (width, height) px of the images returned; ``view`` a name of
    :data:`app.render.head.VIEWS`; ``zoom`` camera zoom; ``captions`` draw time, word and
    viseme at the bottom; ``texture`` use the character's texture; ``supersample`` render at
    that many times the size and average down (anti-aliasing: with software OpenGL this costs
    far less than multisampling, whose cost grows with the samples while the render time
    hardly grows with the pixels).
    """

    def __init__(self, clip, *, size: tuple[int, int] = (640, 640), view: str = "front",
                 zoom: float = 1.45, captions: bool = True, texture: bool = True,
                 supersample: int = 1):
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; choose from {sorted(VIEWS)}")
        self.clip = clip
        self.size = (int(size[0]), int(size[1]))
        self.supersample = max(1, int(supersample))
        k = self.supersample
        self.plotter = pv.Plotter(off_screen=True, window_size=[self.size[0] * k,
                                                                self.size[1] * k])
        self.plotter.ren_win.SetMultiSamples(0)
        self.plotter.set_background(BACKGROUND)
        self.head = HeadActor(self.plotter, clip.character, show_texture=texture)
        # The head's actors compute smooth-shading normals in pyvista's Python pipeline on
        # every render; here the normals come from numpy per frame and feed the mappers
        # directly (about 20 % less time per frame, the same picture).
        t = clip.character
        self._meshes = [("skin", self.head.skin, self.head.skin_actor, t.triangles())]
        self._meshes += [(n, self.head.part_meshes[n], self.head.part_actors[n],
                          quads_to_triangles(t.parts[n].faces)) for n in self.head.part_meshes]
        for _, mesh, actor, tris in self._meshes:
            self._set_points(mesh, mesh.points, tris)
            actor.mapper.SetInputData(mesh)
        self.plotter.enable_lightkit()
        set_view(self.plotter, clip.character, view, zoom=zoom)
        self._caption = None
        if captions:
            self._caption = self.plotter.add_text(" ", position=(12 * k, 10 * k),
                                                  font_size=11 * k,
                                                  color=(0.15, 0.15, 0.2), name="caption")

    def __enter__(self) -> ClipRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.plotter is not None:
            self.plotter.close()
            self.plotter = None

    @staticmethod
    def _set_points(mesh, points: np.ndarray, tris: np.ndarray) -> None:
        mesh.points = np.asarray(points, dtype=np.float64)
        if len(tris):
            mesh.point_data["Normals"] = vertex_normals(mesh.points, tris)
            mesh.point_data.active_normals_name = "Normals"

    def pose(self, i: int) -> None:
        """Move the skin and parts to frame ``i``."""
        frame = self.clip.frame(int(i))
        for name, mesh, _, tris in self._meshes:
            self._set_points(mesh, frame[name], tris)

    def caption(self, t: float) -> str:
        meta = self.clip.meta
        text = f"{t:6.2f} s"
        word = _label_at(meta.get("words"), t)
        vis = _label_at(meta.get("visemes"), t)
        if word:
            text += f"   {word}"
        if vis:
            text += f"   [{vis}]"
        return text

    def render(self, i: int, t: float | None = None) -> np.ndarray:
        """(h, w, 3) uint8 image of frame ``i``; ``t`` the time shown in the caption (default:
        the frame's time)."""
        self.pose(i)
        if self._caption is not None:
            self._caption.SetInput(self.caption(float(self.clip.times[i] if t is None else t)))
        self.plotter.render()
        img = np.asarray(self.plotter.screenshot(return_img=True))[..., :3]
        k = self.supersample
        if k > 1:
            h, w = self.size[1], self.size[0]
            img = img[: h * k, : w * k].reshape(h, k, w, k, 3).mean(axis=(1, 3))
            img = np.round(img).astype(np.uint8)
        return np.ascontiguousarray(img)
