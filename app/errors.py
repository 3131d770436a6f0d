"""Errors shown to the user: one line that names the file (or field) and the problem."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


class UserError(Exception):
    """A problem with the user's input that the user can fix.

    The CLI prints ``str(err)`` on one line and exits with code 2; the GUI shows it in a dialog.
    """


class InputFileError(UserError):
    """A file that cannot be read as what it should be.

    ``InputFileError(path, "truncated: expected 4 columns, got 3", line=12)`` renders as
    ``path:12: truncated: expected 4 columns, got 3``.
    """

    def __init__(self, path: str | Path, problem: str, *, line: int | None = None,
                 field: str | None = None):
        self.path = Path(path)
        self.problem = problem
        self.line = line
        self.field = field
        where = str(self.path)
        if line is not None:
            where += f":{line}"
        if field is not None:
            where += f": field '{field}'"
        super().__init__(f"{where}: {problem}")


class Cancelled(Exception):
    """Raised inside long work when the user pressed cancel."""


def read_json_file(path: str | Path, *, missing: str = "no such file") -> Any:
    """Parse the JSON file ``path``; every failure is an :class:`InputFileError` naming it.

    ``missing`` is the problem reported when the file does not exist (say what the user needs).
    A file that is not UTF-8 text or not JSON gets "cannot read" / "invalid JSON" with the line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(path, missing) from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputFileError(path, f"cannot read ({err})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise InputFileError(path, f"invalid JSON: {err.msg}", line=err.lineno) from None
