"""Sound for the Animate tab: the performance's audio played with the playhead, and short
snippets while scrubbing (``sounddevice`` over PortAudio: ALSA, which reaches PulseAudio or
PipeWire where one runs).

Without a sound device (no PortAudio library, no output device, a device that cannot be
opened, or ``VISEME_STUDIO_NO_SOUND=1``) nothing plays and :attr:`SoundOut.reason` says why;
the playhead runs on the wall clock as before, so playback never waits for sound.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np

#: seconds of sound a scrub step plays
SCRUB_SECONDS = 0.08
#: seconds of sound buffered ahead of the device (played that much later: made up for)
LATENCY = 0.15
#: seconds the sound may drift from the playhead before it is put back there
DRIFT = 0.06


class SoundOut:
    """One output stream at a time: :meth:`play` from a time, :meth:`scrub` a snippet,
    :meth:`stop`. ``available`` False (with ``reason``) when there is no device."""

    def __init__(self):
        self._sd = None
        self._stream = None
        self._lock = threading.Lock()
        self._data = np.zeros(0, np.float32)
        self._pos = 0
        self._rate = 16000
        self._i0 = 0                     # the data's first sample in the whole sound
        self._asked: float | None = None  # wall time the sound was asked for (not started yet)
        self._follow_clock = True
        self.frames_written = 0          # samples handed to the device (tests, diagnostics)
        self.available, self.reason = self._probe()

    def _probe(self) -> tuple[bool, str]:
        if os.environ.get("VISEME_STUDIO_NO_SOUND"):
            return False, "sound is off (VISEME_STUDIO_NO_SOUND is set)"
        try:
            import sounddevice as sd
        except (ImportError, OSError) as err:        # OSError: no PortAudio library
            return False, f"no sound library ({err}); install libportaudio2"
        try:
            sd.query_devices(kind="output")
        except Exception as err:  # noqa: BLE001 - PortAudio raises its own error types
            return False, f"no sound output device ({err})"
        self._sd = sd
        return True, ""

    def _callback(self, out, frames, when, _status) -> None:
        with self._lock:
            if self._follow_clock and self._asked is not None:
                # the device starts late (opening it takes a while), plays what it gets after
                # its latency and may skip (a busy machine): the samples given now are those
                # of where the playhead (on the wall clock) will be when they are heard, so
                # sound and picture stay together; a skip drops sound rather than lag
                ahead = max(0.0, float(when.outputBufferDacTime - when.currentTime))
                due = int((time.perf_counter() - self._asked + ahead) * self._rate)
                if abs(self._pos - due) > DRIFT * self._rate:
                    self._pos = due
            chunk = self._data[self._pos:self._pos + frames]
            self._pos += len(chunk)
            self.frames_written += len(chunk)
        out[:len(chunk), 0] = chunk
        out[len(chunk):, 0] = 0.0
        if len(chunk) < frames:
            raise self._sd.CallbackStop

    def _start(self, samples: np.ndarray, rate: int, start: float, length: float | None) -> bool:
        if not self.available:
            return False
        self.stop()
        data = np.asarray(samples, dtype=np.float32).reshape(-1)
        i0 = int(max(0.0, start) * rate)
        i1 = len(data) if length is None else min(len(data), i0 + int(length * rate))
        if i0 >= i1:
            return False
        with self._lock:
            self._data, self._pos, self._rate, self._i0 = data[i0:i1], 0, int(rate), i0
            self._asked, self._follow_clock = time.perf_counter(), length is None
        try:
            # a 25 ms block and 150 ms of buffer: PortAudio's lowest latency starves on a busy
            # machine (a few per cent of real time reached the device at load 13)
            self._stream = self._sd.OutputStream(samplerate=int(rate), channels=1,
                                                 dtype="float32", callback=self._callback,
                                                 blocksize=max(64, int(rate) // 40),
                                                 latency=LATENCY)
            self._stream.start()
        except Exception as err:  # noqa: BLE001 - a device that cannot be opened: no sound
            self._stream = None
            self.available, self.reason = False, f"the sound device cannot be opened ({err})"
            return False
        return True

    def play(self, samples: np.ndarray, rate: int, start: float) -> bool:
        """Play ``samples`` (mono, ``rate`` Hz) from ``start`` s to the end; False without
        sound."""
        return self._start(samples, rate, start, None)

    def scrub(self, samples: np.ndarray, rate: int, at: float) -> bool:
        """A short snippet at ``at`` s (the sound under the playhead while scrubbing)."""
        return self._start(samples, rate, at, SCRUB_SECONDS)

    @property
    def position(self) -> float:
        """Seconds into the sound of the next sample the device gets."""
        with self._lock:
            return (self._i0 + self._pos) / self._rate

    @property
    def playing(self) -> bool:
        return self._stream is not None and self._stream.active

    def stop(self) -> None:
        s, self._stream = self._stream, None
        if s is not None:
            try:
                s.abort()
                s.close()
            except Exception:  # noqa: BLE001, S110 - a device gone meanwhile: nothing to stop
                pass
