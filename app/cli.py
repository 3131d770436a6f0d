"""Command line of Viseme Studio.

``viseme-studio`` with no arguments opens the GUI; subcommands run the headless jobs and call the
same model code as the GUI. Every subcommand has ``--help``. A problem with the user's input prints
one line ``viseme-studio: error: <file>: <problem>`` on stderr and exits with code 2.

Adding a command: write ``_add_<name>(sub)`` that registers the parser and sets ``func`` to a
handler ``_cmd_<name>(args) -> int``, and list it in ``_COMMANDS``. Handlers import their heavy
modules lazily so that ``--help`` stays fast and headless jobs never load Qt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app import __version__
from app.errors import Cancelled, UserError


def _cli_progress(prefix: str = ""):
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


# --------------------------------------------------------------------------------------- registry
_COMMANDS: list = []


def _register(fn):
    _COMMANDS.append(fn)
    return fn


# --------------------------------------------------------------------------------------- gui
def _cmd_gui(args: argparse.Namespace) -> int:
    from app.views.main_window import run_gui

    return run_gui(project=args.project, template=args.template)


# Each stage adds its commands above this line, in a section of its own:
#   @_register
#   def _add_<name>(sub): p = sub.add_parser(...); p.set_defaults(func=_cmd_<name>)
# --------------------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="viseme-studio",
        description="Realistic 3D speech animation of faces. Without a command: open the GUI.",
    )
    parser.add_argument("--version", action="version", version=f"viseme-studio {__version__}")
    parser.add_argument("--project", type=Path, help="project folder (name.vsproj) to open in the GUI")
    parser.add_argument("--template", type=Path, help="template file to show in the GUI")
    parser.set_defaults(func=_cmd_gui)
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    gui = sub.add_parser("gui", help="open the main window (the default)")
    gui.add_argument("--project", type=Path, help="project folder (name.vsproj) to open")
    gui.add_argument("--template", type=Path, help="template file to show")
    gui.set_defaults(func=_cmd_gui)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as err:
        print(f"viseme-studio: error: {err}", file=sys.stderr)
        return 2
    except Cancelled:
        print("viseme-studio: cancelled", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nviseme-studio: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
