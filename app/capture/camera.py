"""Camera model of a (simulated or real) RGB-D recording: pinhole intrinsics plus OpenCV lens distortion.

Conventions (the same as OpenCV, so real calibrations can be pasted in):

- Camera frame: x to the right of the image, y down, z forward into the scene, millimetres.
- Pixel coordinates (u, v): u = column, v = row, the centre of pixel (0, 0) is at (0.0, 0.0),
  so an image of width w spans u in [-0.5, w - 0.5].
- Distortion: the 5 OpenCV coefficients (k1, k2, p1, p2, k3) of the Brown-Conrady model, applied to
  normalised coordinates x = X/Z, y = Y/Z before the intrinsic matrix.
- Depth frames are registered to the colour frames (same pixel grid, same intrinsics) and store
  z (not the ray length) in units of ``depth_unit_mm`` millimetres; 0 means "no measurement".

The studio frame ("world") of the simulated capture is the head frame of the template (x: the
person's left, y up, z forward); ``world_to_camera`` maps it to the camera frame. A camera in front
of the face looks along -z of the head frame, so its rotation is diag(1, -1, -1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError

_DIST_LEN = 5
#: The largest image side (pixels) a camera description may declare.
MAX_IMAGE_SIDE = 100_000


@dataclass(frozen=True, eq=False)
class CameraIntrinsics:
    """Intrinsics of the colour camera (and of the registered depth camera).

    ``distortion`` holds (k1, k2, p1, p2, k3); all zero for an ideal pinhole.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    depth_unit_mm: float = 1.0
    world_to_camera: np.ndarray = field(default_factory=lambda: np.eye(4))

    # ------------------------------------------------------------------ construction
    @staticmethod
    def looking_at_face(target: np.ndarray, distance_mm: float = 650.0, *, width: int = 640,
                        height: int = 480, focal_px: float = 1150.0,
                        distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
                        ) -> CameraIntrinsics:
        """A camera on the +z axis of the head frame, ``distance_mm`` in front of ``target`` (3,),
        looking back at it (along -z), with the principal point at the image centre."""
        target = np.asarray(target, dtype=np.float64).reshape(3)
        rot = np.diag([1.0, -1.0, -1.0])
        eye = target + np.array([0.0, 0.0, float(distance_mm)])
        w2c = np.eye(4)
        w2c[:3, :3] = rot
        w2c[:3, 3] = -rot @ eye
        return CameraIntrinsics(width=int(width), height=int(height), fx=float(focal_px),
                                fy=float(focal_px), cx=(width - 1) / 2.0, cy=(height - 1) / 2.0,
                                distortion=tuple(float(d) for d in distortion), world_to_camera=w2c)

    # ------------------------------------------------------------------ basics
    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """(5,) OpenCV distortion coefficients."""
        d = np.zeros(_DIST_LEN)
        d[: len(self.distortion)] = self.distortion[:_DIST_LEN]
        return d

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0.0))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    def pinhole(self) -> CameraIntrinsics:
        """The same camera without lens distortion."""
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy,
                                (0.0,) * _DIST_LEN, self.depth_unit_mm, self.world_to_camera)

    # ------------------------------------------------------------------ geometry
    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(..., 3) world (head-frame) points -> (..., 3) camera-frame points, mm."""
        p = np.asarray(points_world, dtype=np.float64)
        m = np.asarray(self.world_to_camera, dtype=np.float64)
        return p @ m[:3, :3].T + m[:3, 3]

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) ideal normalised coordinates -> (..., 2) distorted normalised coordinates."""
        k1, k2, p1, p2, k3 = self.dist_coeffs
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points (z > 0) -> (..., 2) pixel coordinates (u, v), with distortion.

        Points at or behind the camera give NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[..., :2] / z[..., None]
        xy = np.where((z > 1e-9)[..., None], xy, np.nan)
        if self.has_distortion:
            xy = self.distort_normalized(xy)
        u = self.fx * xy[..., 0] + self.cx
        v = self.fy * xy[..., 1] + self.cy
        return np.stack([u, v], axis=-1)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """(n, 2) distorted pixel coordinates -> (n, 2) ideal normalised coordinates (x/z, y/z)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return np.stack([(px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy], 1)
        import cv2

        out = cv2.undistortPoints(px.reshape(-1, 1, 2), self.matrix, self.dist_coeffs, None,
                                  None, None, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                               50, 1e-12))
        return out.reshape(-1, 2)

    def unproject(self, pixels: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
        """(n, 2) pixels and (n,) z-depths in mm -> (n, 3) camera-frame points (inverse of project)."""
        xy = self.undistort_pixels(pixels)
        z = np.asarray(depth_mm, dtype=np.float64).reshape(-1)
        return np.column_stack([xy * z[:, None], z])

    def undistortion_source_map(self) -> tuple[np.ndarray, np.ndarray]:
        """For every pixel of the distorted image, where it lies in the ideal pinhole image.

        Returns ``(map_u, map_v)``, each (height, width) float32, for ``cv2.remap`` of a pinhole
        rendering into the distorted camera image.
        """
        vv, uu = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        xy = self.undistort_pixels(np.column_stack([uu.ravel(), vv.ravel()]))
        mu = (self.fx * xy[:, 0] + self.cx).reshape(self.height, self.width).astype(np.float32)
        mv = (self.fy * xy[:, 1] + self.cy).reshape(self.height, self.width).astype(np.float32)
        return mu, mv

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        return {
            "width": self.width, "height": self.height,
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": [float(d) for d in self.dist_coeffs],
            "depth_unit_mm": self.depth_unit_mm,
            "world_to_camera": np.asarray(self.world_to_camera, dtype=float).round(9).tolist(),
        }

    @staticmethod
    def from_dict(d: dict, path: str | Path = "camera.json") -> CameraIntrinsics:
        """Parse and validate the camera part of ``camera.json``; errors name the field.

        Bounds (anything outside is a broken file, not a camera): width and height whole
        numbers of pixels in [1, 100000]; fx, fy in (0, 1e6] px; the principal point within one
        image size of the image; distortion coefficients within +-1e4; the depth unit in
        [1e-4, 100] mm; ``world_to_camera`` a rigid transform with a translation within 1e6 mm.
        """
        from app.guarded import integer, number, numbers

        if not isinstance(d, dict):
            raise InputFileError(path, "expected a JSON object")
        width = integer(d, "width", path, lo=1, hi=MAX_IMAGE_SIDE)
        height = integer(d, "height", path, lo=1, hi=MAX_IMAGE_SIDE)
        fx = number(d, "fx", path, lo=0.0, hi=1e6, lo_open=True, unit="px")
        fy = number(d, "fy", path, lo=0.0, hi=1e6, lo_open=True, unit="px")
        cx = number(d, "cx", path, lo=-width, hi=2.0 * width, unit="px")
        cy = number(d, "cy", path, lo=-height, hi=2.0 * height, unit="px")
        dist = d.get("distortion", [0.0] * _DIST_LEN)
        if not isinstance(dist, list) or not 4 <= len(dist) <= _DIST_LEN:
            raise InputFileError(path, "expected a list of 4 or 5 numbers (k1, k2, p1, p2[, k3])",
                                 field="distortion")
        dist = numbers(dist, path, "distortion", lo=-1e4, hi=1e4)
        depth_unit = number(d, "depth_unit_mm", path, lo=1e-4, hi=100.0, default=1.0, unit="mm")
        w2c = d.get("world_to_camera", None)
        if w2c is None:
            m = np.eye(4)
        else:
            rows = w2c if isinstance(w2c, list) and len(w2c) == 4 else None
            if rows is None or not all(isinstance(r, list) for r in rows):
                raise InputFileError(path, "expected a 4x4 matrix of numbers",
                                     field="world_to_camera")
            m = np.array([numbers(r, path, "world_to_camera", lo=-1e6, hi=1e6, length=4)
                          for r in rows])
            r = m[:3, :3]
            if np.abs(r @ r.T - np.eye(3)).max() > 1e-4 or np.linalg.det(r) < 0:
                raise InputFileError(path, "its 3x3 block is not a rotation", field="world_to_camera")
            if np.abs(m[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9:
                raise InputFileError(path, "its last row must be 0 0 0 1", field="world_to_camera")
        return CameraIntrinsics(
            width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy,
            distortion=tuple(dist) + (0.0,) * (_DIST_LEN - len(dist)),
            depth_unit_mm=depth_unit, world_to_camera=m,
        )
