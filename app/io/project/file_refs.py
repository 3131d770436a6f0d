"""References from a project to files outside it (a take folder, a scan), kept movable.

A reference is a JSON object ``{"path": absolute path, "relative": path relative to the project
folder or null}``. It resolves to the relative path when the project has a folder and the file
is there (the project and its files moved together), else to the absolute path (the project was
saved elsewhere and the files stayed). :func:`rebase_ref` gives the reference to store when the
project is saved into another folder.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath


def _relative(path: Path, folder: str | Path | None) -> str | None:
    if folder is None:
        return None
    try:
        rel = os.path.relpath(path, os.path.abspath(folder))
    except ValueError:          # another drive (Windows): no relative form
        return None
    return PurePosixPath(*Path(rel).parts).as_posix()


def file_ref(path: str | Path, project_folder: str | Path | None) -> dict:
    """The reference to store for ``path`` in a project in ``project_folder`` (None: unsaved)."""
    p = Path(os.path.normpath(Path(path).expanduser().absolute()))
    return {"path": str(p), "relative": _relative(p, project_folder)}


def check_ref(value) -> str | None:
    """None for a well-formed reference, else what is wrong (for value schemas)."""
    if not isinstance(value, dict) or not isinstance(value.get("path"), str) or \
            not value["path"] or len(value["path"]) > 4096:
        return "expected {path: the file's absolute path, relative: its path from the project}"
    rel = value.get("relative")
    if rel is not None and (not isinstance(rel, str) or len(rel) > 4096):
        return "field 'relative' must be a path or null"
    return None


def resolve_ref(ref: dict, project_folder: str | Path | None) -> Path:
    """Where the referenced file is: beside the project when it is there, else the absolute
    path (which may not exist: the caller says so, naming it)."""
    rel = ref.get("relative")
    if rel and project_folder is not None:
        p = Path(os.path.normpath(Path(project_folder) / rel))
        if p.exists():
            return p
    return Path(ref["path"])


def rebase_ref(ref: dict, old_folder: str | Path | None, new_folder: str | Path) -> dict:
    """The reference to store when the project moves from ``old_folder`` to ``new_folder``."""
    return file_ref(resolve_ref(ref, old_folder), new_folder)
