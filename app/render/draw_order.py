"""Front-to-back drawing order of a mesh's faces for the current camera.

With software OpenGL every fragment that is shaded and then covered is wasted work. A closed head
drawn in its stored face order shades much of the back of the head before the face covers it;
drawn nearest faces first, the depth test rejects the hidden fragments before they are shaded
(the picture is the same: the depth test decides what is seen either way; the screenshots of
the front, three-quarter and side views matched pixel for pixel). Profiled on the built-in head
at 800 x 700 px (software OpenGL, load 10-12): the skin's render took 12 % less CPU from the
front and 17 % less from the three-quarter view, the same from the side.

:class:`FrontToBack` re-sorts the faces of one ``pv.PolyData`` (by their rest centroids along the
viewing direction) before a render whose camera looks from a direction more than
:data:`RESORT_DEG` away from the one sorted for, so a steady camera costs nothing.
"""

from __future__ import annotations

import numpy as np
import pyvista as pv

#: degrees the viewing direction may turn before the faces are sorted again
RESORT_DEG = 20.0


class FrontToBack:
    """Keep ``mesh``'s faces ((m, 4) quads ``faces``, a triangle repeating its last index) sorted
    nearest first for ``renderer``'s camera; ``rest`` (n, 3) the positions the centroids come
    from. Call :meth:`detach` before dropping the mesh."""

    def __init__(self, renderer, mesh: pv.PolyData, faces: np.ndarray, rest: np.ndarray):
        self.renderer = renderer
        self.mesh = mesh
        self._faces = np.asarray(faces, dtype=np.int64)
        self._centroids = np.asarray(rest, dtype=np.float64)[self._faces].mean(axis=1)
        self._tri = self._faces[:, 2] == self._faces[:, 3]
        self._sorted_for: np.ndarray | None = None
        self.sorts = 0                    # (tests) how often the faces were re-sorted
        self._observer = renderer.AddObserver("StartEvent", self._before_render)

    def detach(self) -> None:
        if self._observer is not None:
            self.renderer.RemoveObserver(self._observer)
            self._observer = None

    def _before_render(self, *_args) -> None:
        cam = self.renderer.GetActiveCamera()
        d = np.asarray(cam.GetPosition(), dtype=np.float64) - np.asarray(cam.GetFocalPoint())
        norm = np.linalg.norm(d)
        if norm < 1e-12:
            return
        d /= norm
        if self._sorted_for is not None and \
                float(d @ self._sorted_for) > np.cos(np.deg2rad(RESORT_DEG)):
            return
        self.sort(d)

    def sort(self, direction: np.ndarray) -> None:
        """Order the faces nearest first as seen from ``direction`` (focal point -> camera)."""
        order = np.argsort(-(self._centroids @ direction), kind="stable")
        f, tri = self._faces[order], self._tri[order]
        sizes = np.where(tri, 3, 4)
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        keep = np.ones(f.shape, dtype=bool)
        keep[tri, 3] = False
        self.mesh.SetPolys(pv.CellArray.from_arrays(offsets, f[keep]))
        self.mesh.Modified()
        self._sorted_for = np.asarray(direction, dtype=np.float64)
        self.sorts += 1
