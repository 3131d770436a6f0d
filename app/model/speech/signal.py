"""Speech signals as numbers: the Audio value, resampling, level checks, pause detection.

Samples are float32 in [-1, 1], shape ``(n,)``; rates in Hz. The aligner wants 16 kHz mono
16-bit PCM (:func:`to_pcm16`). Reading and writing sound files is :mod:`app.io.audio`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import gcd
from pathlib import Path

import numpy as np

ALIGN_RATE = 16000
FRAME = 0.01  # s, the analysis hop of pause detection (the aligner's frame rate too)


@dataclass
class Audio:
    """``samples``: (n,) float32 mono in [-1, 1]; ``rate``: Hz; ``path``: where it came from;
    ``warnings``: problems worth telling the user that did not stop the reading (clipping)."""

    samples: np.ndarray
    rate: int
    path: Path | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return len(self.samples) / float(self.rate)


def resample(samples: np.ndarray, rate: int, target: int) -> np.ndarray:
    """Polyphase resampling of (n,) samples from ``rate`` to ``target`` Hz."""
    if rate == target:
        return np.asarray(samples, dtype=np.float32)
    from scipy.signal import resample_poly

    g = gcd(int(rate), int(target))
    out = resample_poly(np.asarray(samples, dtype=np.float64), target // g, rate // g)
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def level_problems(samples: np.ndarray, rate: int) -> tuple[str | None, list[str]]:
    """(fatal problem or None, warnings) of a mono signal: silence, clipping, DC, too short."""
    x = np.asarray(samples, dtype=np.float64)
    if x.size < int(0.1 * rate):
        return f"audio is too short ({x.size / rate:.3f} s); speech needs at least 0.1 s", []
    peak = float(np.max(np.abs(x)))
    rms = float(np.sqrt(np.mean((x - x.mean()) ** 2)))
    if peak >= 1e-3 and rms < 10 ** (-90 / 20):
        return (f"audio holds no sound (a constant level of {20 * np.log10(peak):.0f} dBFS): "
                f"check the recording and the input channel"), []
    if peak < 1e-3 or rms < 10 ** (-60 / 20):
        return (f"audio is silent (peak {20 * np.log10(peak + 1e-12):.0f} dBFS, rms "
                f"{20 * np.log10(rms + 1e-12):.0f} dBFS): record louder or pick the right channel",
                [])
    warnings = []
    clipped = float(np.mean(np.abs(x) >= 0.999 * max(peak, 1e-9))) if peak >= 0.99 else 0.0
    if clipped > 0.001:
        warnings.append(f"audio is clipped ({100 * clipped:.2f}% of samples at full scale); "
                        f"alignment may be less accurate: record at a lower gain")
    if rms < 10 ** (-45 / 20):
        warnings.append(f"audio is very quiet (rms {20 * np.log10(rms):.0f} dBFS)")
    return None, warnings


def to_pcm16(samples: np.ndarray) -> np.ndarray:
    """float [-1, 1] (n,) -> int16 (n,)."""
    return np.round(np.clip(samples, -1.0, 1.0) * 32767.0).astype(np.int16)


def frame_energy_db(samples: np.ndarray, rate: int, hop: float = FRAME) -> np.ndarray:
    """Short-time energy in dBFS, one value per ``hop`` seconds, smoothed over 50 ms: (m,)."""
    h = max(1, int(round(hop * rate)))
    m = len(samples) // h
    if m == 0:
        return np.zeros(0)
    db = np.empty(m)
    block = 10000  # frames per block: bounded memory for hour-long recordings
    for a in range(0, m, block):
        b = min(m, a + block)
        frames = np.asarray(samples[a * h: b * h], dtype=np.float64).reshape(b - a, h)
        frames = frames - frames.mean(axis=1, keepdims=True)
        db[a:b] = 10 * np.log10(np.mean(frames ** 2, axis=1) + 1e-12)
    k = 5
    pad = np.pad(db, (k // 2, k // 2), mode="edge")
    return np.convolve(pad, np.ones(k) / k, mode="valid")


def find_pauses(samples: np.ndarray, rate: int, *, min_pause: float = 0.25,
                rel_threshold: float = 0.3) -> list[tuple[float, float]]:
    """Energy-based voice-activity detection: the pauses (start, end) in seconds.

    A frame is quiet when its energy is below ``floor + rel_threshold * (loud - floor)`` (floor and
    loud are the 5th and 95th percentiles of the frame energies, so the threshold adapts to the
    recording's noise). Runs of quiet frames of at least ``min_pause`` s are pauses; quiet runs
    touching the start or end of the signal are pauses whatever their length.
    """
    db = frame_energy_db(samples, rate)
    if db.size == 0:
        return []
    floor, loud = np.percentile(db, 5), np.percentile(db, 95)
    quiet = db < floor + rel_threshold * (loud - floor)
    out = []
    n = len(db)
    i = 0
    while i < n:
        if not quiet[i]:
            i += 1
            continue
        j = i
        while j < n and quiet[j]:
            j += 1
        if (j - i) * FRAME >= min_pause or i == 0 or j == n:
            out.append((i * FRAME, min(j * FRAME, len(samples) / rate)))
        i = j
    return out
