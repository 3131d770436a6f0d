"""A baked performance on one character: what the exporters write and the viewer plays.

The skin of frame ``i`` is ``neutral + sum_k weights[i, k] * target_deltas[k]`` (linear morph
targets: the 16 Viseme Space modes, emotion shapes, ...); the jaw motion of the skin is inside
the targets, while the parts that follow the jaw (lower teeth, lower gums, tongue) move rigidly
by ``jaw_angle`` through the character's :class:`~app.model.head.template.JawModel`, and the tongue
bends by its two cues. Units: millimetres, seconds, radians; axes as the template.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.model.head.template import Template, apply_transform
from app.model.studio.actions import posed_tongue


@dataclass(eq=False)
class AnimationClip:
    """``character`` the template of the speaking face (its ``vertices`` are the neutral skin,
    its parts sit on that face); ``times`` (T,) s, increasing, the first frame at ``times[0]``;
    ``fps`` the frame rate; ``target_names`` (m,) and ``target_deltas`` (m, n, 3) mm morph
    targets on the skin; ``weights`` (T, m); ``jaw_angle`` (T,) rad; ``tongue`` (T, 2) the
    tip and back raise in [0, 1]; ``audio`` an audio file whose time 0 is clip time 0, or None.
    """

    character: Template
    times: np.ndarray
    fps: float
    target_names: tuple[str, ...]
    target_deltas: np.ndarray
    weights: np.ndarray
    jaw_angle: np.ndarray
    tongue: np.ndarray
    audio: Path | None = None
    name: str = "performance"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        self.target_names = tuple(str(n) for n in self.target_names)
        self.target_deltas = np.asarray(self.target_deltas, dtype=np.float32)
        self.weights = np.asarray(self.weights, dtype=np.float64)
        self.jaw_angle = np.asarray(self.jaw_angle, dtype=np.float64).reshape(-1)
        self.tongue = np.asarray(self.tongue, dtype=np.float64)
        self.fps = float(self.fps)
        n = self.character.n_vertices
        t = self.times.size
        m = len(self.target_names)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"frame rate must be positive, got {self.fps}")
        if t < 1 or not np.all(np.isfinite(self.times)) or np.any(np.diff(self.times) <= 0):
            raise ValueError("times must be finite and strictly increasing, with one frame or more")
        if self.target_deltas.shape != (m, n, 3):
            raise ValueError(f"target_deltas must have shape {(m, n, 3)}, "
                             f"got {self.target_deltas.shape}")
        for name, arr, shape in (("weights", self.weights, (t, m)),
                                 ("jaw_angle", self.jaw_angle, (t,)),
                                 ("tongue", self.tongue, (t, 2))):
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} contains NaN or infinite values")
        if not np.all(np.isfinite(self.target_deltas)):
            raise ValueError("target_deltas contains NaN or infinite values")

    @property
    def n_frames(self) -> int:
        return int(self.times.size)

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the end of the last one."""
        return float(self.times[-1] - self.times[0] + 1.0 / self.fps)

    def skin(self, i: int) -> np.ndarray:
        """(n, 3) skin of frame ``i``."""
        w = self.weights[i].astype(np.float32)
        return self.character.vertices + np.tensordot(w, self.target_deltas, axes=1)

    def skins(self, start: int = 0, stop: int | None = None, dtype=np.float64) -> np.ndarray:
        """(k, n, 3) skins of frames ``start:stop`` (vectorised); ``dtype=np.float32`` skips the
        double-precision copy (4x faster for long clips; what GPUs and glTF take)."""
        w = self.weights[start:stop].astype(np.float32)
        n = self.character.n_vertices
        d = self.target_deltas.reshape(len(self.target_names), n * 3)
        if np.dtype(dtype) == np.float32:
            out = (w @ d).reshape(-1, n, 3)
            out += self.character.vertices.astype(np.float32)[None]
            return out
        return self.character.vertices[None] + (w @ d).reshape(-1, n, 3)

    def part_transform(self, i: int) -> np.ndarray:
        """(4, 4) rigid transform of the parts that follow the jaw at frame ``i``."""
        return self.character.jaw.transform(float(self.jaw_angle[i]))

    def frame(self, i: int) -> dict[str, np.ndarray]:
        """``{"skin": (n, 3), <part>: (k, 3), ...}`` of frame ``i``: jaw parts moved, the
        tongue bent by its cues before the jaw carries it."""
        out = {"skin": self.skin(i)}
        m = self.part_transform(i)
        for name, part in self.character.parts.items():
            v = part.vertices
            if name == "tongue":
                v = posed_tongue(v, float(self.tongue[i, 0]), float(self.tongue[i, 1]))
            out[name] = apply_transform(m, v) if part.follows == "jaw" else v.copy()
        return out

    def feature_point_tracks(self) -> dict[str, np.ndarray]:
        """FP name -> (T, 3) mm trajectory on the skin."""
        idx = np.array(list(self.character.feature_points.values()), dtype=np.int64)
        w = self.weights.astype(np.float32)
        d = self.target_deltas[:, idx].reshape(len(self.target_names), idx.size * 3)
        tracks = self.character.vertices[idx][None] + (w @ d).reshape(-1, idx.size, 3)
        return {name: tracks[:, k] for k, name in enumerate(self.character.feature_points)}
