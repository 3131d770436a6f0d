"""Where autosaves live and which of them can be recovered (part of the project document).

A saved project autosaves to ``name.vsproj.autosave/`` beside it; a never-saved one to
``$VISEME_STUDIO_AUTOSAVE_DIR`` or ``~/.local/share/viseme-studio/autosave/``.
:func:`find_recovery` says whether an autosave newer than its project exists;
:func:`list_autosaves` lists the autosaves of never-saved projects.
"""

from __future__ import annotations

import os
from pathlib import Path

from app.io.project.folder import PROJECT_SUFFIX, _peek_saved_at, _project_folder, autosave_path_for


def _user_autosave_root() -> Path:
    env = os.environ.get("VISEME_STUDIO_AUTOSAVE_DIR")
    if env:
        return Path(env)
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "viseme-studio" / "autosave"


def autosave_root() -> Path:
    """Per-user folder for autosaves of projects that were never saved."""
    return _user_autosave_root()


def _is_user_autosave(folder: Path) -> bool:
    root = _user_autosave_root()
    try:
        return folder.parent.resolve() == root.resolve()
    except OSError:  # pragma: no cover
        return False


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
