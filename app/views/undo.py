"""Bridge between the Qt-free command objects of :mod:`app.model.common.commands` and ``QUndoStack``.

Every user edit is a :class:`app.model.common.commands.Command`; the views push it through
:func:`push` so that Edit > Undo/Redo (and Ctrl+Z / Ctrl+Shift+Z) take one path. A live drag
pushes many commands that merge (``Command.merge_with``) into one undo step.
"""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand, QUndoStack

from app.model.common.commands import Command


class QtCommand(QUndoCommand):
    """A QUndoCommand that runs a model Command. The first ``redo`` is the command's ``do``."""

    def __init__(self, command: Command):
        super().__init__(command.text)
        self.command = command

    def redo(self) -> None:  # Qt calls redo() once when the command is pushed
        self.command.do()

    def undo(self) -> None:
        self.command.undo()

    def id(self) -> int:  # noqa: A003 - Qt API
        merge_id = self.command.int_merge_id()
        return -1 if merge_id is None else merge_id

    def mergeWith(self, other: QUndoCommand) -> bool:  # noqa: N802 - Qt API
        if not isinstance(other, QtCommand):
            return False
        if self.command.merge_with(other.command):
            self.setText(self.command.text)
            # a drag that came back to where it started leaves no undo step
            self.setObsolete(self.command.is_obsolete())
            return True
        return False


def push(stack: QUndoStack, command: Command) -> None:
    """Do ``command`` and record it on ``stack``."""
    stack.push(QtCommand(command))
