"""Errors shown to the user: one line that names the file (or field) and the problem."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped, so that an error quoting a
    file name or a label from a hostile file still prints as one line."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() or ch == " " else
                   {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(ch, f"\\x{ord(ch):02x}"
                                                          if ord(ch) < 256 else f"\\u{ord(ch):04x}")
                   for ch in text)


#: The longest problem text an :class:`InputFileError` carries (characters).
MAX_PROBLEM_LEN = 400


class UserError(Exception):
    """A problem with the user's input that the user can fix.

    The CLI prints ``str(err)`` on one line and exits with code 2; the GUI shows it in a dialog.
    ``str()`` escapes line breaks and control characters (see :func:`one_line`).
    """

    def __str__(self) -> str:
        return one_line(super().__str__())


class InputFileError(UserError):
    """A file that cannot be read as what it should be.

    ``InputFileError(path, "truncated: expected 4 columns, got 3", line=12)`` renders as
    ``path:12: truncated: expected 4 columns, got 3``.
    """

    def __init__(self, path: str | Path, problem: str, *, line: int | None = None,
                 field: str | None = None):
        self.path = Path(path)
        if len(problem) > MAX_PROBLEM_LEN:  # a value quoted from a hostile file
            problem = problem[:MAX_PROBLEM_LEN] + "..."
        self.problem = problem
        self.line = line
        self.field = field
        where = str(self.path)
        if line is not None:
            where += f":{line}"
        if field is not None:
            if len(field) > 120:  # a key quoted from a hostile file
                field = field[:100] + "..."
            where += f": field '{field}'"
        super().__init__(f"{where}: {problem}")


class Cancelled(Exception):
    """Raised inside long work when the user pressed cancel."""


def read_json_file(path: str | Path, *, missing: str = "no such file") -> Any:
    """Parse the JSON file ``path``; every failure is an :class:`InputFileError` naming it.

    ``missing`` is the problem reported when the file does not exist (say what the user needs).
    A file that is not UTF-8 text or not JSON gets "not UTF-8" / "invalid JSON" with the line.
    Only regular files are read, with the size, nesting and number limits of
    :func:`app.guarded.read_json`.
    """
    from app.guarded import read_json

    return read_json(path, missing=missing)
