"""Atomic file writes: a crash at any moment leaves either the old file or the new one.

Every writer in ``app.io`` (project document, exporters, marker files) should go through these
helpers instead of ``open(path, "w")``. The recipe is the usual one for POSIX file systems:

1. write the new content to a temporary file in the *same folder* as the target
   (``.<name>.tmp-<random>``; same folder means same file system, so step 3 is a rename);
2. flush and ``fsync`` the temporary file, so its bytes are on disk before it gets the real name;
3. ``os.replace`` it over the target (atomic: readers see the old or the new file, never a mix);
4. ``fsync`` the folder, so the rename itself survives a power cut.

If anything raises before step 3 (including :class:`app.errors.Cancelled` from a progress
callback), the temporary file is removed and the target is untouched. A hard kill can leave a
temporary file behind; :func:`remove_stale_temps` cleans those up and :func:`is_temp_name`
recognises them.
"""

from __future__ import annotations

import contextlib
import os
import re
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_TEMP_RE = re.compile(r"^\..+\.tmp-[A-Za-z0-9_]+$")
_umask_lock = threading.Lock()
_umask_cache: list[int] = []


def default_mode(folder: bool = False) -> int:
    """Permission bits a plain ``open()`` (or ``mkdir``) would give: 0o666 (0o777) minus umask.

    The umask is read once per process (reading it means setting it, so it is cached).
    """
    with _umask_lock:
        if not _umask_cache:
            old = os.umask(0o022)
            os.umask(old)
            _umask_cache.append(old)
        return (0o777 if folder else 0o666) & ~_umask_cache[0]


def check_target(path: str | Path) -> None:
    """Refuse to replace anything but a regular file (or nothing): an output path naming a
    folder, a device (``/dev/full``), a FIFO or a socket gets a :class:`UserError`, and so does
    one inside a folder that is missing or is a file."""
    from app.errors import UserError

    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            what = "is a file" if parent.exists() else "does not exist"
            raise UserError(f"{path}: cannot write here: {parent} {what}") from None
        return
    except OSError as err:
        raise UserError(f"{path}: cannot write here ({err.strerror or err})") from None
    if not stat.S_ISREG(st.st_mode):
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file (a device, " \
                                                          "pipe or socket)"
        raise UserError(f"{path}: is {what}; give the name of a file to write")


def is_temp_name(name: str) -> bool:
    """True for the names of temporary files made by this module (``.<name>.tmp-<random>``)."""
    return bool(_TEMP_RE.match(name))


def fsync_dir(folder: str | Path) -> None:
    """Flush a folder's entries (renames, new files) to disk; a no-op where unsupported."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(folder, flags)
    except OSError:  # pragma: no cover - e.g. Windows cannot open folders
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on folders
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", *, encoding: str | None = None,
                fsync: bool = True) -> Iterator[IO]:
    """Open a temporary file that replaces ``path`` atomically when the ``with`` block ends.

    ``mode`` is ``"wb"`` or ``"w"`` (text, ``encoding`` defaults to UTF-8). On an exception the
    temporary file is deleted and ``path`` keeps its old content. Only a regular file (or
    nothing) is ever replaced (:func:`check_target`). The new file gets the old
    file's permission bits, or the umask default for a new file.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open: mode must be 'wb' or 'w', not {mode!r}")
    path = Path(path)
    check_target(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=folder)
    except OSError as err:
        from app.errors import UserError

        raise UserError(f"{path}: cannot write in {folder} ({err.strerror or err})") from err
    tmp = Path(tmp_name)
    try:
        try:
            target_mode = stat.S_IMODE(path.stat().st_mode)
        except FileNotFoundError:
            target_mode = default_mode()
        os.fchmod(fd, target_mode)
        if mode == "w":
            f = open(fd, "w", encoding=encoding or "utf-8", newline="")  # noqa: SIM115
        else:
            f = open(fd, "wb")  # noqa: SIM115
        with f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        fsync_dir(folder)


def atomic_write_bytes(path: str | Path, data: bytes, *, fsync: bool = True) -> None:
    """Replace ``path`` with ``data`` atomically (see the module docstring)."""
    with atomic_open(path, "wb", fsync=fsync) as f:
        f.write(data)


def atomic_write_text(path: str | Path, text: str, *, encoding: str = "utf-8",
                      fsync: bool = True) -> None:
    """Replace ``path`` with ``text`` atomically (no newline translation)."""
    with atomic_open(path, "w", encoding=encoding, fsync=fsync) as f:
        f.write(text)


def remove_stale_temps(folder: str | Path) -> list[Path]:
    """Delete temporary files left in ``folder`` by an interrupted atomic write.

    Only names matching :func:`is_temp_name` are touched. Returns the removed paths. Do not call
    this while another process may be writing into the same folder.
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        if is_temp_name(p.name) and p.is_file():
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed
