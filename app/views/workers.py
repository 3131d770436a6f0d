"""Long work off the GUI thread, with a progress dialog and a cancel button.

``run_with_progress(parent, title, fn, *args, on_done=..., on_error=...)`` runs
``fn(*args, progress=<ProgressFn>)`` in a worker thread. The ProgressFn updates a modal
``QProgressDialog``; pressing *Cancel* makes the next progress call raise
:class:`app.errors.Cancelled` inside the worker, so model code stops at its next checkpoint.
Results and errors come back on the GUI thread through Qt signals.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, Qt, QThread, Signal
from PySide6.QtWidgets import QProgressDialog, QWidget

from app.errors import Cancelled


class _Worker(QObject):
    progressed = Signal(float, str)
    finished = Signal(object)
    failed = Signal(object, str)
    cancelled = Signal()

    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict):
        super().__init__()
        self._fn = fn
        self._args = args
        self._kwargs = kwargs
        self._cancel = threading.Event()

    def cancel(self) -> None:
        self._cancel.set()

    def _progress(self, fraction: float, message: str = "") -> None:
        if self._cancel.is_set():
            raise Cancelled()
        self.progressed.emit(float(fraction), str(message))

    def run(self) -> None:
        try:
            result = self._fn(*self._args, progress=self._progress, **self._kwargs)
        except Cancelled:
            self.cancelled.emit()
        except Exception as err:  # noqa: BLE001 - reported to the user on the GUI thread
            self.failed.emit(err, traceback.format_exc())
        else:
            if self._cancel.is_set():
                self.cancelled.emit()
            else:
                self.finished.emit(result)


class Job(QObject):
    """One running piece of long work. Keep a reference until it finishes."""

    done = Signal(object)
    error = Signal(object, str)
    cancelled = Signal()

    def __init__(self, parent: QWidget | None, title: str, fn: Callable[..., Any], *args,
                 show_dialog: bool = True, **kwargs):
        super().__init__(parent)
        self.thread = QThread()
        self.worker = _Worker(fn, args, kwargs)
        self.worker.moveToThread(self.thread)
        self.thread.started.connect(self.worker.run)
        self.dialog: QProgressDialog | None = None
        if show_dialog:
            self.dialog = QProgressDialog(title, "Cancel", 0, 1000, parent)
            self.dialog.setWindowTitle(title)
            self.dialog.setWindowModality(Qt.WindowModal)
            self.dialog.setMinimumDuration(300)
            self.dialog.setAutoClose(False)
            self.dialog.setAutoReset(False)
            self.dialog.canceled.connect(self.cancel)
            self.dialog.setValue(0)
        self.worker.progressed.connect(self._on_progress)
        self.worker.finished.connect(self._on_finished)
        self.worker.failed.connect(self._on_failed)
        self.worker.cancelled.connect(self._on_cancelled)
        self.running = True

    def start(self) -> Job:
        self.thread.start()
        return self

    def cancel(self) -> None:
        self.worker.cancel()

    def _close(self) -> None:
        self.running = False
        if self.dialog is not None:
            self.dialog.canceled.disconnect(self.cancel)
            self.dialog.close()
        self.thread.quit()
        self.thread.wait()

    def _on_progress(self, fraction: float, message: str) -> None:
        if self.dialog is not None:
            if self.dialog.wasCanceled():
                self.cancel()
                return
            self.dialog.setValue(int(fraction * 1000))
            if message:
                self.dialog.setLabelText(message)

    def _on_finished(self, result: object) -> None:
        self._close()
        self.done.emit(result)

    def _on_failed(self, err: object, tb: str) -> None:
        self._close()
        self.error.emit(err, tb)

    def _on_cancelled(self) -> None:
        self._close()
        self.cancelled.emit()


def run_with_progress(parent: QWidget | None, title: str, fn: Callable[..., Any], *args,
                      on_done: Callable[[Any], None] | None = None,
                      on_error: Callable[[Exception, str], None] | None = None,
                      on_cancel: Callable[[], None] | None = None,
                      show_dialog: bool = True, **kwargs) -> Job:
    """Start ``fn(*args, progress=..., **kwargs)`` in a worker thread; returns the running Job."""
    job = Job(parent, title, fn, *args, show_dialog=show_dialog, **kwargs)
    if on_done is not None:
        job.done.connect(on_done)
    if on_error is not None:
        job.error.connect(on_error)
    if on_cancel is not None:
        job.cancelled.connect(on_cancel)
    return job.start()
