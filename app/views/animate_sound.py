"""The Animate tab's sound: the performance's audio with the playhead (:mod:`app.views.sound`).

Playing starts the sound at the playhead; a jump of the playhead while playing (a loop, a click
ahead) starts it again there; pausing stops it; scrubbing on the ruler while paused plays the
sound under the playhead. Without a device the tab says so once and plays on the clock.
"""

from __future__ import annotations


class SoundFollower:
    """Mixed into :class:`app.views.animate_tab.AnimateTab` (uses its ``doc``, ``playback``,
    ``timeline``, ``_audio`` and ``_say``)."""

    sound = None

    def _sound_samples(self):
        """(samples, rate) of the shown performance's sound, or None."""
        if self.doc is None or not self.doc.audio:
            return None
        samples, rate = self._audio(self.doc)
        return None if samples is None or len(samples) < 2 else (samples, rate)

    def _start_sound(self, t: float) -> None:
        """Sound from ``t`` with the playhead (the clock runs alone without a device)."""
        from app.views.sound import SoundOut

        audio = self._sound_samples()
        if audio is None:
            return
        if self.sound is None:
            self.sound = SoundOut()
            if not self.sound.available:
                self._say(f"Playing without sound: {self.sound.reason}")
        self.sound.play(*audio, t)

    def _follow_with_sound(self, t: float) -> None:
        """While playing, a jump of the playhead (loop, a click on the ruler) restarts the
        sound there; while paused, a scrub plays the sound under the playhead."""
        if self.sound is None or not self.sound.available:
            if not self.playback.playing and self._scrubbing():
                self._start_sound_snippet(t)
            return
        last, self._last_t = getattr(self, "_last_t", t), t
        if self.playback.playing:
            if t < last - 1e-6 or t > last + 0.25:        # looped back, or clicked ahead
                self._start_sound(t)
        elif self._scrubbing():
            self._start_sound_snippet(t)

    def _scrubbing(self) -> bool:
        drag = getattr(self.timeline, "_drag", None)
        return bool(drag) and drag[0] == "scrub"

    def _start_sound_snippet(self, t: float) -> None:
        from app.views.sound import SoundOut

        audio = self._sound_samples()
        if audio is None:
            return
        if self.sound is None:
            self.sound = SoundOut()
        self.sound.scrub(*audio, t)
