"""Progress reporting and cancellation for long work, shared by the GUI workers and the CLI.

A long function takes ``progress: ProgressFn | None``; it calls ``progress(fraction, message)``
with ``fraction`` in [0, 1]. The callback may raise :class:`app.errors.Cancelled` to stop the work
(the GUI's cancel button does exactly that), so long functions must call it regularly and must not
leave half-written results behind when it raises.
"""

from __future__ import annotations

from collections.abc import Callable

ProgressFn = Callable[[float, str], None]


def report(progress: ProgressFn | None, fraction: float, message: str = "") -> None:
    """Call ``progress`` if given (clamping ``fraction`` to [0, 1])."""
    if progress is not None:
        progress(min(1.0, max(0.0, float(fraction))), message)


def sub_progress(progress: ProgressFn | None, start: float, stop: float) -> ProgressFn | None:
    """A callback that maps [0, 1] into [start, stop] of ``progress`` (for nested stages)."""
    if progress is None:
        return None

    def _sub(fraction: float, message: str = "") -> None:
        progress(start + (stop - start) * min(1.0, max(0.0, fraction)), message)

    return _sub
