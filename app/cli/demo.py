"""``viseme-studio demo --out DIR``: the whole pipeline on a new face, end to end (see
:mod:`app.demo.run`)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_commands(sub) -> None:
    p = sub.add_parser("demo", help="the whole pipeline on a new face: report, video, project",
                       description="Scan a face the reference library holds apart, fit the "
                                   "template to it, project it into Face Space, render and "
                                   "track the reference persons' takes, build Viseme Space "
                                   "from the tracked dots, personalise the new face's visemes, "
                                   "make it speak a sentence given as text and export MP4 and "
                                   "GLB; write DIR/report.html (self-contained), report.md and "
                                   "DIR/demo.vsproj. Rerunning reuses the stages already done.")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--quick", action="store_true",
                   help="the reduced run (2 takes, a coarser scan, a smaller video; about a "
                        "minute on an idle 2-core machine)")
    p.add_argument("--face", metavar="ID",
                   help="the new face: a library face that is not a reference person "
                        "(default: the built-in default face)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from app.cli.options import cli_progress
    from app.demo.run import run_demo

    def log(msg: str) -> None:
        print(msg, flush=True)

    s = run_demo(args.out, quick=args.quick, face=args.face, log=log,
                 progress_factory=lambda name: cli_progress(f"{name} "))
    print(f"demo: {s['total_s']:.0f} s (load {', '.join(map(str, s['load_end']))}) -> "
          f"{args.out / 'report.html'}, {args.out / 'demo.vsproj'}")
    return 0
