"""The playback model of a performance: one current time that every view follows (Qt-free).

Like MNE's 3D viewer, :meth:`Playback.set_time` is the only path that moves the playhead: the
timeline's ruler, the frame-step keys, the wall clock of playback and scripts all call it, and
it publishes the change to the subscribers (``on_time(t, frame)``). Views never set the time on
each other.

Playback runs on a wall clock (there may be no audio device, as under CI): :meth:`play`
remembers the clock reading and the media time at that instant, and every :meth:`tick` with a
new clock reading sets the time to ``anchor + elapsed``. The time therefore never drifts, however
late the ticks come; a slow frame is dropped (the next tick jumps to the latest frame) instead
of slowing the performance down. :attr:`frames_due` counts the frames the clock passed since
:meth:`play` (a view counts those it drew: the two give the dropped ones), and
:meth:`seconds_to_next_frame` tells a timer when to tick next. Units: seconds; frames count from
0 at ``start``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

TimeListener = Callable[[float, int], None]
StateListener = Callable[[bool], None]


class Playback:
    """Current time, play/pause, loop range and frame rate of one performance.

    ``start`` and ``end`` (s) bound the performance; ``fps`` its frame rate; ``n_frames`` its
    frame count (frame ``i`` is at ``start + i / fps``). ``clock`` returns seconds (default
    :func:`time.perf_counter`; tests pass a fake one).
    """

    def __init__(self, start: float = 0.0, end: float = 0.0, fps: float = 25.0, *,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self._clock = clock
        self._time_listeners: list[TimeListener] = []
        self._state_listeners: list[StateListener] = []
        self.playing = False
        self.loop: tuple[float, float] | None = None
        self._anchor_clock = 0.0
        self._anchor_time = 0.0
        #: frames the clock passed since the last play() (the first one included)
        self.frames_due = 0
        self.time = float(start)
        self.set_range(start, end, fps)

    # ------------------------------------------------------------------------- subscriptions
    def subscribe(self, on_time: TimeListener | None = None,
                  on_state: StateListener | None = None) -> None:
        """``on_time(t, frame)`` after every time change; ``on_state(playing)`` on play/pause."""
        if on_time is not None:
            self._time_listeners.append(on_time)
        if on_state is not None:
            self._state_listeners.append(on_state)

    def unsubscribe(self, fn) -> None:
        for lst in (self._time_listeners, self._state_listeners):
            while fn in lst:
                lst.remove(fn)

    # ------------------------------------------------------------------------------- range
    def set_range(self, start: float, end: float, fps: float) -> None:
        """A new performance length or rate (keeps the time, clamped; drops a loop outside)."""
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"frame rate must be positive, got {fps}")
        self.start, self.end, self.fps = float(start), max(float(end), float(start)), float(fps)
        self.n_frames = int(math.floor((self.end - self.start) * self.fps + 1e-9)) + 1
        if self.loop is not None and not (self.start <= self.loop[0] < self.loop[1] <= self.end):
            self.loop = None
        self.set_time(self.time)

    @property
    def last_time(self) -> float:
        """Time of the last frame (s)."""
        return self.start + (self.n_frames - 1) / self.fps

    def frame_of(self, t: float) -> int:
        """The frame shown at time ``t`` (the last one that started at or before ``t``)."""
        i = int(math.floor((float(t) - self.start) * self.fps + 1e-6))
        return min(max(i, 0), self.n_frames - 1)

    def time_of(self, frame: int) -> float:
        return self.start + min(max(int(frame), 0), self.n_frames - 1) / self.fps

    @property
    def frame(self) -> int:
        return self.frame_of(self.time)

    # -------------------------------------------------------------------------------- time
    def set_time(self, t: float) -> None:
        """Move the playhead to ``t`` s (clamped to the performance) and tell every view.
        While playing, the wall clock continues from the new time."""
        t = min(max(float(t), self.start), self.last_time + (0.999 / self.fps))
        if not math.isfinite(t):
            raise ValueError("time must be finite")
        self.time = t
        if self.playing:
            self._anchor_clock, self._anchor_time = self._clock(), t
        frame = self.frame_of(t)
        for fn in list(self._time_listeners):
            fn(t, frame)

    def step(self, frames: int) -> None:
        """Move by whole frames (the arrow keys), landing on a frame's start."""
        self.set_time(self.time_of(self.frame + int(frames)))

    def set_loop(self, start: float | None, end: float | None = None) -> None:
        """Loop playback over ``[start, end)`` s (None: no loop; plays to the end and stops)."""
        if start is None:
            self.loop = None
            return
        a, b = sorted((float(start), float(end)))
        a, b = max(a, self.start), min(b, self.end)
        if b - a < 1.0 / self.fps:
            raise ValueError(f"a loop range must be at least one frame long ({a:.3f}-{b:.3f} s)")
        self.loop = (a, b)

    # ------------------------------------------------------------------------- play / pause
    def play(self) -> None:
        if self.playing:
            return
        lo, hi = self.loop if self.loop else (self.start, self.last_time)
        if self.time >= hi - 1e-9 or self.time < lo:
            self.time = lo                    # play from the start of the range again
        self.playing = True
        self.frames_due = 1
        self._anchor_clock, self._anchor_time = self._clock(), self.time
        for fn in list(self._state_listeners):
            fn(True)
        self.set_time(self.time)

    def pause(self) -> None:
        if not self.playing:
            return
        self.playing = False
        for fn in list(self._state_listeners):
            fn(False)

    def toggle(self) -> None:
        self.pause() if self.playing else self.play()

    def tick(self) -> bool:
        """Advance on the wall clock (call often, e.g. from a timer). Returns True when the shown
        frame changed. Reaching the end stops; with a loop range it wraps around."""
        if not self.playing:
            return False
        before = self.frame
        t = self._anchor_time + (self._clock() - self._anchor_clock)
        ended = False
        if self.loop is not None:
            lo, hi = self.loop
            if t >= hi:
                t = lo + (t - lo) % (hi - lo)
                self._anchor_clock, self._anchor_time = self._clock(), t
            self.time = t
        elif t >= self.last_time:
            self.time = self.last_time
            ended = True
        else:
            self.time = t
        frame = self.frame
        if frame > before:
            self.frames_due += frame - before
        elif frame < before:                  # wrapped around the loop range
            lo, hi = self.loop if self.loop is not None else (self.start, self.last_time)
            self.frames_due += self.frame_of(hi - 1e-9) - before + frame - self.frame_of(lo) + 1
        if frame != before or ended:
            # the last frame is still shown while playing; playback stops after it
            for fn in list(self._time_listeners):
                fn(self.time, frame)
        if ended:
            self.playing = False
            for fn in list(self._state_listeners):
                fn(False)
        return frame != before

    def seconds_to_next_frame(self) -> float:
        """While playing: seconds of clock until the next frame starts (0 when it is due)."""
        if not self.playing:
            return 0.0
        t = self._anchor_time + (self._clock() - self._anchor_clock)
        k = math.floor((t - self.start) * self.fps + 1e-6) + 1
        return max(0.0, self.start + k / self.fps - t)
