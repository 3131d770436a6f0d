"""Undoable clean-up edits of a take's tracks, as Qt-free command objects
(:class:`app.model.common.commands.Command`; the Track tab pushes them through its undo stack).

The edited object is a *holder*: anything with attributes ``tracks`` (a
:class:`app.capture.track.Tracks`) and ``source`` (its frame source, None for imported markers)
and a ``refresh()`` method that shows the new state (the Track tab).
"""

from __future__ import annotations

import numpy as np

from app.capture.track import Tracks
from app.model.common.commands import Command


class EditTracks(Command):
    """Replace the holder's tracks' positions and flags -- one undo step."""

    def __init__(self, holder, new: tuple[np.ndarray, np.ndarray], text: str):
        self.holder = holder
        self.text = text
        self.new = (np.array(new[0], copy=True), np.array(new[1], copy=True))
        self.old = (holder.tracks.positions.copy(), holder.tracks.flags.copy())

    def _apply(self, pf) -> None:
        self.holder.tracks.positions = pf[0].copy()
        self.holder.tracks.flags = pf[1].copy()
        self.holder.refresh()

    def do(self) -> None:
        self._apply(self.new)

    def undo(self) -> None:
        self._apply(self.old)


class ReplaceTake(Command):
    """Put other tracks (and their source) in the holder, e.g. markers imported from C3D/CSV;
    undo brings the previous take back."""

    def __init__(self, holder, tracks: Tracks, source, text: str):
        self.holder = holder
        self.text = text
        self.new = (tracks, source)
        self.old = (holder.tracks, holder.source)

    def _apply(self, ts) -> None:
        self.holder.tracks, self.holder.source = ts
        self.holder.refresh()

    def do(self) -> None:
        self._apply(self.new)

    def undo(self) -> None:
        self._apply(self.old)
