"""The Animate tab's playback: the face of the frame the clock says, drawn when it is due.

A single-shot timer fires when the next frame starts (:meth:`Playback.seconds_to_next_frame
<app.model.animation.playback.Playback.seconds_to_next_frame>`); the frame is drawn there and then
-- its arrays from a per-clip cache (:class:`app.render.clip_frames.ClipFrames`), one render --
so that it reaches the screen in the same window update as the timeline's playhead and the time
label. A frame is skipped (for the latest one) only when drawing took longer than a frame;
``frames_shown`` against ``playback.frames_due`` counts the skipped ones.
"""

from __future__ import annotations

import math
import time


class PlaybackDriver:
    """Mixed into :class:`app.views.animate_tab.AnimateTab` (uses its ``clip``, ``playback``,
    ``window``, ``time_label``, ``timeline``, ``_timer``, ``_redraw`` and the sound mixin)."""

    frames_shown = 0                  # frames drawn since the last play
    _frames = None                    # the shown clip's frames, cached for playback
    _shown_frame = -1

    def _show_frame(self, frame: int) -> None:
        """The face of ``frame`` in the viewer (now; edits ask for it through ``_redraw``, so
        that a burst of them draws once)."""
        self._redraw.stop()
        if self.clip is None or frame == self._shown_frame or not self.window.owns_view(self):
            return
        t0 = time.perf_counter()
        frame = min(frame, self.clip.n_frames - 1)
        viewer = self.window.viewer
        if viewer.template is not self.clip.character:
            viewer.set_template(self.clip.character)
        frames = self._clip_frames()
        playing = self.playback.playing
        # while playing, the frames come from a cache filled a block at a time; an edit's
        # single frame is posed on its own (no block computed for a frame seen once)
        viewer.set_frame(frames.frame(frame, ahead=playing))
        self._shown_frame = frame
        # drawn now, before Qt updates the window, so that the frame, the timeline's playhead
        # and the inspector reach the screen in one window update (a render left to the event
        # loop would come after Qt has shown the rest: two updates)
        if viewer.flush() and playing:
            self.frames_shown += 1
        self.frame_times_ms.append(1000 * (time.perf_counter() - t0))

    def _clip_frames(self):
        """The shown clip's frames for the viewer (cached per clip)."""
        from app.render.clip_frames import ClipFrames

        if self._frames is None or self._frames.clip is not self.clip:
            self._frames = ClipFrames(self.clip)
        return self._frames

    def _tick(self) -> None:
        """The clock's turn: draw the frame that is due, then wait for the next one."""
        self.playback.tick()
        if self.playback.playing:
            wait = self.playback.seconds_to_next_frame()
            self._timer.start(max(1, math.ceil(1000.0 * wait)))

    def enter_view(self) -> None:
        """This tab became current: the performance's face at the playhead comes back."""
        self._shown_frame = -1
        self._show_frame(self.playback.frame)

    def leave_view(self) -> None:
        """Another tab takes the view: playback stops (it would draw nowhere)."""
        self.playback.pause()
        self._shown_frame = -1

    def _on_time_change(self, t: float, frame: int) -> None:
        n = self.playback.n_frames
        self.time_label.setText(f"{t:6.3f} s · frame {frame + 1} / {n}")
        self._show_frame(frame)
        self._follow_with_sound(t)

    def _on_play_state(self, playing: bool) -> None:
        self.play_button.setText("Pause" if playing else "Play")
        if playing:
            self.frames_shown = 0
            self._shown_frame = -1          # the first frame is drawn (and counted) again
            self._timer.start(0)
            self._start_sound(self.playback.time)
        else:
            self._timer.stop()
            if self.sound is not None:
                self.sound.stop()

