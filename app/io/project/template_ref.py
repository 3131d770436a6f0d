"""Which head template a project uses: the project value ``template``.

The value is ``"builtin"`` (the built-in generic head, also when the value is absent) or a path
to a template file. A saved project stores the path relative to its own folder (POSIX
separators), so a project moved together with its template -- to another folder or machine --
still finds it; a path that has no relative form (another drive) stays absolute. Relative paths
are resolved against the project folder; an unsaved project keeps absolute paths.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

TEMPLATE_KEY = "template"
BUILTIN = "builtin"


def template_value(project) -> str:
    """The project's template value (``"builtin"`` when none is set)."""
    value = project.get_value(TEMPLATE_KEY, BUILTIN)
    return str(value) if value else BUILTIN


def resolve_template(value: str, project_folder: str | Path | None) -> str:
    """``"builtin"`` or the absolute path (as a string) that ``value`` names for a project in
    ``project_folder`` (None: not saved yet, relative paths then resolve against the current
    directory)."""
    if value == BUILTIN:
        return BUILTIN
    p = Path(value).expanduser()
    if not p.is_absolute():
        base = Path(project_folder) if project_folder is not None else Path.cwd()
        p = base / p
    return str(Path(os.path.normpath(p)))


def stored_template(value: str, old_folder: str | Path | None,
                    new_folder: str | Path) -> str:
    """The value to store when a project moves from ``old_folder`` (None: never saved) to
    ``new_folder``: the same file, as a path relative to ``new_folder`` where possible."""
    if value == BUILTIN:
        return BUILTIN
    absolute = resolve_template(value, old_folder)
    try:
        rel = os.path.relpath(absolute, os.path.abspath(new_folder))
    except ValueError:  # another drive (Windows): no relative form
        return absolute
    return PurePosixPath(*Path(rel).parts).as_posix()


def template_problem(project) -> str | None:
    """A one-line description of what is wrong with the project's template reference, or None
    (built-in, or the file exists)."""
    value = template_value(project)
    if value == BUILTIN:
        return None
    path = Path(resolve_template(value, project.path))
    if not path.is_file():
        return f"template file {path} (stored as {value!r}) does not exist"
    return None
