"""Command line of Viseme Studio.

``viseme-studio`` with no arguments opens the GUI; subcommands run the headless jobs and call the
same model code as the GUI. Every subcommand has ``--help``. A problem with the user's input prints
one line ``viseme-studio: error: <file>: <problem>`` on stderr and exits with code 2.

Adding a command group: a module ``app/cli/<group>.py`` with ``add_commands(sub)`` that adds its
parsers (options from :mod:`app.cli.options`) and sets ``func`` to a handler ``(args) -> int``;
list it in ``GROUPS``. Handlers import their heavy modules lazily so that ``--help`` stays fast
and headless jobs never load Qt.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from app import __version__
from app.errors import Cancelled, UserError

#: The command groups, in the order ``--help`` lists them.
GROUPS: tuple[str, ...] = ("app.cli.project", "app.cli.library", "app.cli.speech",
                           "app.cli.template", "app.cli.remesh", "app.cli.track",
                           "app.cli.face_space", "app.cli.viseme_space", "app.cli.animate",
                           "app.cli.batch")


def _cmd_gui(args: argparse.Namespace) -> int:
    from app.views.main_window import run_gui

    return run_gui(project=args.project, template=args.template)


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
    for name in GROUPS:
        importlib.import_module(name).add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as err:
        print(f"viseme-studio: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # an output path in a folder that cannot be written, a full disk ...
        from app.errors import one_line

        where = f"{err.filename}: " if err.filename else ""
        if isinstance(err, FileExistsError | NotADirectoryError) and err.filename \
                and Path(err.filename).is_file():
            problem = "is a file, so nothing can be written inside it: choose another path"
        else:
            problem = f"cannot read or write ({err.strerror or err})"
        print(one_line(f"viseme-studio: error: {where}{problem}"), file=sys.stderr)
        return 2
    except Cancelled:
        print("viseme-studio: cancelled", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\nviseme-studio: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
