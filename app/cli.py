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


# --------------------------------------------------------------------------------------- project
@_register
def _add_project(sub) -> None:
    p = sub.add_parser("project", help="create, inspect and recover project folders (.vsproj)",
                       description="Project documents: a folder name.vsproj holding project.json "
                                   "and .npz arrays (see docs/project-format.md).")
    psub = p.add_subparsers(title="actions", metavar="ACTION", required=True)
    new = psub.add_parser("new", help="create an empty project folder")
    new.add_argument("path", type=Path, help="NAME.vsproj to create (.vsproj is appended if missing)")
    new.add_argument("--name", help="document name (default: the folder name without .vsproj)")
    new.set_defaults(func=_cmd_project_new)
    info = psub.add_parser("info", help="validate a project and print its contents")
    info.add_argument("path", type=Path, help="project folder (or its project.json)")
    info.set_defaults(func=_cmd_project_info)
    rec = psub.add_parser("recover", help="save the autosave of a crashed session as the project",
                          description="Load the autosave newer than PATH (PATH.autosave), or an "
                                      "autosave folder given directly, and save it to --out "
                                      "(default: PATH itself). With --list: show the autosaves "
                                      "of never-saved projects.")
    rec.add_argument("path", type=Path, nargs="?", help="project folder or autosave folder")
    rec.add_argument("--out", type=Path, help="save the recovered project here instead")
    rec.add_argument("--list", action="store_true",
                     help="list autosaves of projects that were never saved")
    rec.set_defaults(func=_cmd_project_recover)


def _cmd_project_new(args: argparse.Namespace) -> int:
    from app.io.project import PROJECT_SUFFIX, Project, with_suffix

    path = with_suffix(args.path)
    if path.exists():
        raise UserError(f"{path}: already exists; choose another name")
    project = Project.new(args.name or path.name.removesuffix(PROJECT_SUFFIX))
    print(f"created {project.save(path)}")
    return 0


def _cmd_project_info(args: argparse.Namespace) -> int:
    from app.io.project import Project, describe, find_recovery

    project = Project.load(args.path, progress=_cli_progress("loading "))
    for line in describe(project):
        print(line)
    recovery = find_recovery(project.path)
    print(f"recovery: {recovery} (newer autosave; run 'viseme-studio project recover')"
          if recovery else "recovery: none")
    print("valid: yes")
    return 0


def _cmd_project_recover(args: argparse.Namespace) -> int:
    from app.io.project import Project, list_autosaves

    if args.list:
        autosaves = list_autosaves()
        for p in autosaves:
            print(p)
        if not autosaves:
            print("no autosaves of unsaved projects")
        return 0
    if args.path is None:
        raise UserError("project recover: give a project folder or an autosave folder (or --list)")
    project = Project.recover(args.path, progress=_cli_progress("recovering "))
    out = args.out or project.path
    if out is None:
        raise UserError(f"{args.path}: autosave of a project never saved: give --out NAME.vsproj")
    saved = project.save(out)
    print(f"recovered {len(project.keys())} entries into {saved}")
    return 0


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
