"""Long work runs off the GUI thread, reports progress, and can be cancelled."""

from __future__ import annotations

import threading
import time

from app.model.common.progress import report
from app.views.workers import run_with_progress


def _work(n, *, progress=None):
    main = threading.main_thread()
    assert threading.current_thread() is not main, "work must not run on the GUI thread"
    for i in range(n):
        time.sleep(0.01)
        report(progress, (i + 1) / n, f"step {i + 1}")
    return n * 2


def test_job_runs_in_thread_and_reports(qtbot):
    seen, results = [], []
    job = run_with_progress(None, "Test", _work, 20, on_done=results.append, show_dialog=True)
    job.worker.progressed.connect(lambda f, m: seen.append(f))
    qtbot.waitUntil(lambda: not job.running, timeout=10_000)
    assert results == [40]
    assert seen and seen[-1] == 1.0


def test_job_cancel_stops_the_work(qtbot):
    results, cancelled = [], []
    job = run_with_progress(None, "Test", _work, 10_000, on_done=results.append,
                            on_cancel=lambda: cancelled.append(True))
    qtbot.wait(100)
    job.dialog.canceled.emit()  # what the Cancel button does
    qtbot.waitUntil(lambda: not job.running, timeout=10_000)
    assert cancelled == [True] and results == []


def test_job_error_reaches_gui_thread(qtbot):
    errors = []

    def _bad(*, progress=None):
        raise ValueError("broken input")

    job = run_with_progress(None, "Test", _bad, on_error=lambda e, tb: errors.append(e),
                            show_dialog=False)
    qtbot.waitUntil(lambda: not job.running, timeout=10_000)
    assert len(errors) == 1 and "broken input" in str(errors[0])
