"""Errors shown to the user: one line that names the file (or field) and the problem."""

from __future__ import annotations

from pathlib import Path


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
