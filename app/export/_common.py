"""Shared pieces of the exporters: output-path checks, atomic folders, JSON-safe metadata.

Every exporter writes through :mod:`app.io.atomic` (one file) or :func:`atomic_folder` (a
sequence of files): on an error or a cancel nothing half-written is left at the target.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError

#: the file every folder export writes; a folder holding it may be replaced by a new export
MANIFEST = "sequence.json"


class ExportError(UserError):
    """An export that cannot be done: names the output file and the problem."""

    def __init__(self, path: str | Path, problem: str):
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def _os_problem(err: OSError) -> str:
    if err.errno in (errno.EACCES, errno.EPERM):
        return "cannot write here: permission denied"
    if err.errno == errno.EROFS:
        return "cannot write here: read-only file system"
    if err.errno == errno.ENOSPC:
        return "cannot write: the disk is full"
    if err.errno == errno.ENOTDIR:
        return "cannot write here: a part of the folder path is a file, not a folder"
    return f"cannot write: {err.strerror or err}"


def prepare_output(path: str | Path, *, folder: bool = False) -> Path:
    """Check that ``path`` can be written (creating missing parent folders) and return it.

    ``folder``: the export is a folder of files (OBJ/PLY sequence). Raises :class:`ExportError`
    for an existing folder where a file is expected, a file where a folder is expected, or a
    parent folder that cannot be created or written.
    """
    path = Path(path)
    if not folder and path.is_dir():
        raise ExportError(path, "is a folder; give a file name to write")
    if folder and path.exists() and not path.is_dir():
        raise ExportError(path, "exists and is a file; give a folder name for the sequence")
    parent = path.parent if str(path.parent) else Path(".")
    for above in (parent, *parent.parents):
        if above.exists():
            if not above.is_dir():
                raise ExportError(path, f"cannot write here: {above} is a file, not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(path, _os_problem(err)) from None
    if not parent.is_dir():
        raise ExportError(path, "cannot write here: a part of the folder path is a file")
    try:  # a real probe: os.access says yes to root even on a read-only mount
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ExportError(path, _os_problem(err)) from None
    return path


def os_error(path: str | Path, err: OSError) -> ExportError:
    """An :class:`ExportError` for an ``OSError`` met while writing ``path``."""
    return ExportError(path, _os_problem(err))


@contextlib.contextmanager
def atomic_folder(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``path`` that replaces ``path`` when the block ends.

    The block must write :data:`MANIFEST` into the folder. An existing ``path`` is replaced
    only if it is empty or an earlier export (it holds :data:`MANIFEST`); anything else is
    refused, so a user's folder is never deleted. On an exception the temporary folder goes
    and ``path`` is untouched.
    """
    path = Path(path)
    if path.is_dir() and any(path.iterdir()) and not (path / MANIFEST).is_file():
        raise ExportError(path, "folder exists and is not an earlier sequence export "
                                "(no sequence.json); choose another name or empty it")
    parent = path.parent if str(path.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=parent))
    old: Path | None = None
    try:
        yield tmp
        if not (tmp / MANIFEST).is_file():  # pragma: no cover - programming error
            raise RuntimeError("atomic_folder: the export wrote no manifest")
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=parent))
            os.rmdir(old)
            os.replace(path, old)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not path.exists():
            os.replace(old, path)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def jsonable(obj):
    """``obj`` with numpy scalars/arrays and tuples turned into plain JSON types."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return obj.name
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def clip_summary(clip) -> dict:
    """Metadata written beside or inside every export: fps, times, audio, timed labels."""
    out = {
        "name": clip.name,
        "character": clip.character.name,
        "fps": clip.fps,
        "n_frames": clip.n_frames,
        "start_s": float(clip.times[0]),
        "duration_s": clip.duration,
        "units": "mm",
        "axes": clip.character.axes,
        "audio": clip.audio.name if clip.audio else None,
    }
    for key in ("visemes", "words"):
        if key in clip.meta:
            out[key] = jsonable(list(clip.meta[key]))
    return out


def write_manifest(folder: Path, data: dict) -> None:
    (Path(folder) / MANIFEST).write_text(json.dumps(jsonable(data), indent=1) + "\n",
                                         encoding="utf-8")


def read_manifest(folder: str | Path) -> dict:
    """The :data:`MANIFEST` of an earlier export in ``folder``, checked (a regular JSON file of
    at most 16 MiB with a ``format`` string; ``fps`` and ``n_frames`` in range when present).
    Raises :class:`InputFileError` naming the file and the field."""
    from app import guarded as g

    path = Path(folder) / MANIFEST
    doc = g.read_json(path, "a sequence export's manifest (JSON)", max_bytes=16 << 20,
                      missing="no manifest: not a sequence export")
    if not isinstance(doc, dict):
        raise InputFileError(path, "expected a JSON object")
    out = dict(doc)
    out["format"] = g.string(doc, "format", path, max_len=40)
    if "fps" in doc:
        out["fps"] = g.number(doc, "fps", path, lo=0.0, hi=1000.0, lo_open=True)
    if "n_frames" in doc:
        out["n_frames"] = g.integer(doc, "n_frames", path, lo=0, hi=10 ** 8)
    return out


def audio_duration(path: str | Path | None) -> float | None:
    """Seconds of sound in ``path`` (None without audio); an unreadable file is an error."""
    if path is None:
        return None
    import soundfile as sf

    from app.guarded import check_regular

    check_regular(path, "an audio file")
    try:
        info = sf.info(str(path))
    except Exception as err:
        raise InputFileError(path, f"cannot read the clip's audio: {err}") from None
    return float(info.frames) / float(info.samplerate)
