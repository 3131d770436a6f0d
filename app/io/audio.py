"""Speech audio files: read WAV/FLAC (mixed to mono, resampled to 16 kHz, level checked), write WAV.

The signal itself (:class:`Audio`, resampling, level checks, pauses) is
:mod:`app.model.speech.signal`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.speech.signal import ALIGN_RATE, Audio, level_problems, resample

#: Sample rates a speech file may declare (Hz); below 4 kHz there is no intelligible speech.
MIN_RATE, MAX_RATE = 4000, 768000
#: The longest audio read (s) and the most samples (all channels) decoded at once.
MAX_DURATION_S = 6 * 3600.0
MAX_SAMPLES = 500_000_000
MAX_CHANNELS = 64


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


