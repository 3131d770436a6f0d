"""The ``project`` group: create, inspect and recover project folders (.vsproj)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.options import cli_progress
from app.errors import UserError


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
    from app.io.project.document import PROJECT_SUFFIX, Project, with_suffix

    path = with_suffix(args.path)
    if path.exists():
        raise UserError(f"{path}: already exists; choose another name")
    name = args.name if args.name is not None else path.name.removesuffix(PROJECT_SUFFIX)
    if not name.strip():
        raise UserError(f"--name: a project name must not be empty or blank, not {name!r}")
    project = Project.new(name)
    print(f"created {project.save(path)}")
    return 0


def _cmd_project_info(args: argparse.Namespace) -> int:
    from app.io.project.document import Project, describe, find_recovery

    project = Project.load(args.path, progress=cli_progress("loading "))
    for line in describe(project):
        print(line)
    recovery = find_recovery(project.path)
    print(f"recovery: {recovery} (newer autosave; run 'viseme-studio project recover')"
          if recovery else "recovery: none")
    from app.io.project.template_ref import template_problem

    problem = template_problem(project)
    if problem:
        print(f"valid: no: {problem}")
        return 1
    print("valid: yes")
    return 0


def _cmd_project_recover(args: argparse.Namespace) -> int:
    from app.io.project.document import Project, list_autosaves

    if args.list:
        autosaves = list_autosaves()
        for p in autosaves:
            print(p)
        if not autosaves:
            print("no autosaves of unsaved projects")
        return 0
    if args.path is None:
        raise UserError("project recover: give a project folder or an autosave folder (or --list)")
    project = Project.recover(args.path, progress=cli_progress("recovering "))
    out = args.out or project.path
    if out is None:
        raise UserError(f"{args.path}: autosave of a project never saved: give --out NAME.vsproj")
    saved = project.save(out)
    print(f"recovered {len(project.keys())} entries into {saved}")
    return 0


def add_commands(sub) -> None:
    _add_project(sub)
