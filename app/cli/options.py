"""Option types and blocks shared by the command groups, and the command line's progress bar.

Each group module (``app/cli/<group>.py``) builds its parsers from these, so that ``--project``,
``--library``, ``--small`` and ``--seed`` mean the same everywhere and read the same in ``--help``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.errors import UserError


def bounded(kind, lo, hi):
    """An argparse type: ``kind`` (int or float) within [lo, hi]; argparse reports the rest."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {'whole ' if kind is int else ''}"
                                             f"number, got {text!r:.40}") from None
        if not lo <= v <= hi:  # NaN fails too
            raise argparse.ArgumentTypeError(f"{text!r:.40} is outside {lo:g}..{hi:g}")
        return v
    parse.__name__ = kind.__name__
    return parse


SEED = bounded(int, 0, 2**63 - 1)


def cli_progress(prefix: str = ""):
    """A ProgressFn that draws a one-line progress bar on stderr (plain lines when not a tty)."""
    tty = sys.stderr.isatty()
    state = {"last": -1}

    def _progress(fraction: float, message: str = "") -> None:
        pct = int(round(fraction * 100))
        if tty:
            bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
            sys.stderr.write(f"\r{prefix}[{bar}] {pct:3d}% {message[:50]:<50}")
            if pct >= 100:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif pct // 10 != state["last"] // 10 or pct == 100:
            sys.stderr.write(f"{prefix}{pct:3d}% {message}\n")
        state["last"] = pct

    return _progress


# ------------------------------------------------------------------------ shared option blocks
def add_project_option(p, help: str, *, required: bool = False) -> None:
    """``--project P.vsproj`` with the group's own meaning in ``help``."""
    p.add_argument("--project", type=Path, metavar="P.vsproj", required=required, help=help)


def add_library_options(p, *, project: str | None = None, library: str = "a stored library folder",
                        small: str | None = None, ict: bool = False) -> None:
    """Where the reference library comes from: ``--project`` (when ``project`` gives its help),
    ``--library DIR``, ``--ict`` (the ICT Face Model population) and ``--small`` (the test
    library), each only where the group takes it."""
    if project is not None:
        add_project_option(p, project)
    p.add_argument("--library", type=Path, metavar="DIR", help=library)
    if ict:
        p.add_argument("--ict", action="store_true",
                       help="the ICT Face Model population (needs ../shared/data/ict-facekit)")
    if small is not None:
        p.add_argument("--small", action="store_true", help=small)


def open_project(args: argparse.Namespace, *, must_exist: bool = True):
    """The project named by ``--project`` (``.vsproj`` added), loaded once per command, or None
    without ``--project``. A missing folder is an error when ``must_exist``, else None."""
    from app.io.project.document import Project, with_suffix

    if not getattr(args, "project", None):
        return None
    path = with_suffix(args.project)
    if not path.exists():
        if must_exist:
            raise UserError(f"{path}: no such project")
        return None
    cached = getattr(args, "_project_obj", None)
    if cached is None:
        cached = args._project_obj = Project.load(path)
    return cached


def add_cluster_options(p) -> None:
    """Where a batch runs and what it redoes (``batch animate``, ``batch track``)."""
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running dask scheduler, e.g. tcp://render-host:8786 (started with "
                        "'dask scheduler'; workers with 'dask worker ADDRESS'); default: a "
                        "local cluster of one worker per core")
    p.add_argument("--workers", type=bounded(int, 1, 1024), metavar="N",
                   help="workers of the local cluster (default: one per core)")
    p.add_argument("--chunk", type=bounded(int, 1, 10000), metavar="K",
                   help="items sent to a worker as one task (default for animate: enough "
                        "for 8 tasks per worker, at most 32; for track 1): fewer round trips "
                        "for short items; a killed worker still costs only the item it was on")
    p.add_argument("--retry-failed", action="store_true",
                   help="run again the items that failed on a bad input that has not changed")
    p.add_argument("--redo", action="store_true",
                   help="run every item again, even those done and current")
