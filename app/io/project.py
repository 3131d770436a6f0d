"""The project document: one folder ``name.vsproj/`` that holds everything a user works on.

Layout on disk (``docs/project-format.md`` is the reference)::

    name.vsproj/
        project.json            format marker, schema_version, name, values, array manifest
        arrays/<key>-<sha1[:12]>.npz   one array per file, stored under the name "array"

The store is generic: *values* are JSON data (None, bool, int, finite float, str, lists and
str-keyed dicts of those) under string keys, *arrays* are numpy arrays (bool, int, uint, float,
complex, fixed-width str/bytes; never objects) under string keys. Keys share one namespace, so a
key holds either a value or an array. Later stages put characters, recordings, the reference
library, performances and edits here under their own key prefixes (``"characters/anna/weights"``)
and may register schemas (:func:`register_array_schema`, :func:`register_value_schema`) that are
checked on every set and on load.

Saving is atomic for the whole folder. Arrays go to content-addressed files (the name carries a
hash of dtype, shape and bytes), each written through :mod:`app.io.atomic`; then ``project.json``,
which lists the array files it uses, replaces the old one atomically; only after that are array
files no longer listed removed. A kill at any moment therefore leaves the old ``project.json``
with all of its files, or the new one with all of its files. A project saved to a new folder is
built in a hidden sibling folder and renamed into place.

Loading validates everything and raises :class:`app.errors.InputFileError` naming the file and
the field: missing folder, missing/empty/non-JSON ``project.json``, a foreign file, a wrong format
marker or ``schema_version``, a missing or damaged array file, a checksum, dtype or shape
mismatch. Loading never writes anything, and a failed load leaves any open project untouched
(it builds a new :class:`Project` and only returns it when everything checked out).

Older files are upgraded on load by ``MIGRATIONS[v]`` (a function from the version-``v`` JSON
document to the version-``v + 1`` one), applied in order; a file from a newer program is refused.

Autosave: :meth:`Project.autosave` writes a full copy to ``name.vsproj.autosave/`` beside the
project (or, for a project never saved, to ``$VISEME_STUDIO_AUTOSAVE_DIR`` or
``~/.local/share/viseme-studio/autosave/``) without touching the project or its dirty flag.
:func:`find_recovery` says whether an autosave newer than the project exists and
:meth:`Project.recover` loads it (marked dirty). A successful save removes the autosave.

Events (psygnal, Qt-free): ``changed(key)`` after every set/delete, ``dirty_changed(bool)``,
``name_changed(str)``, ``saved(Path)``. The stored arrays are read-only: copy before editing and
set the copy back (through an undoable command, see :mod:`app.model.commands`).
"""

from __future__ import annotations

import contextlib
import copy
import fnmatch
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from psygnal import Signal

from app import __version__
from app.errors import InputFileError, UserError
from app.io.atomic import atomic_open, default_mode, fsync_dir, is_temp_name, remove_stale_temps
from app.model.progress import ProgressFn, report

FORMAT_ID = "viseme-studio-project"
SCHEMA_VERSION = 1
PROJECT_SUFFIX = ".vsproj"
AUTOSAVE_SUFFIX = ".autosave"
MANIFEST_NAME = "project.json"
ARRAYS_DIR = "arrays"
ARRAY_MEMBER = "array"  # the one name inside every .npz of a project

#: ``MIGRATIONS[v](doc) -> doc`` upgrades the parsed ``project.json`` of schema ``v`` to ``v + 1``
#: (the loader sets ``schema_version`` itself). Register one whenever SCHEMA_VERSION goes up.
MIGRATIONS: dict[int, Callable[[dict], dict]] = {}

#: Allowed numpy dtype kinds for arrays (no objects, no structured or datetime types).
ARRAY_KINDS = "biufcUS"

_ARRAY_FILE_RE = re.compile(r"^[A-Za-z0-9_.-]*-[0-9a-f]{12}\.npz$")
_SHA1_RE = re.compile(r"^[0-9a-f]{40}$")
_MAX_KEY_LEN = 200

# Test hook: called with a step name ("array", "arrays", "manifest", "renamed", "cleaned") while
# saving, so the crash tests can kill the process at a known point. None in normal use.
_SAVE_HOOK: Callable[[str], None] | None = None


def _step(name: str) -> None:
    if _SAVE_HOOK is not None:
        _SAVE_HOOK(name)


# ----------------------------------------------------------------------------------- schemas
@dataclass(frozen=True)
class ArraySchema:
    """What an array under matching keys must look like.

    ``dtypes``: allowed dtypes (anything ``np.dtype()`` accepts), or None for any.
    ``shape``: one entry per axis, an int for a fixed size or None for any size; None for any
    shape.
    """

    dtypes: tuple[str, ...] | None = None
    shape: tuple[int | None, ...] | None = None
    description: str = ""

    def problem(self, arr: np.ndarray) -> str | None:
        """None when ``arr`` fits, else a one-line description of what is wrong."""
        if self.dtypes is not None and not any(arr.dtype == np.dtype(d) for d in self.dtypes):
            want = " or ".join(str(np.dtype(d)) for d in self.dtypes)
            return f"dtype {arr.dtype} where {want} is required"
        if self.shape is not None:
            want = "(" + ", ".join("n" if s is None else str(s) for s in self.shape) + ")"
            if arr.ndim != len(self.shape) or any(
                s is not None and s != a for s, a in zip(self.shape, arr.shape)
            ):
                return f"shape {tuple(arr.shape)} where {want} is required"
        return None


#: fnmatch pattern on the key -> schema; every matching schema must hold.
ARRAY_SCHEMAS: dict[str, ArraySchema] = {}
#: fnmatch pattern on the key -> check(value) returning None or a problem string.
VALUE_SCHEMAS: dict[str, Callable[[Any], str | None]] = {}


def register_array_schema(pattern: str, *, dtypes: Iterable[str] | None = None,
                          shape: Iterable[int | None] | None = None,
                          description: str = "") -> ArraySchema:
    """Require arrays whose key matches ``pattern`` (fnmatch) to have these dtypes / shape."""
    schema = ArraySchema(None if dtypes is None else tuple(dtypes),
                         None if shape is None else tuple(shape), description)
    ARRAY_SCHEMAS[pattern] = schema
    return schema


def register_value_schema(pattern: str, check: Callable[[Any], str | None]) -> None:
    """Require values whose key matches ``pattern`` to pass ``check`` (None = fine)."""
    VALUE_SCHEMAS[pattern] = check


def _array_schema_problem(key: str, arr: np.ndarray) -> str | None:
    for pattern, schema in ARRAY_SCHEMAS.items():
        if fnmatch.fnmatchcase(key, pattern):
            problem = schema.problem(arr)
            if problem:
                return problem
    return None


def _value_schema_problem(key: str, value: Any) -> str | None:
    for pattern, check in VALUE_SCHEMAS.items():
        if fnmatch.fnmatchcase(key, pattern):
            problem = check(value)
            if problem:
                return problem
    return None


# ----------------------------------------------------------------------------------- helpers
def _check_key(key: Any) -> str:
    if not isinstance(key, str) or not key:
        raise TypeError(f"project keys are non-empty strings, not {key!r}")
    if len(key) > _MAX_KEY_LEN:
        raise ValueError(f"project key longer than {_MAX_KEY_LEN} characters: {key[:40]!r}...")
    if any(ord(c) < 32 or ord(c) == 127 for c in key):
        raise ValueError(f"project key contains control characters: {key!r}")
    return key


def normalise_value(value: Any, where: str = "value") -> Any:
    """A deep copy of ``value`` in the JSON data model, or TypeError/ValueError.

    Tuples become lists and numpy scalars become Python numbers; dict keys must be strings;
    floats must be finite (JSON has no NaN). What comes back is exactly what a save/load returns.
    """
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        if not math.isfinite(f):
            raise ValueError(f"{where}: {f} is not storable (JSON numbers must be finite)")
        return f
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError as err:
            raise ValueError(f"{where}: string is not valid Unicode ({err})") from None
        return str(value)
    if isinstance(value, list | tuple):
        return [normalise_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: dict key {k!r} is not a string")
            out[str(k)] = normalise_value(v, f"{where}.{k}")
        return out
    if isinstance(value, np.ndarray):
        raise TypeError(f"{where}: numpy arrays go in set_array(), not set_value()")
    raise TypeError(f"{where}: {type(value).__name__} is not JSON data")


def _frozen_array(arr: Any, key: str) -> np.ndarray:
    a = np.array(arr, copy=True, order="C")
    if a.dtype.kind not in ARRAY_KINDS or a.dtype.names is not None:
        raise TypeError(f"array '{key}': dtype {a.dtype} cannot be stored "
                        f"(allowed kinds: bool, int, uint, float, complex, str, bytes)")
    a.flags.writeable = False
    return a


def array_digest(arr: np.ndarray) -> str:
    """sha1 hex of dtype, shape and C-order bytes: the content address of a stored array."""
    h = hashlib.sha1()
    h.update(f"{arr.dtype.str}|{','.join(map(str, arr.shape))}|".encode())
    h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _safe_stem(key: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", key)[:40].strip("._-")
    return stem or "array"


def _user_autosave_root() -> Path:
    env = os.environ.get("VISEME_STUDIO_AUTOSAVE_DIR")
    if env:
        return Path(env)
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "viseme-studio" / "autosave"


def autosave_root() -> Path:
    """Per-user folder for autosaves of projects that were never saved."""
    return _user_autosave_root()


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


def _is_user_autosave(folder: Path) -> bool:
    root = _user_autosave_root()
    try:
        return folder.parent.resolve() == root.resolve()
    except OSError:  # pragma: no cover
        return False


def _peek_saved_at(folder: Path) -> float | None:
    """``saved_at`` from a folder's project.json, None when missing or unreadable."""
    try:
        doc = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    t = doc.get("saved_at") if isinstance(doc, dict) else None
    if isinstance(t, int | float) and not isinstance(t, bool):
        return float(t)
    try:
        return (folder / MANIFEST_NAME).stat().st_mtime
    except OSError:  # pragma: no cover - removed between the two calls
        return None


def _remove_tree(folder: Path) -> None:
    """Delete a project-like folder, its project.json first so a half-deleted one never loads."""
    if not folder.exists():
        return
    with contextlib.suppress(FileNotFoundError):
        (folder / MANIFEST_NAME).unlink()
    fsync_dir(folder)
    shutil.rmtree(folder, ignore_errors=True)


# ----------------------------------------------------------------------------------- reading
def _json_reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def _read_manifest(folder: Path) -> dict:
    """Parse and check project.json up to (and including) migrations; no array access."""
    if not folder.exists():
        raise InputFileError(folder, "no such project folder")
    if not folder.is_dir():
        raise InputFileError(folder, "not a project: a project is a folder name.vsproj holding "
                                     "project.json, and this is a file")
    manifest = folder / MANIFEST_NAME
    if not manifest.is_file():
        raise InputFileError(manifest, "missing: the folder is not a Viseme Studio project")
    try:
        raw = manifest.read_bytes()
    except OSError as err:
        raise InputFileError(manifest, f"cannot be read ({err.strerror or err})") from None
    if not raw.strip():
        raise InputFileError(manifest, "empty file (truncated save or damaged disk)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(manifest, "not a text file: a foreign or damaged file, not a "
                                       "Viseme Studio project") from None
    try:
        doc = json.loads(text, parse_constant=_json_reject_constant)
    except json.JSONDecodeError as err:
        raise InputFileError(manifest, f"not valid JSON ({err.msg}, column {err.colno}); the "
                                       f"file is truncated or damaged",
                             line=err.lineno) from None
    except ValueError as err:
        raise InputFileError(manifest, str(err)) from None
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
    if version > SCHEMA_VERSION:
        raise InputFileError(manifest, f"the project was written by a newer Viseme Studio "
                                       f"(schema {version}; this version {__version__} reads up "
                                       f"to {SCHEMA_VERSION}); update the program to open it",
                             field="schema_version")
    if version < 0:
        raise InputFileError(manifest, f"invalid version {version}", field="schema_version")
    while version < SCHEMA_VERSION:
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
                and _ARRAY_FILE_RE.match(file[len(ARRAYS_DIR) + 1:])):
            raise InputFileError(manifest, f"not an array file name of this project: {file!r}",
                                 field=field + ".file")
        dtype = entry.get("dtype")
        try:
            ok = isinstance(dtype, str) and np.dtype(dtype).kind in ARRAY_KINDS
        except TypeError:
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
    path = folder / entry["file"]
    key = f"arrays.{key}"
    if not path.is_file():
        raise InputFileError(path, "missing array file listed in project.json", field=key)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(8)
    except OSError as err:
        raise InputFileError(path, f"cannot be read ({err.strerror or err})", field=key) from None
    if not magic.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        what = _sniff(magic)
        raise InputFileError(path, f"not an .npz array file ({what})", field=key)
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.files)
            if names != [ARRAY_MEMBER]:
                raise InputFileError(path, f"expected one array named '{ARRAY_MEMBER}', found "
                                           f"{names}", field=key)
            arr = z[ARRAY_MEMBER]
    except InputFileError:
        raise
    except Exception as err:  # zipfile.BadZipFile, ValueError, EOFError, OSError, ...
        raise InputFileError(path, f"not a readable .npz array file (truncated or damaged: "
                                   f"{type(err).__name__}: {err})", field=key) from None
    if arr.dtype.str != np.dtype(entry["dtype"]).str or list(arr.shape) != entry["shape"]:
        raise InputFileError(path, f"holds {arr.dtype.str} {tuple(arr.shape)} but project.json "
                                   f"lists {entry['dtype']} {tuple(entry['shape'])}", field=key)
    if array_digest(arr) != entry["sha1"]:
        raise InputFileError(path, "content does not match its checksum (damaged file)",
                             field=key)
    problem = _array_schema_problem(key.removeprefix("arrays."), arr)
    if problem:
        raise InputFileError(path, problem, field=key)
    arr.flags.writeable = False
    return arr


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


def find_recovery(path: str | Path) -> Path | None:
    """The autosave folder of project ``path`` if it is newer than the project, else None.

    Also returns the autosave when the project itself is missing or unreadable.
    """
    folder = _project_folder(path)
    auto = autosave_path_for(folder)
    auto_t = _peek_saved_at(auto)
    if auto_t is None:
        return None
    proj_t = _peek_saved_at(folder)
    if proj_t is None or auto_t > proj_t:
        return auto
    return None


def list_autosaves() -> list[Path]:
    """Autosaves of never-saved projects in the per-user folder, newest first."""
    root = _user_autosave_root()
    if not root.is_dir():
        return []
    found = [(t, p) for p in root.iterdir()
             if p.is_dir() and p.name.endswith(PROJECT_SUFFIX)
             and (t := _peek_saved_at(p)) is not None]
    return [p for _, p in sorted(found, reverse=True)]


# ----------------------------------------------------------------------------------- writing
def _is_project_or_empty(folder: Path) -> bool:
    """True for a project folder (even a damaged one: only our own entries) or an empty one."""
    if (folder / MANIFEST_NAME).is_file():
        return True
    return all(p.name == ARRAYS_DIR or is_temp_name(p.name) for p in folder.iterdir())


def _write_folder(folder: Path, header: dict, arrays: dict[str, np.ndarray],
                  progress: ProgressFn | None = None) -> None:
    """Write a complete project folder atomically (see the module docstring)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{folder}: exists and is a file, not a project folder")
    new = not folder.exists()
    if not new and not _is_project_or_empty(folder):
        raise UserError(f"{folder}: exists and is not a Viseme Studio project; refusing to "
                        f"write into it")
    if new:
        folder.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{folder.name}.saving-", dir=folder.parent))
        os.chmod(work, default_mode(folder=True))
    else:
        work = folder
    try:
        arrays_dir = work / ARRAYS_DIR
        arrays_dir.mkdir(exist_ok=True)
        listing: dict[str, dict] = {}
        n = max(1, len(arrays))
        for i, (key, arr) in enumerate(arrays.items()):
            report(progress, 0.95 * i / n, f"saving array {key}")
            digest = array_digest(arr)
            fname = f"{_safe_stem(key)}-{digest[:12]}.npz"
            target = arrays_dir / fname
            if not target.is_file():  # content-addressed: an existing file already holds it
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
    # The new project is complete on disk; now tidy up files it no longer uses.
    used = {e["file"].split("/", 1)[1] for e in listing.values()}
    arrays_dir = folder / ARRAYS_DIR
    for p in arrays_dir.iterdir():
        if p.name not in used and _ARRAY_FILE_RE.match(p.name) and p.is_file():
            with contextlib.suppress(OSError):
                p.unlink()
    remove_stale_temps(arrays_dir)
    remove_stale_temps(folder)
    for stale in folder.parent.glob(f".{folder.name}.saving-*"):
        shutil.rmtree(stale, ignore_errors=True)
    _step("cleaned")
    report(progress, 1.0, "saved")


# ----------------------------------------------------------------------------------- document
_MISSING = object()


class Project:
    """A project document in memory: name-keyed JSON values and numpy arrays, plus where it lives.

    Make one with :meth:`new`, :meth:`load` or :meth:`recover`. Every mutation bumps
    :attr:`revision`, sets :attr:`dirty` and emits ``changed(key)``. Thread-safety: mutations and
    the snapshot a save takes are guarded by a lock, so :meth:`autosave` may run in a worker
    thread while the GUI keeps editing; a save only clears ``dirty`` if nothing changed meanwhile.
    """

    changed = Signal(str)
    dirty_changed = Signal(bool)
    name_changed = Signal(str)
    saved = Signal(object)

    def __init__(self, name: str = "untitled") -> None:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"a project name is a non-empty string, not {name!r}")
        self._lock = threading.RLock()
        self._name = name
        self._values: dict[str, Any] = {}
        self._arrays: dict[str, np.ndarray] = {}
        self._path: Path | None = None
        self._dirty = False
        self._revision = 0
        self._saved_at: float | None = None
        self._autosave_dir: Path | None = None
        self._uid = uuid.uuid4().hex[:12]
        self.migrated_from: int | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def new(cls, name: str = "untitled") -> Project:
        """An empty, unsaved, clean project."""
        return cls(name)

    @classmethod
    def load(cls, path: str | Path, progress: ProgressFn | None = None) -> Project:
        """Open the project folder ``path`` (or its project.json); raises InputFileError.

        An autosave folder opened by mistake is treated like :meth:`recover`: it comes back dirty
        and saves to its project, never into the autosave folder itself.
        """
        folder = _project_folder(path)
        if _peek_field(folder, "autosave") is True:
            return cls.recover(folder, progress)
        proj = cls._read(folder, progress)
        proj._path = folder
        return proj

    @classmethod
    def _read(cls, folder: Path, progress: ProgressFn | None) -> Project:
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
        proj = cls(name if name.strip() else "untitled")
        proj._values = {k: normalise_value(v, k) for k, v in values.items()}
        proj._arrays = arrays
        t = doc.get("saved_at")
        proj._saved_at = float(t) if isinstance(t, int | float) and not isinstance(t, bool) \
            else None
        if doc.get("_migrated"):
            proj.migrated_from = original_version
            proj._dirty = True
        return proj

    @classmethod
    def recover(cls, path: str | Path, progress: ProgressFn | None = None) -> Project:
        """Load the autosave of project ``path`` (or an autosave folder itself), marked dirty.

        The recovered project saves to the original project path (None for a project that was
        never saved) and keeps autosaving to the same autosave folder until saved.
        """
        p = _project_folder(path)
        if p.name.endswith(AUTOSAVE_SUFFIX):
            auto, target = p, p.with_name(p.name.removesuffix(AUTOSAVE_SUFFIX))
        elif _is_user_autosave(p) or _peek_field(p, "autosave") is True:
            auto, target = p, None
        else:
            auto = find_recovery(p)
            target = p
            if auto is None:
                raise UserError(f"{p}: no autosave newer than the project to recover")
        proj = cls._read(auto, progress)
        proj._path = target
        proj._autosave_dir = auto
        proj._saved_at = _peek_saved_at(target) if target is not None else None
        proj._dirty = True
        return proj

    # ------------------------------------------------------------------ properties
    @property
    def path(self) -> Path | None:
        """The project folder, or None before the first save."""
        return self._path

    @property
    def name(self) -> str:
        return self._name

    def set_name(self, name: str) -> None:
        """Rename the document (not the folder); marks it dirty."""
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"a project name is a non-empty string, not {name!r}")
        with self._lock:
            if name == self._name:
                return
            self._name = name
            self._touch()
        self.name_changed.emit(name)

    @property
    def dirty(self) -> bool:
        """True when the document differs from what was last saved (or loaded)."""
        return self._dirty

    def set_dirty(self, dirty: bool) -> None:
        """Set the dirty flag, e.g. from an undo stack returning to its clean index."""
        dirty = bool(dirty)
        if dirty != self._dirty:
            self._dirty = dirty
            self.dirty_changed.emit(dirty)

    @property
    def revision(self) -> int:
        """Counts mutations since this object was made; a cheap 'has anything changed' test."""
        return self._revision

    @property
    def autosave_path(self) -> Path:
        """Where :meth:`autosave` writes: the sibling ``.autosave`` folder or the per-user one."""
        if self._autosave_dir is not None:
            return self._autosave_dir
        if self._path is not None:
            return autosave_path_for(self._path)
        return _user_autosave_root() / f"{_safe_stem(self._name)}-{self._uid}{PROJECT_SUFFIX}"

    # ------------------------------------------------------------------ the store
    def _touch(self) -> None:
        self._revision += 1
        if not self._dirty:
            self._dirty = True
            self.dirty_changed.emit(True)

    def kind(self, key: str) -> str | None:
        """``"value"``, ``"array"`` or None when the key is absent."""
        if key in self._values:
            return "value"
        if key in self._arrays:
            return "array"
        return None

    def __contains__(self, key: object) -> bool:
        return key in self._values or key in self._arrays

    def keys(self) -> list[str]:
        """All keys (values first, then arrays), in insertion order."""
        return list(self._values) + list(self._arrays)

    def value_keys(self) -> list[str]:
        return list(self._values)

    def array_keys(self) -> list[str]:
        return list(self._arrays)

    def get_value(self, key: str, default: Any = None) -> Any:
        """A deep copy of the value under ``key`` (``default`` when absent or an array)."""
        with self._lock:
            if key in self._values:
                return copy.deepcopy(self._values[key])
        return default

    def set_value(self, key: str, value: Any) -> None:
        """Store JSON data under ``key`` (replacing a value or an array); TypeError/ValueError
        for data JSON cannot hold exactly or a registered schema refuses."""
        _check_key(key)
        norm = normalise_value(value, key)
        problem = _value_schema_problem(key, norm)
        if problem:
            raise ValueError(f"value '{key}': {problem}")
        with self._lock:
            if key in self._values and _same_json(self._values[key], norm):
                return
            self._arrays.pop(key, None)
            self._values[key] = norm
            self._touch()
        self.changed.emit(key)

    def get_array(self, key: str, default: Any = _MISSING) -> np.ndarray:
        """The read-only array under ``key``; KeyError (or ``default``) when absent."""
        with self._lock:
            if key in self._arrays:
                return self._arrays[key]
        if default is _MISSING:
            raise KeyError(f"project has no array '{key}'")
        return default

    def set_array(self, key: str, arr: Any) -> None:
        """Store a copy of ``arr`` (read-only, C order, dtype kept) under ``key``."""
        _check_key(key)
        a = _frozen_array(arr, key)
        problem = _array_schema_problem(key, a)
        if problem:
            raise ValueError(f"array '{key}': {problem}")
        with self._lock:
            old = self._arrays.get(key)
            if old is not None and _same_array(old, a):
                return
            self._values.pop(key, None)
            self._arrays[key] = a
            self._touch()
        self.changed.emit(key)

    def delete(self, key: str) -> bool:
        """Remove ``key``; returns False (and changes nothing) when it was absent."""
        with self._lock:
            if key not in self:
                return False
            self._values.pop(key, None)
            self._arrays.pop(key, None)
            self._touch()
        self.changed.emit(key)
        return True

    def snapshot(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(deep copy of the values, dict of the read-only arrays): the whole content."""
        with self._lock:
            return copy.deepcopy(self._values), dict(self._arrays)

    def same_content(self, other: Project) -> bool:
        """True when name, values and arrays (dtype, shape, bytes) are identical.

        Key order is not compared (undoing a delete puts a key back at the end)."""
        if self._name != other._name or self._arrays.keys() != other._arrays.keys():
            return False
        if not _same_json(self._values, other._values):
            return False
        return all(_same_array(a, other._arrays[k]) for k, a in self._arrays.items())

    # ------------------------------------------------------------------ saving
    def _header(self, saved_at: float, autosave: bool) -> dict:
        header = {"format": FORMAT_ID, "schema_version": SCHEMA_VERSION, "name": self._name,
                  "saved_at": saved_at, "saved_by": f"viseme-studio {__version__}"}
        if autosave:
            header["autosave"] = True
        return header

    def _frozen_state(self, saved_at: float, autosave: bool) -> tuple[dict, dict, int]:
        with self._lock:
            header = self._header(saved_at, autosave)
            header["values"] = copy.deepcopy(self._values)
            return header, dict(self._arrays), self._revision

    def save(self, path: str | Path | None = None, progress: ProgressFn | None = None) -> Path:
        """Save atomically to ``path`` (default: :attr:`path`); returns the folder written.

        ``.vsproj`` is appended when missing. Saving to another path is "save as": the project
        then lives there. Removes the autosave. Raises UserError when there is nowhere to save
        or the target is a non-project folder; a cancel from ``progress`` leaves the old files.
        """
        if path is None:
            if self._path is None:
                raise UserError(f"project '{self._name}' has never been saved: choose a path")
            target = self._path
        else:
            target = with_suffix(Path(path).expanduser())
        saved_at = time.time()
        header, arrays, rev = self._frozen_state(saved_at, autosave=False)
        try:
            _write_folder(target, header, arrays, progress)
        except OSError as err:
            raise UserError(f"{target}: cannot save ({err.strerror or err})") from err
        old_auto = self.autosave_path
        with self._lock:
            self._path = target
            self._saved_at = saved_at
            self._autosave_dir = None
            self.migrated_from = None
            clean = self._revision == rev
        for auto in {old_auto, autosave_path_for(target)}:
            _remove_tree(auto)
        if clean:
            self.set_dirty(False)
        self.saved.emit(target)
        return target

    def autosave(self, force: bool = False, progress: ProgressFn | None = None) -> Path | None:
        """Write a full copy to :attr:`autosave_path` if dirty (or ``force``); returns it or None.

        Neither the project folder nor the dirty flag is touched.
        """
        if not (self._dirty or force):
            return None
        target = self.autosave_path
        saved_at = time.time()
        if self._saved_at is not None:
            saved_at = max(saved_at, self._saved_at + 1e-3)
        header, arrays, _ = self._frozen_state(saved_at, autosave=True)
        try:
            _write_folder(target, header, arrays, progress)
        except OSError as err:
            raise UserError(f"{target}: cannot autosave ({err.strerror or err})") from err
        if self._path is None:
            self._autosave_dir = target  # keep one folder even if the name changes later
        return target

    def discard_autosave(self) -> None:
        """Delete this project's autosave (e.g. the user closed it without saving)."""
        _remove_tree(self.autosave_path)

    def __repr__(self) -> str:
        return (f"Project(name={self._name!r}, path={self._path}, values={len(self._values)}, "
                f"arrays={len(self._arrays)}, dirty={self._dirty})")


def _peek_field(folder: Path, field: str) -> Any:
    """One top-level field of a folder's project.json without validation (None if unreadable)."""
    try:
        doc = json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8"))
        return doc.get(field) if isinstance(doc, dict) else None
    except (OSError, ValueError):
        return None


def _peek_version(folder: Path) -> int | None:
    v = _peek_field(folder, "schema_version")
    return v if type(v) is int else None


def _same_json(a: Any, b: Any) -> bool:
    """Equality that also tells 1 from 1.0 and True from 1 (JSON keeps them apart)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_json(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same_json(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return a == b


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """Same dtype (byte order included), shape and bytes (so NaN payloads and -0.0 count)."""
    return a.dtype.str == b.dtype.str and a.shape == b.shape and a.tobytes() == b.tobytes()


def describe(project: Project) -> list[str]:
    """Human-readable lines listing a project's contents (used by ``project info``)."""
    lines = [f"name: {project.name}", f"path: {project.path}",
             f"schema_version: {SCHEMA_VERSION}"
             + (f" (migrated from {project.migrated_from})"
                if project.migrated_from is not None else "")]
    values, arrays = project.snapshot()
    lines.append(f"values: {len(values)}")
    for k, v in values.items():
        text = json.dumps(v, ensure_ascii=False)
        lines.append(f"  {k} = {text if len(text) <= 70 else text[:67] + '...'}")
    lines.append(f"arrays: {len(arrays)}")
    for k, a in arrays.items():
        lines.append(f"  {k}: {a.dtype} {tuple(a.shape)} ({a.nbytes} bytes)")
    return lines


__all__ = [
    "ARRAY_SCHEMAS", "AUTOSAVE_SUFFIX", "ArraySchema", "FORMAT_ID", "MIGRATIONS", "PROJECT_SUFFIX",
    "Project", "SCHEMA_VERSION", "VALUE_SCHEMAS", "array_digest", "autosave_path_for",
    "autosave_root", "describe", "find_recovery", "list_autosaves", "normalise_value",
    "register_array_schema", "register_value_schema", "with_suffix",
]
