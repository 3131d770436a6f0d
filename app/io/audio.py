"""Speech audio: read WAV/FLAC, mix to mono, resample to 16 kHz, check level, find pauses.

Samples are float32 in [-1, 1], shape ``(n,)``; rates in Hz. The aligner wants 16 kHz mono
16-bit PCM (:func:`to_pcm16`).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from math import gcd
from pathlib import Path

import numpy as np

from app.errors import InputFileError

ALIGN_RATE = 16000
#: Sample rates a speech file may declare (Hz); below 4 kHz there is no intelligible speech.
MIN_RATE, MAX_RATE = 4000, 768000
#: The longest audio read (s) and the most samples (all channels) decoded at once.
MAX_DURATION_S = 6 * 3600.0
MAX_SAMPLES = 500_000_000
MAX_CHANNELS = 64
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


def read_audio(path: str | Path, *, rate: int | None = ALIGN_RATE, check: bool = True) -> Audio:
    """Read a sound file (WAV, FLAC, OGG: whatever libsndfile reads) as mono float32.

    ``rate``: resample to this rate (None keeps the file's). ``check``: raise on silent or too
    short audio (clipping becomes a warning). Raises :class:`InputFileError`.
    """
    import soundfile as sf

    from app.guarded import open_regular

    path = Path(path)
    if path.is_dir():
        raise InputFileError(path, "this is a folder, not an audio file: give the sound file")
    with open_regular(path, "an audio file", missing="no such audio file") as fh:
        head = fh.read(16)
    if not head:
        raise InputFileError(path, "the file is empty (0 bytes): expected audio (WAV, FLAC, OGG)")
    try:
        info = sf.info(str(path))
    except Exception:  # unreadable: sf.read below says why
        info = None
    if info is not None:
        if not MIN_RATE <= info.samplerate <= MAX_RATE:
            raise InputFileError(path, f"the file declares a sample rate of {info.samplerate} Hz; "
                                       f"speech audio has {MIN_RATE} to {MAX_RATE} Hz: a damaged "
                                       f"header, or convert the file")
        if not 1 <= info.channels <= MAX_CHANNELS:
            raise InputFileError(path, f"the file declares {info.channels} channels (at most "
                                       f"{MAX_CHANNELS})")
        if info.frames / info.samplerate > MAX_DURATION_S \
                or info.frames * info.channels > MAX_SAMPLES:
            raise InputFileError(path, f"too long: {info.frames / info.samplerate / 3600:.1f} h "
                                       f"of {info.channels}-channel audio (at most "
                                       f"{MAX_DURATION_S / 3600:.0f} h, {MAX_SAMPLES} samples); "
                                       f"split it")
    try:
        data, file_rate = sf.read(str(path), dtype="float32", always_2d=True)
    except Exception as err:  # libsndfile's messages are specific enough ("unknown format")
        from app.io.phoneme_files import _MAGIC

        kind = next((name for magic, name in _MAGIC if head.startswith(magic)
                     and "audio" not in name), None)
        if kind:
            raise InputFileError(path, f"this is {kind}, not audio: pick the right file") from err
        reason = str(err).replace(f"Error opening {str(path)!r}: ", "").strip() or \
            type(err).__name__
        raise InputFileError(path, f"cannot read audio ({reason}): give a WAV, FLAC or OGG "
                                   f"file, or convert it, e.g. with sox") from err
    if data.size == 0:
        raise InputFileError(path, "audio file holds no samples (empty or truncated)")
    if not MIN_RATE <= file_rate <= MAX_RATE:
        raise InputFileError(path, f"sample rate {file_rate} Hz: speech audio has {MIN_RATE} to "
                                   f"{MAX_RATE} Hz")
    if not np.all(np.isfinite(data)):
        raise InputFileError(path, "audio holds NaN or infinite samples (a damaged floating-point "
                                   "file)")
    mono = data.mean(axis=1) if data.shape[1] > 1 else data[:, 0]
    warnings = []
    if data.shape[1] > 1:
        warnings.append(f"{data.shape[1]} channels mixed to mono")
    if rate is not None and file_rate != rate:
        mono = resample(mono, file_rate, rate)
        file_rate = rate
    audio = Audio(np.ascontiguousarray(mono, dtype=np.float32), int(file_rate), path, warnings)
    if check:
        fatal, more = level_problems(audio.samples, audio.rate)
        if fatal:
            raise InputFileError(path, fatal)
        audio.warnings.extend(more)
    return audio


def write_wav(path: str | Path, samples: np.ndarray, rate: int) -> Path:
    """Write 16-bit PCM WAV atomically (temporary file in the same folder, then replace)."""
    import soundfile as sf

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.wav", dir=path.parent)
    os.close(fd)
    try:
        sf.write(tmp, np.asarray(samples, dtype=np.float32), int(rate), subtype="PCM_16",
                 format="WAV")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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
