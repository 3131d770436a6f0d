"""The frames of a baked clip as the viewer draws them during playback, computed ahead.

``ClipFrames(clip).frame(i, ahead=True)`` gives ``{"skin": (n, 3), <jaw part>: (k, 3), ...}`` mm
like :meth:`app.model.animation.clip.AnimationClip.frame`, but the skins come from a cache filled
one block of :data:`BLOCK` frames at a time (one float32 matrix product for the whole block
instead of one per frame), and the parts that never move (on the skull) are only in the first
frame asked for: a viewer keeps a part it is not given where it is. ``ahead=False`` poses the one
frame alone (an edit's frame, seen once: no block is computed for it). The cache keeps at most
:data:`MAX_BYTES` of skins (the blocks used longest ago go first).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from app.model.head.template import apply_transform
from app.model.studio.actions import posed_tongue

#: frames per computed block of skins (one second at 25 frames/s)
BLOCK = 25
#: most bytes of cached skins per clip
MAX_BYTES = 128 * 2 ** 20


class ClipFrames:
    """Frames of ``clip`` (an :class:`~app.model.animation.clip.AnimationClip`) for the viewer."""

    def __init__(self, clip, block: int = BLOCK, max_bytes: int = MAX_BYTES):
        self.clip = clip
        self.block = int(block)
        n = clip.character.n_vertices
        self._max_blocks = max(1, int(max_bytes // (self.block * n * 3 * 4)))
        self._blocks: OrderedDict[int, np.ndarray] = OrderedDict()
        parts = clip.character.parts
        self._moving = [name for name, p in parts.items() if p.follows == "jaw"]
        self._still = [name for name, p in parts.items() if p.follows != "jaw"]
        self._first = True
        self.blocks_computed = 0          # (tests) how many blocks were posed

    def skin(self, i: int, ahead: bool = True) -> np.ndarray:
        """(n, 3) skin of frame ``i`` (float32 from the block cache when ``ahead``)."""
        if not ahead:
            return self.clip.skin(i)
        b = i // self.block
        skins = self._blocks.get(b)
        if skins is None:
            start = b * self.block
            skins = self.clip.skins(start, min(start + self.block, self.clip.n_frames),
                                    dtype=np.float32)
            self._blocks[b] = skins
            self.blocks_computed += 1
            while len(self._blocks) > self._max_blocks:
                self._blocks.popitem(last=False)
        else:
            self._blocks.move_to_end(b)
        return skins[i - b * self.block]

    def frame(self, i: int, ahead: bool = True) -> dict[str, np.ndarray]:
        """The arrays of frame ``i`` (see the module docstring)."""
        i = int(i)
        if not 0 <= i < self.clip.n_frames:
            raise IndexError(f"frame {i} of a clip with {self.clip.n_frames} frames")
        out = {"skin": self.skin(i, ahead)}
        parts = self.clip.character.parts
        m = self.clip.part_transform(i)
        for name in self._moving:
            v = parts[name].vertices
            if name == "tongue":
                v = posed_tongue(v, float(self.clip.tongue[i, 0]), float(self.clip.tongue[i, 1]))
            out[name] = apply_transform(m, v)
        if self._first:
            for name in self._still:
                out[name] = parts[name].vertices
            self._first = False
        return out
