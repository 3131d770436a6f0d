"""Lazy frame sources for the tracker: recording folders and video files.

A frame source gives grey frames one at a time (``gray(i)``), optional registered depth
(``depth_mm(i)``) and the camera intrinsics when known. Nothing is read until asked for, so an
hour-long take never sits in memory; a video file is decoded sequentially with a small cache
(seeking only when the caller jumps backwards or far ahead).
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from app.capture.camera import CameraIntrinsics
from app.capture.recording import GroundTruth, Recording, open_recording
from app.errors import InputFileError, UserError

VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv"}


class FrameSource:
    """Common interface. ``n_frames``, ``fps``, ``size`` (w, h), ``camera`` (or None)."""

    n_frames: int = 0
    fps: float = 25.0
    camera: CameraIntrinsics | None = None
    has_depth: bool = False
    path: Path

    def __len__(self) -> int:
        return self.n_frames

    @property
    def size(self) -> tuple[int, int]:
        raise NotImplementedError

    def gray(self, i: int) -> np.ndarray:
        """(h, w) uint8 luminance of frame i."""
        raise NotImplementedError

    def color(self, i: int) -> np.ndarray:
        """(h, w, 3) uint8 RGB frame i."""
        raise NotImplementedError

    def depth_mm(self, i: int) -> np.ndarray:
        """(h, w) float32 z-depth in mm, NaN where unmeasured."""
        raise InputFileError(self.path, "this source has no depth frames")

    @property
    def groundtruth(self) -> GroundTruth | None:
        return None


class RecordingSource(FrameSource):
    """A recording folder (docs/recording-format.md), read frame by frame."""

    def __init__(self, rec: Recording):
        self.rec = rec
        self.path = rec.path
        self.n_frames = rec.n_frames
        self.fps = rec.fps
        self.camera = rec.camera
        self.has_depth = rec.has_depth

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width, self.camera.height

    def gray(self, i: int) -> np.ndarray:
        return self.rec.gray(i)

    def color(self, i: int) -> np.ndarray:
        return self.rec.color(i)

    def depth_mm(self, i: int) -> np.ndarray:
        return self.rec.depth_mm(i)

    @property
    def groundtruth(self) -> GroundTruth | None:
        return self.rec.groundtruth


class VideoSource(FrameSource):
    """A video file decoded by OpenCV; frames are read on demand (small LRU cache)."""

    def __init__(self, path: str | Path, camera: CameraIntrinsics | None = None,
                 cache: int = 8):
        from app.guarded import check_regular

        self.path = Path(path)
        check_regular(self.path, "a video file", missing="no such video file")  # never a FIFO
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise InputFileError(self.path, "OpenCV cannot open this video (unknown codec or "
                                 "damaged file)")
        n = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS)) or 25.0
        self._w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self._h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self._next = 0
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_n = max(1, int(cache))
        if n <= 0:          # some containers do not state a count: decode once to count
            n = 0
            while self._cap.grab():
                n += 1
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        if n <= 0:
            raise InputFileError(self.path, "the video has no frames")
        self.n_frames = n
        if camera is not None and (camera.width, camera.height) != (self._w, self._h):
            raise InputFileError(self.path, f"video is {self._w}x{self._h} but the camera "
                                 f"intrinsics say {camera.width}x{camera.height}")
        self.camera = camera

    @property
    def size(self) -> tuple[int, int]:
        return self._w, self._h

    def _bgr(self, i: int) -> np.ndarray:
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} out of range 0..{self.n_frames - 1}")
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        if i != self._next:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, i)
        ok, img = self._cap.read()
        if not ok or img is None:
            raise InputFileError(self.path, f"frame {i}: cannot be decoded")
        self._next = i + 1
        self._cache[i] = img
        while len(self._cache) > self._cache_n:
            self._cache.popitem(last=False)
        return img

    def gray(self, i: int) -> np.ndarray:
        return cv2.cvtColor(self._bgr(i), cv2.COLOR_BGR2GRAY)

    def color(self, i: int) -> np.ndarray:
        return cv2.cvtColor(self._bgr(i), cv2.COLOR_BGR2RGB)


def open_source(path: str | Path, camera: CameraIntrinsics | None = None) -> FrameSource:
    """A recording folder or a video file -> a lazy frame source."""
    p = Path(path)
    if p.is_dir():
        return RecordingSource(open_recording(p))
    if p.suffix.lower() in VIDEO_SUFFIXES or p.is_file():
        return VideoSource(p, camera)
    raise UserError(f"{p}: no such recording folder or video file")
