"""Undoable edits as command objects, free of Qt (MakeHuman's do/undo, without its globals).

Every user edit of a document is a :class:`Command` with ``do()`` and ``undo()``. The main
window wraps each one in a ``QUndoCommand`` (redo -> ``do``, undo -> ``undo``, mergeWith ->
``merge_with``); the CLI and the tests use :class:`CommandStack`, which behaves like
``QUndoStack`` (push runs ``do``, a new push drops the redo tail, merging never reaches into the
clean state, a merged no-op disappears).

``do`` and ``undo`` are idempotent: they *set* the state after / before the edit instead of
applying a difference, so calling ``do`` on a document that already shows the edit (a slider that
previewed it live) is harmless. A slider drag therefore becomes one undo step in either of two
ways: preview with ``document.set_value`` during the drag and push ``SetValue(doc, key, final,
old=value_at_press)`` on release, or push a ``SetValue(..., merge_id="slider-x")`` on every move;
consecutive commands with the same ``merge_id`` and key merge into one. A string merge id is
stored as a stable int (:func:`merge_number`), so ``int(command.merge_id)`` is always valid.

The document is anything with the store methods of :class:`app.io.project.document.Project`
(``kind``, ``get_value``, ``set_value``, ``get_array``, ``set_array``, ``delete``); see
:class:`Document`.
"""

from __future__ import annotations

import copy
import zlib
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

import numpy as np


class Document(Protocol):
    """What commands need from a document (``app.io.project.document.Project`` provides it)."""

    def kind(self, key: str) -> str | None: ...
    def get_value(self, key: str, default: Any = None) -> Any: ...
    def set_value(self, key: str, value: Any) -> None: ...
    def get_array(self, key: str) -> np.ndarray: ...
    def set_array(self, key: str, arr: Any) -> None: ...
    def delete(self, key: str) -> bool: ...


class _Absent:
    """Marks "the key did not exist" in a captured state."""

    def __repr__(self) -> str:
        return "ABSENT"


ABSENT = _Absent()
#: Default for ``old=``: read the current state from the document when the command is made.
CAPTURE = object()

Entry = tuple[str, Any] | _Absent  # ("value", data) | ("array", ndarray) | ABSENT


def capture_entry(doc: Document, key: str) -> Entry:
    """The current state of ``key``: ``("value", copy)``, ``("array", arr)`` or ABSENT."""
    kind = doc.kind(key)
    if kind == "value":
        return ("value", doc.get_value(key))
    if kind == "array":
        arr = np.array(doc.get_array(key), copy=True)
        arr.flags.writeable = False
        return ("array", arr)
    return ABSENT


def restore_entry(doc: Document, key: str, entry: Entry) -> None:
    """Make ``key`` hold ``entry`` (delete it for ABSENT)."""
    if entry is ABSENT:
        doc.delete(key)
    elif entry[0] == "value":
        doc.set_value(key, copy.deepcopy(entry[1]))
    else:
        doc.set_array(key, entry[1])


def _same_entry(a: Entry, b: Entry) -> bool:
    if a is ABSENT or b is ABSENT:
        return a is b
    if a[0] != b[0]:
        return False
    if a[0] == "array":
        x, y = a[1], b[1]
        return x.dtype.str == y.dtype.str and x.shape == y.shape and x.tobytes() == y.tobytes()
    return _same_data(a[1], b[1])


def _same_data(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_data(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same_data(x, y) for x, y in zip(a, b))
    return a == b


# ----------------------------------------------------------------------------------- commands
class Command:
    """One undoable edit. Subclasses implement ``do`` and ``undo`` (both idempotent)."""

    text: str = ""

    def do(self) -> None:
        raise NotImplementedError

    def undo(self) -> None:
        raise NotImplementedError

    def merge_with(self, other: Command) -> bool:
        """Absorb ``other`` (pushed right after this one, already done); True if merged."""
        return False

    def is_obsolete(self) -> bool:
        """True when the command changes nothing (a stack then drops it after a merge)."""
        return False

    def int_merge_id(self) -> int:
        """``merge_id`` as the int ``QUndoCommand.id()`` needs (-1: never merge)."""
        merge_id = getattr(self, "merge_id", None)
        return -1 if merge_id is None else int(merge_id)


def merge_number(merge_id: str | int | None) -> int | None:
    """A merge id as a non-negative int (what ``QUndoCommand.id()`` must return), or None.

    Ints >= 0 pass through; strings map to their CRC-32 (31 bits), which is the same in every
    process (unlike ``hash()``).
    """
    if merge_id is None:
        return None
    if isinstance(merge_id, int) and not isinstance(merge_id, bool):
        if merge_id < 0:
            raise ValueError(f"merge ids are >= 0 (or strings), not {merge_id}")
        return merge_id
    if isinstance(merge_id, str):
        return zlib.crc32(merge_id.encode("utf-8")) & 0x7FFFFFFF
    raise TypeError(f"a merge id is a str or an int, not {type(merge_id).__name__}")


class _SetEntry(Command):
    def __init__(self, doc: Document, key: str, new: Entry, old: Any, text: str,
                 merge_id: str | int | None) -> None:
        self.doc = doc
        self.key = key
        self.new = new
        self.old = capture_entry(doc, key) if old is CAPTURE else old
        self.text = text
        self.merge_id = merge_number(merge_id)  # always an int (or None): safe for int()

    def do(self) -> None:
        restore_entry(self.doc, self.key, self.new)

    def undo(self) -> None:
        restore_entry(self.doc, self.key, self.old)

    def merge_with(self, other: Command) -> bool:
        if (self.merge_id is None or not isinstance(other, _SetEntry)
                or other.merge_id != self.merge_id or other.key != self.key
                or other.doc is not self.doc):
            return False
        self.new = other.new
        return True

    def is_obsolete(self) -> bool:
        return _same_entry(self.old, self.new)


class SetValue(_SetEntry):
    """Set JSON data under ``key``; undo restores what was there (a value, an array, nothing).

    ``old``: the state to restore on undo, as a plain value (or ``ABSENT``); by default it is
    read from the document now. Pass it when the document already shows ``new`` (live preview).
    """

    def __init__(self, doc: Document, key: str, new: Any, *, old: Any = CAPTURE,
                 text: str | None = None, merge_id: str | int | None = None) -> None:
        if old is not CAPTURE and old is not ABSENT:
            old = ("value", copy.deepcopy(old))
        super().__init__(doc, key, ("value", copy.deepcopy(new)), old,
                         text or f"Set {key}", merge_id)


class SetArray(_SetEntry):
    """Set an array under ``key`` (a frozen copy is kept); undo restores the previous state.

    ``old``: an array (or ``ABSENT``) to restore on undo; by default read from the document.
    """

    def __init__(self, doc: Document, key: str, new: Any, *, old: Any = CAPTURE,
                 text: str | None = None, merge_id: str | int | None = None) -> None:
        if old is not CAPTURE and old is not ABSENT:
            old = ("array", _frozen(old))
        super().__init__(doc, key, ("array", _frozen(new)), old, text or f"Set {key}", merge_id)


class DeleteKey(_SetEntry):
    """Remove ``key``; undo puts back its value or array."""

    def __init__(self, doc: Document, key: str, *, text: str | None = None) -> None:
        super().__init__(doc, key, ABSENT, CAPTURE, text or f"Delete {key}", None)


class Macro(Command):
    """Several commands as one undo step: ``do`` in order, ``undo`` in reverse order."""

    def __init__(self, text: str, commands: Iterable[Command]) -> None:
        self.text = text
        self.commands: list[Command] = list(commands)

    def do(self) -> None:
        for c in self.commands:
            c.do()

    def undo(self) -> None:
        for c in reversed(self.commands):
            c.undo()

    def is_obsolete(self) -> bool:
        return all(c.is_obsolete() for c in self.commands)


class CallbackCommand(Command):
    """A command from two functions (for edits that are not key/value sets)."""

    def __init__(self, text: str, do: Callable[[], None], undo: Callable[[], None]) -> None:
        self.text = text
        self._do = do
        self._undo = undo

    def do(self) -> None:
        self._do()

    def undo(self) -> None:
        self._undo()


def _frozen(arr: Any) -> np.ndarray:
    a = np.array(arr, copy=True, order="C")
    a.flags.writeable = False
    return a


# ----------------------------------------------------------------------------------- stack
class CommandStack:
    """A linear undo history with a clean index, behaving like ``QUndoStack``.

    ``index`` is the number of commands currently applied; ``clean_index`` the index at the last
    save (``-1`` when the saved state is no longer reachable). Listeners in ``on_change`` are
    called with no argument after every push/undo/redo/clear, those in ``on_clean_changed`` with
    the new clean flag when it flips (hook ``project.set_dirty(not clean)`` there).
    """

    def __init__(self, limit: int = 0) -> None:
        self._commands: list[Command] = []
        self._index = 0
        self._clean_index = 0
        self.limit = int(limit)  # 0 = unlimited
        self.on_change: list[Callable[[], None]] = []
        self.on_clean_changed: list[Callable[[bool], None]] = []

    # ---------------------------------------------------------------- state
    @property
    def index(self) -> int:
        return self._index

    @property
    def clean_index(self) -> int:
        return self._clean_index

    def __len__(self) -> int:
        return len(self._commands)

    def command(self, i: int) -> Command:
        return self._commands[i]

    @property
    def commands(self) -> Sequence[Command]:
        return tuple(self._commands)

    def can_undo(self) -> bool:
        return self._index > 0

    def can_redo(self) -> bool:
        return self._index < len(self._commands)

    def undo_text(self) -> str:
        return self._commands[self._index - 1].text if self.can_undo() else ""

    def redo_text(self) -> str:
        return self._commands[self._index].text if self.can_redo() else ""

    def is_clean(self) -> bool:
        return self._index == self._clean_index

    # ---------------------------------------------------------------- operations
    def _notify(self, was_clean: bool) -> None:
        for fn in list(self.on_change):
            fn()
        clean = self.is_clean()
        if clean != was_clean:
            for fn in list(self.on_clean_changed):
                fn(clean)

    def push(self, cmd: Command) -> None:
        """Run ``cmd.do()`` and record it (merging into the top command when it agrees)."""
        was_clean = self.is_clean()
        cmd.do()
        if self._index < len(self._commands):
            del self._commands[self._index:]
            if self._clean_index > self._index:
                self._clean_index = -1  # the saved state was in the dropped redo tail
        top = self._commands[-1] if self._commands else None
        if top is not None and self._index != self._clean_index and top.merge_with(cmd):
            if top.is_obsolete():
                self._commands.pop()
                self._index -= 1
        else:
            self._commands.append(cmd)
            self._index += 1
            if self.limit and len(self._commands) > self.limit:
                drop = len(self._commands) - self.limit
                del self._commands[:drop]
                self._index -= drop
                self._clean_index = self._clean_index - drop if self._clean_index >= drop else -1
        self._notify(was_clean)

    def undo(self) -> bool:
        """Undo the last applied command; False when there is nothing to undo."""
        if not self.can_undo():
            return False
        was_clean = self.is_clean()
        self._commands[self._index - 1].undo()
        self._index -= 1
        self._notify(was_clean)
        return True

    def redo(self) -> bool:
        """Redo the next command; False when there is nothing to redo."""
        if not self.can_redo():
            return False
        was_clean = self.is_clean()
        self._commands[self._index].do()
        self._index += 1
        self._notify(was_clean)
        return True

    def set_index(self, index: int) -> None:
        """Undo or redo until ``index`` commands are applied."""
        if not 0 <= index <= len(self._commands):
            raise IndexError(f"undo index {index} outside 0..{len(self._commands)}")
        while self._index > index:
            self.undo()
        while self._index < index:
            self.redo()

    def set_clean(self) -> None:
        """Mark the current state as saved."""
        was_clean = self.is_clean()
        self._clean_index = self._index
        self._notify(was_clean)

    def clear(self) -> None:
        """Forget the history (the current state becomes the clean one)."""
        was_clean = self.is_clean()
        self._commands.clear()
        self._index = 0
        self._clean_index = 0
        self._notify(was_clean)
