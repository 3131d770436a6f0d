"""Speech from files to a phoneme track: a sound file and its transcript aligned, a sound file
alone recognised, or text spoken.

The alignment itself (pocketsphinx) and speaking (espeak-ng) are :mod:`app.model.speech.align`;
this module reads the sound and transcript files and names them in errors.
"""

from __future__ import annotations

from pathlib import Path

from app.errors import InputFileError
from app.io.audio import read_audio
from app.io.phoneme_files import _MAGIC
from app.model.common.progress import ProgressFn
from app.model.speech.align import AlignResult, align, synthesize
from app.model.speech.recognise import RecognitionResult, recognise
from app.model.speech.signal import Audio


def align_files(wav: str | Path, transcript: str | Path, *, progress: ProgressFn | None = None,
                strict: bool = True) -> AlignResult:
    """Read a sound file and a transcript file (UTF-8 text) and align them (``strict``: see
    :func:`align`)."""
    audio = read_audio(wav)
    from app.guarded import read_regular_bytes

    tpath = Path(transcript)
    raw = read_regular_bytes(tpath, "a transcript (UTF-8 text)", max_bytes=16 * 1024 * 1024,
                             missing="no such transcript file")
    kind = next((name for magic, name in _MAGIC if raw.startswith(magic)), None)
    if kind:
        raise InputFileError(tpath, f"this is {kind}, not a transcript (UTF-8 text): pick the "
                                    f"right file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputFileError(tpath, f"transcript is not UTF-8 text ({err.reason} at byte "
                                    f"{err.start}): save it as UTF-8",
                             line=raw[:err.start].count(b"\n") + 1) from err
    return align(audio, text, transcript_path=tpath, progress=progress, strict=strict)


def text_to_track(text: str, wav_path: str | Path, *, voice: str = "en-us",
                  progress: ProgressFn | None = None) -> tuple[AlignResult, Audio]:
    """Text -> espeak-ng speech (kept at ``wav_path`` as the performance's audio) -> alignment."""
    synthesize(text, wav_path, voice=voice)
    audio = read_audio(wav_path)
    return align(audio, text, progress=progress, check_match=False), audio


def recognise_file(wav: str | Path, *, mode: str = "auto", progress: ProgressFn | None = None
                   ) -> RecognitionResult:
    """Read a sound file and find its phonemes without a transcript
    (:func:`app.model.speech.recognise.recognise`)."""
    return recognise(read_audio(wav), mode=mode, progress=progress)


def recognition_notes(res: RecognitionResult) -> list[str]:
    """The lines that tell the user what audio-only input did: the path taken and the words
    recognised (to correct and align again with ``--transcript``)."""
    notes = [res.describe()]
    if res.text:
        notes.append(f"recognised words (correct them into a text file and rerun with "
                     f"--transcript FILE for a better lip sync): {res.text}")
    notes.append(f"recognised {res.track.end:.1f} s of audio in {res.seconds:.1f} s (real-time "
                 f"factor {res.real_time_factor:.2f})")
    return notes + list(res.warnings)


def write_words(res: RecognitionResult, path: str | Path) -> Path:
    """The recognised words as a transcript file (UTF-8 text, one line) to correct."""
    from app.io.atomic import atomic_write_text

    path = Path(path)
    atomic_write_text(path, res.text + "\n")
    return path
