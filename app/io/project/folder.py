"""Project folders on disk: reading and validating them, and writing them atomically.

Part of the project document (:mod:`app.io.project.document` is the public face; the layout is in
``docs/project-format.md``). Reading never writes anything and turns every problem into an
:class:`~app.errors.InputFileError` naming the file and the field. Writing
(:func:`write_folder`) is atomic for the whole folder and guarded:

* an advisory lock per project folder (``.name.vsproj.lock`` beside it, ``flock``): a second
  saver waits for the first (up to :data:`LOCK_TIMEOUT` s) and is then refused with a clear
  message, so two saves can never interleave;
* clean-up deletes only what this save superseded: the array files the previous
  ``project.json`` listed and the new one does not, and this save's own temporary files;
* nothing is written or deleted through a symlink: a project folder, its ``arrays/`` folder
  and ``project.json`` must be real folders and files inside it.
"""

from __future__ import annotations

import contextlib
import copy
import errno
import fcntl
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from app import __version__
from app.errors import InputFileError, UserError
from app.io.atomic import atomic_open, default_mode, fsync_dir, is_temp_name
from app.io.project import schema as _schema
from app.io.project.schema import (
    _ARRAY_FILE_RE,
    _SHA1_RE,
    ARRAY_KINDS,
    ARRAY_MEMBER,
    ARRAYS_DIR,
    AUTOSAVE_SUFFIX,
    FORMAT_ID,
    MANIFEST_NAME,
    MIGRATIONS,
    PROJECT_SUFFIX,
    _array_schema_problem,
    _check_key,
    _safe_stem,
    _value_schema_problem,
    array_digest,
    normalise_value,
)
from app.model.common.progress import ProgressFn, report

# Test hook: called with a step name ("array", "arrays", "manifest", "renamed", "cleaned") while
# saving, so the crash tests can kill the process at a known point. None in normal use.
_SAVE_HOOK: Callable[[str], None] | None = None


def _step(name: str) -> None:
    if _SAVE_HOOK is not None:
        _SAVE_HOOK(name)


def with_suffix(path: str | Path) -> Path:
    """``path`` with ``.vsproj`` appended unless it already ends so."""
    p = Path(path)
    return p if p.name.endswith(PROJECT_SUFFIX) else p.with_name(p.name + PROJECT_SUFFIX)


def autosave_path_for(path: str | Path) -> Path:
    """The sibling autosave folder of a project folder: ``name.vsproj.autosave``."""
    p = Path(path)
    return p.with_name(p.name + AUTOSAVE_SUFFIX)


def _project_folder(path: str | Path) -> Path:
    """The folder a user meant: the folder, its ``project.json``, or the name without .vsproj."""
    p = Path(path).expanduser()
    if p.name == MANIFEST_NAME and p.is_file():
        return p.parent
    if not p.exists() and with_suffix(p).is_dir():
        return with_suffix(p)
    return p


def _peek_doc(folder: Path) -> Any:
    """A folder's parsed project.json without validation (None when missing or unreadable);
    read with the limits of :func:`_read_manifest_json` (regular file, size, nesting)."""
    try:
        return _read_manifest_json(Path(folder) / MANIFEST_NAME)
    except InputFileError:
        return None


def _peek_saved_at(folder: Path) -> float | None:
    """``saved_at`` from a folder's project.json, None when missing or unreadable."""
    doc = _peek_doc(folder)
    if doc is None:
        return None
    t = doc.get("saved_at") if isinstance(doc, dict) else None
    if isinstance(t, int | float) and not isinstance(t, bool):
        return float(t)
    try:
        return (folder / MANIFEST_NAME).stat().st_mtime
    except OSError:  # pragma: no cover - removed between the two calls
        return None


def _remove_tree(folder: Path) -> None:
    """Delete a project-like folder (an autosave), its project.json first so a half-deleted
    one never loads; holds the folder's lock, so it never races a save into it. A symlink is
    not followed."""
    if not folder.exists() or folder.is_symlink():
        return
    with project_lock(folder):
        if not folder.is_dir():
            return
        with contextlib.suppress(FileNotFoundError):
            (folder / MANIFEST_NAME).unlink()
        fsync_dir(folder)
        shutil.rmtree(folder, ignore_errors=True)


# ----------------------------------------------------------------------------------- reading
#: The largest project.json read (bytes).
MAX_MANIFEST_BYTES = 512 * 1024 * 1024
#: The deepest nesting of lists and objects in project.json (values included).
MAX_MANIFEST_DEPTH = 100
#: The longest integer in project.json (digits); see :func:`app.io.project.schema.normalise_value`.
MAX_INT_DIGITS = _schema.MAX_INT_DIGITS


def _read_manifest_json(manifest: Path) -> Any:
    """Parse project.json: a regular file (not a FIFO, a device or a link to one) of at most
    MAX_MANIFEST_BYTES, UTF-8 JSON nested at most MAX_MANIFEST_DEPTH deep, numbers finite."""
    from app.guarded import parse_json, read_regular_bytes

    raw = read_regular_bytes(manifest, "a project file (project.json)",
                             max_bytes=MAX_MANIFEST_BYTES,
                             missing="missing: the folder is not a Viseme Studio project")
    if not raw.strip():
        raise InputFileError(manifest, "empty file (truncated save or damaged disk)")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(manifest, "not a text file: a foreign or damaged file, not a "
                                       "Viseme Studio project") from None
    try:
        return parse_json(raw, manifest, max_depth=MAX_MANIFEST_DEPTH,
                          max_int_digits=MAX_INT_DIGITS)
    except InputFileError as err:
        if err.line is None:
            raise
        raise InputFileError(manifest, f"not valid JSON ({err.problem.removeprefix('invalid JSON: ')}"
                                       f"); the file is truncated or damaged",
                             line=err.line) from None


def _read_manifest(folder: Path) -> dict:
    """Parse and check project.json up to (and including) migrations; no array access."""
    if not folder.exists():
        raise InputFileError(folder, "no such project folder")
    if not folder.is_dir():
        raise InputFileError(folder, "not a project: a project is a folder name.vsproj holding "
                                     "project.json, and this is a file")
    manifest = folder / MANIFEST_NAME
    doc = _read_manifest_json(manifest)
    if not isinstance(doc, dict):
        raise InputFileError(manifest, f"expected a JSON object, found a {type(doc).__name__}")
    if doc.get("format") != FORMAT_ID:
        raise InputFileError(manifest, f"not a Viseme Studio project (expected \"{FORMAT_ID}\", "
                                       f"found {doc.get('format')!r})", field="format")
    if "schema_version" not in doc:
        raise InputFileError(manifest, "missing", field="schema_version")
    version = doc["schema_version"]
    if type(version) is not int:
        raise InputFileError(manifest, f"must be a whole number, found {version!r}",
                             field="schema_version")
    if version > _schema.SCHEMA_VERSION:
        raise InputFileError(manifest, f"the project was written by a newer Viseme Studio "
                                       f"(schema {version}; this version {__version__} reads up "
                                       f"to {_schema.SCHEMA_VERSION}); update the program to open it",
                             field="schema_version")
    if version < 0:
        raise InputFileError(manifest, f"invalid version {version}", field="schema_version")
    while version < _schema.SCHEMA_VERSION:
        migrate = MIGRATIONS.get(version)
        if migrate is None:
            raise InputFileError(manifest, f"schema {version} is too old: no migration from "
                                           f"version {version} to {version + 1}",
                                 field="schema_version")
        try:
            doc = migrate(copy.deepcopy(doc))
        except InputFileError:
            raise
        except Exception as err:  # a migration meeting data it cannot convert
            raise InputFileError(manifest, f"cannot upgrade from schema {version}: "
                                           f"{type(err).__name__}: {err}",
                                 field="schema_version") from None
        if not isinstance(doc, dict):
            raise InputFileError(manifest, f"migration from schema {version} returned "
                                           f"{type(doc).__name__}", field="schema_version")
        version += 1
        doc["schema_version"] = version
        doc["_migrated"] = True
    return doc


def _check_manifest_fields(manifest: Path, doc: dict) -> tuple[str, dict, dict]:
    name = doc.get("name", manifest.parent.name.removesuffix(PROJECT_SUFFIX))
    if not isinstance(name, str):
        raise InputFileError(manifest, f"must be a string, found {name!r}", field="name")
    values = doc.get("values", {})
    if not isinstance(values, dict):
        raise InputFileError(manifest, f"must be an object of key: value, found "
                                       f"{type(values).__name__}", field="values")
    arrays = doc.get("arrays", {})
    if not isinstance(arrays, dict):
        raise InputFileError(manifest, f"must be an object of key: file entry, found "
                                       f"{type(arrays).__name__}", field="arrays")
    for key, value in values.items():
        try:
            _check_key(key)
            normalise_value(value, key)
        except (TypeError, ValueError) as err:
            raise InputFileError(manifest, str(err), field=f"values.{key}") from None
        problem = _value_schema_problem(key, value)
        if problem:
            raise InputFileError(manifest, problem, field=f"values.{key}")
    for key, entry in arrays.items():
        field = f"arrays.{key}"
        try:
            _check_key(key)
        except (TypeError, ValueError) as err:
            raise InputFileError(manifest, str(err), field=field) from None
        if key in values:
            raise InputFileError(manifest, "key is both a value and an array", field=field)
        if not isinstance(entry, dict):
            raise InputFileError(manifest, "must be an object with file, dtype, shape, sha1",
                                 field=field)
        file = entry.get("file")
        if not (isinstance(file, str) and file.startswith(ARRAYS_DIR + "/")
                and _ARRAY_FILE_RE.fullmatch(file[len(ARRAYS_DIR) + 1:])):
            raise InputFileError(manifest, f"not an array file name of this project: {file!r}",
                                 field=field + ".file")
        dtype = entry.get("dtype")
        try:  # numpy's dtype parser raises TypeError, ValueError, even SyntaxError
            ok = (isinstance(dtype, str) and len(dtype) <= 16
                  and np.dtype(dtype).kind in ARRAY_KINDS)
        except Exception:
            ok = False
        if not ok:
            raise InputFileError(manifest, f"not a storable dtype: {dtype!r}",
                                 field=field + ".dtype")
        shape = entry.get("shape")
        if not (isinstance(shape, list)
                and all(type(s) is int and s >= 0 for s in shape)):
            raise InputFileError(manifest, f"must be a list of sizes, found {shape!r}",
                                 field=field + ".shape")
        sha1 = entry.get("sha1")
        if not (isinstance(sha1, str) and _SHA1_RE.match(sha1)):
            raise InputFileError(manifest, f"must be 40 hex digits, found {sha1!r}",
                                 field=field + ".sha1")
    return name, values, arrays


def _load_array(folder: Path, key: str, entry: dict) -> np.ndarray:
    """Read one array file, checking its header against the manifest before allocating."""
    from app.guarded import NpzReader

    path = folder / entry["file"]
    key = f"arrays.{key}"
    try:
        os.stat(path)
    except FileNotFoundError:
        raise InputFileError(path, "missing array file listed in project.json",
                             field=key) from None
    except OSError as err:  # a name too long, a loop of links ...
        name = str(entry["file"])
        where = path if len(name) <= 255 else folder / f"{name[:40]}..."
        raise InputFileError(where, f"cannot be read ({err.strerror or type(err).__name__}; "
                                    f"a file name of {len(name)} characters)", field=key) from None
    try:
        with open(path, "rb", opener=_nonblocking) as fh:
            magic = fh.read(8)
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})", field=key) from None
    if not magic.startswith((b"PK\x03\x04", b"PK\x05\x06")) and path.is_file():
        raise InputFileError(path, f"not an .npz array file ({_sniff(magic)})", field=key)
    want_dtype, want_shape = np.dtype(entry["dtype"]), tuple(entry["shape"])
    try:
        with NpzReader(path, "an .npz array file of the project") as z:
            names = z.files
            if names != [ARRAY_MEMBER]:
                raise InputFileError(path, f"expected one array named '{ARRAY_MEMBER}', found "
                                           f"{names[:5]}", field=key)
            dtype, shape = z.header(ARRAY_MEMBER, field=key)
            if dtype.str != want_dtype.str or shape != want_shape:
                raise InputFileError(path, f"holds {dtype.str} {shape} but project.json lists "
                                           f"{entry['dtype']} {want_shape}", field=key)
            arr = z.get(ARRAY_MEMBER, field=key)
    except InputFileError as err:
        if err.field is None:
            raise InputFileError(path, err.problem, field=key) from None
        raise
    if array_digest(arr) != entry["sha1"]:
        raise InputFileError(path, "content does not match its checksum (damaged file)",
                             field=key)
    problem = _array_schema_problem(key.removeprefix("arrays."), arr)
    if problem:
        raise InputFileError(path, problem, field=key)
    arr.flags.writeable = False
    return arr


def _nonblocking(path, flags):
    return os.open(path, flags | getattr(os, "O_NONBLOCK", 0))


def read_folder(folder: Path, progress: ProgressFn | None = None
                ) -> tuple[str, dict[str, Any], dict[str, np.ndarray], dict, int | None]:
    """Read and validate a whole project folder: (name, values, arrays, the migrated
    project.json document, the schema version it had on disk or None)."""
    original_version = _peek_version(folder)
    doc = _read_manifest(folder)
    manifest = folder / MANIFEST_NAME
    name, values, listing = _check_manifest_fields(manifest, doc)
    arrays = {}
    n = max(1, len(listing))
    for i, (key, entry) in enumerate(listing.items()):
        report(progress, i / n, f"loading array {key}")
        arrays[key] = _load_array(folder, key, entry)
    report(progress, 1.0, "loaded")
    values = {k: normalise_value(v, k) for k, v in values.items()}
    return name, values, arrays, doc, original_version


_MAGIC = [(b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"%PDF", "a PDF file"),
          (b"\x93NUMPY", "a bare .npy file"), (b"RIFF", "a RIFF (WAV/AVI) file"),
          (b"\x80", "a Python pickle"), (b"{", "JSON text"), (b"glTF", "a GLB model")]


def _sniff(magic: bytes) -> str:
    """A guess at what a foreign file is, from its first bytes."""
    if not magic:
        return "the file is empty"
    for sig, what in _MAGIC:
        if magic.startswith(sig):
            return f"the file is {what}"
    return "a foreign or damaged file"




def _peek_field(folder: Path, field: str) -> Any:
    """One top-level field of a folder's project.json without validation (None if unreadable)."""
    doc = _peek_doc(folder)
    return doc.get(field) if isinstance(doc, dict) else None


def _peek_version(folder: Path) -> int | None:
    v = _peek_field(folder, "schema_version")
    return v if type(v) is int else None


# ----------------------------------------------------------------------------------- writing
#: How long a save waits for another save of the same project to finish (s).
LOCK_TIMEOUT = 60.0


def lock_path_for(folder: Path) -> Path:
    """The advisory lock file of a project folder: ``.name.vsproj.lock`` beside it."""
    return folder.parent / f".{folder.name}.lock"


@contextlib.contextmanager
def project_lock(folder: str | Path, timeout: float = LOCK_TIMEOUT) -> Iterator[None]:
    """Hold the advisory lock of project ``folder`` (``flock`` on its lock file).

    A second saver (another process or thread) waits up to ``timeout`` s and then gets a
    :class:`UserError`. The lock file is removed when released; a waiter that then holds the
    lock of a removed file notices (the path no longer names its file) and tries again.
    """
    folder = Path(folder)
    path = lock_path_for(folder)
    deadline = time.monotonic() + timeout
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    while True:
        try:
            fd = os.open(path, flags, 0o600)
        except OSError as err:
            if isinstance(err, PermissionError) or err.errno in (errno.EACCES, errno.EPERM,
                                                                  errno.EROFS):
                raise UserError(f"{folder}: cannot save here: this folder is not writable "
                                f"({err.strerror or err}); use File > Save As to save the "
                                "project in a folder of yours") from err
            raise UserError(f"{folder}: cannot lock the project for saving ({path.name}: "
                            f"{err.strerror or err})") from err
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        raise UserError(f"{folder}: another program is saving this project "
                                        f"(waited {timeout:.0f} s); try again when it has "
                                        f"finished") from None
                    time.sleep(0.02)
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path, follow_symlinks=False))
            except FileNotFoundError:
                same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            break
        os.close(fd)  # the holder before us removed this file: lock the new one
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


def _is_project_or_empty(folder: Path) -> bool:
    """True for a project folder (even a damaged one: only our own entries) or an empty one."""
    if (folder / MANIFEST_NAME).is_file():
        return True
    return all(p.name == ARRAYS_DIR or is_temp_name(p.name) for p in folder.iterdir())


def _real_arrays_dir(folder: Path) -> Path:
    """``folder/arrays``, refused when it is a symlink or not a folder (a save must never write
    or delete outside the project)."""
    d = folder / ARRAYS_DIR
    if d.is_symlink() or (d.exists() and not d.is_dir()):
        raise UserError(f"{d}: is a symbolic link or not a folder; a project's arrays must be a "
                        f"real folder inside it: refusing to save there")
    return d


def _write_folder(folder: Path, header: dict, arrays: dict[str, np.ndarray],
                  progress: ProgressFn | None = None) -> None:
    """Write a complete project folder atomically, holding its lock (see the module docstring)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{folder}: exists and is a file, not a project folder")
    folder.parent.mkdir(parents=True, exist_ok=True)
    with project_lock(folder):
        _write_folder_locked(folder, header, arrays, progress)


def _write_folder_locked(folder: Path, header: dict, arrays: dict[str, np.ndarray],
                         progress: ProgressFn | None) -> None:
    new = not folder.exists()
    if not new and not _is_project_or_empty(folder):
        raise UserError(f"{folder}: exists and is not a Viseme Studio project; refusing to "
                        f"write into it")
    if new:
        work = Path(tempfile.mkdtemp(prefix=f".{folder.name}.saving-", dir=folder.parent))
        os.chmod(work, default_mode(folder=True))
    else:
        work = folder
    try:
        arrays_dir = _real_arrays_dir(work)
        arrays_dir.mkdir(exist_ok=True)
        listing: dict[str, dict] = {}
        n = max(1, len(arrays))
        for i, (key, arr) in enumerate(arrays.items()):
            report(progress, 0.95 * i / n, f"saving array {key}")
            digest = array_digest(arr)
            fname = f"{_safe_stem(key)}-{digest[:12]}.npz"
            target = arrays_dir / fname
            # content-addressed: an existing regular file (not a link) already holds it
            if target.is_symlink() or not target.is_file():
                with atomic_open(target, "wb") as f:
                    np.savez(f, **{ARRAY_MEMBER: arr})
            listing[key] = {"file": f"{ARRAYS_DIR}/{fname}", "dtype": arr.dtype.str,
                            "shape": list(arr.shape), "sha1": digest}
            _step("array")
        fsync_dir(arrays_dir)
        _step("arrays")
        doc = dict(header)
        doc["arrays"] = listing
        text = json.dumps(doc, indent=1, ensure_ascii=False, allow_nan=False) + "\n"
        report(progress, 0.96, "saving project.json")
        with atomic_open(work / MANIFEST_NAME, "w", encoding="utf-8") as f:
            f.write(text)
        _step("manifest")
        if new:
            os.rename(work, folder)
            fsync_dir(folder.parent)
            _step("renamed")
    except BaseException:
        if new:
            shutil.rmtree(work, ignore_errors=True)
        raise
    _tidy(folder, {e["file"].split("/", 1)[1] for e in listing.values()})
    _step("cleaned")
    report(progress, 1.0, "saved")


def _tidy(folder: Path, used: set[str]) -> None:
    """After a save, with the project's lock held: remove array files the new project.json does
    not list (superseded by this save, or orphans of a killed one), temporary files of killed
    writes, and work folders of killed first saves. Only our own names are touched (array-file
    and temp-file patterns; a work folder only if it holds nothing but project entries), and
    nothing is followed through a symlink (``unlink`` removes a link, never its target)."""
    arrays_dir = folder / ARRAYS_DIR
    if arrays_dir.is_dir() and not arrays_dir.is_symlink():
        for p in arrays_dir.iterdir():
            if p.name in used:
                continue
            if _ARRAY_FILE_RE.fullmatch(p.name) or is_temp_name(p.name):
                if p.is_symlink() or p.is_file():
                    with contextlib.suppress(OSError):
                        p.unlink()
    for p in folder.iterdir():
        if is_temp_name(p.name) and (p.is_symlink() or p.is_file()):
            with contextlib.suppress(OSError):
                p.unlink()
    prefix = f".{folder.name}.saving-"
    for stale in folder.parent.iterdir():
        if (stale.name.startswith(prefix) and not stale.is_symlink() and stale.is_dir()
                and _is_project_or_empty(stale)):
            shutil.rmtree(stale, ignore_errors=True)
