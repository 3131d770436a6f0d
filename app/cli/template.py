"""The ``render-template`` command: the head template rendered off screen to PNG files."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from app.cli.options import bounded
from app.errors import UserError


def _add_render_template(sub) -> None:
    p = sub.add_parser(
        "render-template",
        help="render the head template (front and three-quarter views) to PNG files, headless",
        description="Render a head template off screen with its parts: OUT.png becomes "
                    "OUT_front.png, OUT_three_quarter.png ... Prints the written paths.")
    p.add_argument("--out", type=Path, required=True, help="output PNG path (a stem per view)")
    p.add_argument("--template", type=Path, default=None,
                   help="template file (.npz; also the ICT Face Model npz); default: built-in")
    p.add_argument("--jaw-open", type=float, default=0.0, metavar="DEG",
                   help="open the jaw by this many degrees")
    p.add_argument("--views", default="front,three_quarter",
                   help="comma-separated views: front, three_quarter, side, right, back, top, below, "
                        "below_front")
    p.add_argument("--size", type=bounded(int, 16, 8192), nargs=2, default=(800, 800),
                   metavar=("W", "H"), help="image size in pixels (16..8192 each)")
    p.add_argument("--no-texture", action="store_true", help="plain skin colour")
    p.add_argument("--feature-points", action="store_true", help="draw the MPEG-4 FPs")
    p.add_argument("--labels", action="store_true", help="label the FPs (with --feature-points)")
    p.add_argument("--wireframe", action="store_true", help="show mesh edges")
    p.set_defaults(func=_cmd_render_template)


def _cmd_render_template(args: argparse.Namespace) -> int:

    from app.io.template_io import load_builtin_template, load_template

    if args.template is None:
        t = load_builtin_template()
    else:
        from app.io.ict import is_ict_file, load_ict_template

        path = args.template
        if path.is_file() and is_ict_file(path):
            t = load_ict_template(path)
        else:
            t = load_template(path)
    from app.render.head import VIEWS, render_template_png

    views = tuple(v.strip() for v in args.views.split(",") if v.strip())
    bad = [v for v in views if v not in VIEWS]
    if bad or not views:
        raise UserError(f"--views: unknown view {bad[0] if bad else ''!r}; choose from "
                        f"{', '.join(VIEWS)}")
    if not -30.0 <= args.jaw_open <= 60.0:
        raise UserError(f"--jaw-open: {args.jaw_open} degrees is outside -30..60")
    paths = render_template_png(t, args.out, views=views, jaw_angle=math.radians(args.jaw_open),
                                size=tuple(args.size), show_texture=not args.no_texture,
                                feature_points=args.feature_points, labels=args.labels,
                                wireframe=args.wireframe)
    for p in paths:
        print(p)
    return 0


def add_commands(sub) -> None:
    _add_render_template(sub)
