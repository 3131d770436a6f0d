"""MP4 preview of a clip: frames rendered off screen (:mod:`app.render.clip_video`) piped into
the ffmpeg that ships with ``imageio-ffmpeg`` (H.264, yuv420p, ``+faststart``), the clip's
audio (or ``audio=``) muxed in as AAC.

The video's time 0 is the audio's time 0. Video frame ``j`` (at ``j / fps``) shows the clip
frame nearest in time, so a clip that starts late holds its first pose, and when the audio
outlasts the frames the last pose is held until the sound ends. ffmpeg writes a temporary file
beside the target that replaces it only when the encoder finished cleanly; an error or a cancel
removes it.

This module does not import the renderer at import time (``app.io`` stays free of VTK); the
frames come from :class:`app.render.clip_video.ClipRenderer`, or from any ``frames`` callable
``j -> (h, w, 3) uint8`` given to :func:`encode_mp4`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.export._common import ExportError, audio_duration, os_error, prepare_output
from app.io.atomic import default_mode, fsync_dir
from app.model.common.progress import ProgressFn, report


def video_frame_map(clip, audio_seconds: float | None) -> np.ndarray:
    """(J,) clip frame index shown at each video frame ``j / fps``, covering the clip and the
    audio."""
    end = float(clip.times[-1]) + 1.0 / clip.fps
    if audio_seconds is not None:
        end = max(end, float(audio_seconds))
    n = max(1, int(np.ceil(end * clip.fps - 1e-6)))
    t = np.arange(n) / clip.fps
    idx = np.searchsorted(clip.times, t)
    idx = np.clip(idx, 0, clip.n_frames - 1)
    prev = np.clip(idx - 1, 0, clip.n_frames - 1)
    nearer = np.abs(clip.times[prev] - t) <= np.abs(clip.times[idx] - t)
    return np.where(nearer, prev, idx)


def encode_mp4(frames: Callable[[int], np.ndarray], n_frames: int, fps: float,
               size: tuple[int, int], path: str | Path, *, audio: str | Path | None = None,
               crf: int = 20, preset: str = "veryfast",
               progress: ProgressFn | None = None) -> Path:
    """Encode ``n_frames`` images ``frames(j)`` ((h, w, 3) uint8, ``size`` = (w, h), both even)
    at ``fps`` into the MP4 ``path`` atomically, with ``audio`` muxed in (AAC)."""
    import imageio_ffmpeg

    path = Path(path)
    w, h = int(size[0]), int(size[1])
    if w % 2 or h % 2:
        raise ValueError(f"video size must be even, got {w}x{h}")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=".mp4", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    writer = None
    try:
        writer = imageio_ffmpeg.write_frames(
            str(tmp), (w, h), fps=float(fps), codec="libx264", quality=None,
            macro_block_size=2, pix_fmt_out="yuv420p", ffmpeg_log_level="error",
            output_params=["-crf", str(int(crf)), "-preset", preset, "-movflags", "+faststart",
                           "-y"],
            audio_path=str(audio) if audio is not None else None,
            audio_codec="aac" if audio is not None else None)
        writer.send(None)  # start ffmpeg
        for j in range(n_frames):
            img = frames(j)
            if img.shape != (h, w, 3):
                raise ValueError(f"frame {j} has shape {img.shape}, expected {(h, w, 3)}")
            writer.send(np.ascontiguousarray(img, dtype=np.uint8))
            report(progress, 0.02 + 0.96 * (j + 1) / n_frames, f"frame {j + 1}/{n_frames}")
        writer.close()      # waits for ffmpeg; raises if it failed
        writer = None
        if tmp.stat().st_size == 0:
            raise ExportError(path, "the video encoder wrote nothing")
        os.chmod(tmp, default_mode())   # mkstemp made it private; a video is an ordinary file
        with open(tmp, "rb") as f:      # on disk before it takes the name (see app.io.atomic)
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except OSError as err:
        raise os_error(path, err) from None
    except RuntimeError as err:  # ffmpeg failed (message from imageio-ffmpeg)
        raise ExportError(path, f"video encoding failed: {str(err).strip()[:300]}") from None
    finally:
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.close()
        with contextlib.suppress(OSError):
            tmp.unlink()
    report(progress, 1.0, "MP4 written")
    return path


def export_mp4(clip, path: str | Path, *, size: tuple[int, int] = (640, 640),
               view: str = "front", crf: int = 20, audio: str | Path | None = None,
               captions: bool = True, progress: ProgressFn | None = None) -> Path:
    """Render ``clip`` off screen and write it as an MP4 at ``path`` (see the module
    docstring). ``size`` (w, h) px; ``view`` front / three_quarter / side ...; ``crf`` H.264
    quality (lower is better, 18-28 usual); ``audio`` overrides ``clip.audio``; ``captions``
    show time, word and viseme."""
    from app.render.head import VIEWS

    path = prepare_output(path)
    if view not in VIEWS:
        raise ExportError(path, f"unknown view {view!r}; choose from {', '.join(sorted(VIEWS))}")
    try:
        w, h = int(size[0]) // 2 * 2, int(size[1]) // 2 * 2
    except (TypeError, ValueError, IndexError):
        raise ExportError(path, f"video size must be two numbers (width, height), got {size!r}")\
            from None
    if not (16 <= w <= 7680 and 16 <= h <= 4320):
        raise ExportError(path, f"video size {w}x{h} is out of range (16x16 to 7680x4320)")
    if not 0 <= int(crf) <= 51:
        raise ExportError(path, f"crf must be 0 (lossless) to 51, got {crf}")
    sound = Path(audio) if audio is not None else clip.audio
    if sound is not None and not Path(sound).is_file():
        raise ExportError(sound, "audio file not found; the video needs it for its sound")
    seconds = audio_duration(sound)
    mapping = video_frame_map(clip, seconds)
    from app.render.clip_video import ClipRenderer

    report(progress, 0.0, "starting the renderer")
    with ClipRenderer(clip, size=(w, h), view=view, captions=captions) as renderer:
        def frame(j: int) -> np.ndarray:
            return renderer.render(int(mapping[j]), t=j / clip.fps)

        return encode_mp4(frame, len(mapping), clip.fps, (w, h), path, audio=sound, crf=crf,
                          progress=progress)
