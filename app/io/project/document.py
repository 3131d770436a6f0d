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
set the copy back (through an undoable command, see :mod:`app.model.common.commands`).

The code is split by responsibility: :mod:`app.io.project.schema` (keys, values, arrays,
schemas, constants), :mod:`app.io.project.folder` (reading, validating and atomically writing a
folder, with a lock per project), :mod:`app.io.project.autosave` (autosave places and
recovery); this module holds the :class:`Project` document and re-exports their public names.
"""

from __future__ import annotations

import copy
import json
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from psygnal import Signal

from app import __version__
from app.errors import InputFileError, UserError
from app.io.atomic import atomic_open  # noqa: F401  (re-exported; tests spy on writes)
from app.io.project import schema as _schema
from app.io.project.autosave import (  # noqa: F401  (public API)
    _is_user_autosave,
    _user_autosave_root,
    autosave_root,
    find_recovery,
    list_autosaves,
)
from app.io.project.folder import (  # noqa: F401  (public API)
    _peek_field,
    _peek_saved_at,
    _project_folder,
    _read_manifest,
    _remove_tree,
    _write_folder,
    autosave_path_for,
    read_folder,
    with_suffix,
)
from app.io.project.schema import (  # noqa: F401  (public API)
    ARRAY_KINDS,
    ARRAY_MEMBER,
    ARRAY_SCHEMAS,
    ARRAYS_DIR,
    AUTOSAVE_SUFFIX,
    FORMAT_ID,
    MANIFEST_NAME,
    MIGRATIONS,
    PROJECT_SUFFIX,
    SCHEMA_VERSION,
    VALUE_SCHEMAS,
    ArraySchema,
    _array_schema_problem,
    _check_key,
    _frozen_array,
    _safe_stem,
    _same_array,
    _same_json,
    _value_schema_problem,
    array_digest,
    normalise_value,
    register_array_schema,
    register_value_schema,
)
from app.model.common.progress import ProgressFn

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
        proj = cls._read_settled(folder, progress)
        proj._path = folder
        return proj

    @classmethod
    def _read_settled(cls, folder: Path, progress: ProgressFn | None) -> Project:
        """Read the folder; when another process saved into it while we read (an array file
        that the old project.json listed is gone and project.json changed), read it again."""
        for attempt in range(5):
            before = _manifest_stamp(folder)
            try:
                return cls._read(folder, progress)
            except InputFileError as err:
                superseded = (err.problem.startswith("missing array file")
                              and _manifest_stamp(folder) != before)
                if not superseded or attempt == 4:
                    raise
                time.sleep(0.02 * (attempt + 1))
        raise AssertionError("unreachable")  # pragma: no cover

    @classmethod
    def _read(cls, folder: Path, progress: ProgressFn | None) -> Project:
        name, values, arrays, doc, original_version = read_folder(folder, progress)
        proj = cls(name if name.strip() else "untitled")
        proj._values = values
        proj._arrays = arrays
        t = doc.get("saved_at")  # informative only: a time that is no time is dropped
        ok = isinstance(t, int | float) and not isinstance(t, bool) and 0 <= t < 1e11
        proj._saved_at = float(t) if ok else None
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
        header = {"format": FORMAT_ID, "schema_version": _schema.SCHEMA_VERSION, "name": self._name,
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
        old_auto = self.autosave_path  # before a rename: a never-saved project's depends on it
        old_name, renamed = self._name, self._name_for(target)
        if renamed is not None:
            with self._lock:
                self._name = renamed
        saved_at = time.time()
        header, arrays, rev = self._frozen_state(saved_at, autosave=False)
        try:
            _write_folder(target, header, arrays, progress)
        except BaseException as err:
            with self._lock:
                self._name = old_name  # not saved: keep the old name too
            if isinstance(err, OSError):
                raise UserError(f"{target}: cannot save ({err.strerror or err})") from err
            raise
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
        if renamed is not None:
            self.name_changed.emit(renamed)
        self.saved.emit(target)
        return target

    def _name_for(self, target: Path) -> str | None:
        """The one naming rule (``project new`` and Save As alike): a project is named after its
        folder (without .vsproj) unless the user gave it another name. Saving to a new folder
        renames a project still called "untitled" or after its old folder; None: keep it."""
        stem = target.name.removesuffix(PROJECT_SUFFIX)
        if target == self._path or not stem or stem == self._name:
            return None
        old_stem = self._path.name.removesuffix(PROJECT_SUFFIX) if self._path else None
        if self._name == "untitled" or self._name == old_stem:
            return stem
        return None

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


def _manifest_stamp(folder: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime in ns) of project.json, or None: changes whenever a save replaces it."""
    try:
        st = (folder / MANIFEST_NAME).stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)
