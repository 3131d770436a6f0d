"""The done-manifest of a batch, its failures file, the lock of its output folder, and hashes.

Nothing lost, nothing redone: every item that finishes gets one line in
``OUT/batch-done.jsonl``::

    {"id": "line0001", "status": "done", "input": "<sha256>", "outputs": {"line0001.glb":
     "<sha256>"}, "time": "2026-12-22T03:10:00Z", "seconds": 0.21, "worker": "host:pid"}

``status`` is ``done``, ``failed`` (a bad input: the item raised a :class:`app.errors.UserError`;
not run again while its input is unchanged) or ``error`` (anything else, e.g. a worker that kept
dying; run again on the next run). ``input`` is the hash of what the item is made of (its
command line, the content or the size and time of its input files, the shared inputs), so an
item is *current* when the last line for its id has the same input hash and every output it
names still exists with the recorded hash; anything else is redone. A line is appended with a
single ``write`` and flushed to disk before the next; a line cut short by a crash (the only
possible damage) is dropped when the file is read, and the file is rewritten compactly (one
line per item) at the start of each run.

``OUT/batch-failures.tsv`` lists the items that failed, one line each: id, kind (``bad input``
or ``error``) and the one-line message; it is written atomically at the end of each run (also
an interrupted one), and left alone when nothing changed.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from app.errors import UserError, one_line
from app.io.atomic import atomic_write_text, is_temp_name

DONE_FILE = "batch-done.jsonl"
FAILURES_FILE = "batch-failures.tsv"
LOCK_FILE = ".batch.lock"
_CHUNK = 1 << 20


# ------------------------------------------------------------------------------------ hashes
def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes; of a folder (an OBJ/PLY sequence): of its files' relative
    names and digests, in name order."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            h.update(p.relative_to(path).as_posix().encode() + b"\0")
            h.update(file_digest(p).encode())
        return h.hexdigest()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def file_signature(path: str | Path) -> list:
    """The size and modification time of a file, or of every file in a folder (a take of
    thousands of frames is not read to know whether it changed)."""
    path = Path(path)
    if path.is_dir():
        return [[p.relative_to(path).as_posix(), p.stat().st_size, p.stat().st_mtime_ns]
                for p in sorted(q for q in path.rglob("*") if q.is_file())]
    st = path.stat()
    return [path.name, st.st_size, st.st_mtime_ns]


def content_digest(*parts) -> str:
    """sha256 of nested str / number / None / bool / Path / list / tuple / dict / ndarray values
    (dicts in key order, arrays by dtype, shape and bytes): the same values give the same hash
    in every process."""
    h = hashlib.sha256()

    def feed(x) -> None:
        if isinstance(x, np.ndarray):
            a = np.ascontiguousarray(x)
            h.update(f"A{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes() if a.dtype != object else repr(a.tolist()).encode())
        elif isinstance(x, dict):
            h.update(b"D%d" % len(x))
            for k in sorted(x, key=str):
                feed(str(k))
                feed(x[k])
        elif isinstance(x, list | tuple):
            h.update(b"L%d" % len(x))
            for v in x:
                feed(v)
        elif x is None or isinstance(x, bool | int | float | str | Path | np.generic):
            s = repr(x.item() if isinstance(x, np.generic) else
                     (str(x) if isinstance(x, Path) else x)).encode()
            h.update(b"S%d:" % len(s) + s)
        else:
            raise TypeError(f"content_digest: cannot hash a {type(x).__name__}")

    for p in parts:
        feed(p)
    return h.hexdigest()


def now_utc() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


# ---------------------------------------------------------------------------- the output folder
@contextlib.contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold the output folder for this batch: a second batch into the same folder is refused
    (two clients appending to one done-manifest would redo each other's work)."""
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"{folder}: another batch is writing into this folder; wait for it "
                            "or choose another --out") from None
        yield
    finally:
        os.close(fd)


def remove_temps(folder: Path) -> list[Path]:
    """Delete the temporary files and folders that an interrupted atomic write left in
    ``folder`` (``.<name>.tmp-<random>``; a worker killed mid-write leaves one)."""
    removed = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        if is_temp_name(p.name):
            with contextlib.suppress(OSError):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed.append(p)
    return removed


# ------------------------------------------------------------------------------------ the ledger
class Ledger:
    """The done-manifest of the batch writing into ``folder`` (see the module docstring)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / DONE_FILE
        self.records: dict[str, dict] = {}
        self.dropped = 0                   # lines that did not parse (a torn last line)
        self.lines = 0
        if self.path.exists():
            for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
                self.lines += 1
                try:
                    rec = json.loads(line)
                except ValueError:
                    self.dropped += 1
                    continue
                if isinstance(rec, dict) and isinstance(rec.get("id"), str):
                    self.records[rec["id"]] = rec
        self._fd: int | None = None

    def compact(self) -> None:
        """Rewrite the file with one line per item (atomic), when it has more."""
        if self.lines == len(self.records) and not self.dropped:
            return
        text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in self.records.values())
        atomic_write_text(self.path, text)

    def state(self, item_id: str, input_hash: str) -> str | None:
        """``done`` when the item is current (same input, every output there with its hash),
        ``failed`` when it failed on this same input before, else None (to run)."""
        rec = self.records.get(item_id)
        if rec is None or rec.get("input") != input_hash:
            return None
        if rec.get("status") == "failed":
            return "failed"
        if rec.get("status") != "done":
            return None
        outputs = rec.get("outputs")
        if not isinstance(outputs, dict) or not outputs:
            return None
        for name, digest in outputs.items():
            p = self.folder / name
            try:
                if not p.exists() or file_digest(p) != digest:
                    return None
            except OSError:
                return None
        return "done"

    def append(self, record: dict) -> None:
        """Add one record: a single write of one whole line, then fsync."""
        record = {**record, "time": record.get("time") or now_utc()}
        line = (json.dumps(record, sort_keys=True) + "\n").encode()
        if self._fd is None:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.write(self._fd, line)
        os.fsync(self._fd)
        self.records[record["id"]] = record

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def failures(self) -> list[dict]:
        return [r for r in self.records.values() if r.get("status") in ("failed", "error")]


def write_failures(folder: Path, failures: list[dict]) -> Path:
    """``folder/batch-failures.tsv``: id, kind, message (atomic; removed when none failed)."""
    path = folder / FAILURES_FILE
    if not failures:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        return path
    kinds = {"failed": "bad input", "error": "error"}
    lines = ["id\tkind\tmessage\n"] + [
        f"{r['id']}\t{kinds.get(r.get('status'), 'error')}\t"
        f"{one_line(str(r.get('message', ''))).replace(chr(9), ' ')}\n"
        for r in sorted(failures, key=lambda r: r["id"])]
    text = "".join(lines)
    try:
        if path.read_text(encoding="utf-8") == text:
            return path                          # unchanged: a rerun touches nothing
    except (OSError, UnicodeDecodeError):
        pass
    atomic_write_text(path, text)
    return path
