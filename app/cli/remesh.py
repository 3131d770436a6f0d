"""``viseme-studio remesh``: fit the head template to a scan (cylindrical scan or head mesh).

Prints the landmarks with their confidences and errors and the fit's figures; writes the fitted
head as a character in a project (``--out NAME.vsproj``) or as a template file (``--out
FILE.npz``). ``--landmarks FILE`` fixes any subset of the feature points (JSON: FP name ->
[x, y, z] in the scan's millimetres).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.errors import InputFileError, UserError


def add_commands(sub) -> None:
    p = sub.add_parser("remesh", help="fit the head template to a 3D scan",
                       description="Fit the head template to a cylindrical scan (.scan.npz or a "
                                   "range/texture folder) or a head mesh (OBJ, PLY, glTF/GLB; "
                                   "units and up axis detected unless given). Prints the "
                                   "landmarks (confidence, error) and the fit figures.")
    p.add_argument("scan", type=Path, help="scan file or folder, or a mesh")
    p.add_argument("--out", type=Path, required=True,
                   help="NAME.vsproj (store as a character) or FILE.npz (a template file)")
    p.add_argument("--name", help="character name (default: the scan's file name)")
    p.add_argument("--landmarks", type=Path, metavar="JSON",
                   help="feature points to fix: {\"9.3\": [x, y, z], ...} in scan mm")
    p.add_argument("--unit", choices=["m", "cm", "mm", "in"], help="mesh units (default: guess)")
    p.add_argument("--up", choices=["+x", "-x", "+y", "-y", "+z", "-z"],
                   help="mesh axis that points up (default: guess)")
    p.add_argument("--forward", choices=["+x", "-x", "+y", "-y", "+z", "-z"],
                   help="mesh axis the face looks along (default: guess)")
    p.add_argument("--template", type=Path, help="template file (default: the built-in head)")
    p.add_argument("--report", type=Path, metavar="JSON", help="also write the figures as JSON")
    p.set_defaults(func=_cmd_remesh)


def read_landmarks_file(path: Path, fp_names) -> dict:
    """FP name -> (3,) list from a JSON file; unknown names and bad values are errors."""
    from app.errors import read_json_file

    doc = read_json_file(path)
    if not isinstance(doc, dict):
        raise InputFileError(path, "expected a JSON object {FP name: [x, y, z]}")
    out = {}
    for k, v in doc.items():
        if k not in fp_names:
            raise InputFileError(path, f"unknown feature point (the template has "
                                       f"{len(fp_names)} named points, e.g. 9.3, 3.5)", field=k)
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in v)):
            raise InputFileError(path, "expected three numbers [x, y, z] in mm", field=k)
        out[k] = [float(c) for c in v]
    return out


def _cmd_remesh(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from app.cli.options import cli_progress
    from app.io.scans.load import coverage_report, load_any_scan
    from app.io.template_io import load_builtin_template, load_template
    from app.model.remesh.features import FEATURE_NAMES
    from app.model.remesh.fit import RemeshSession, landmarks_off_scan

    tmpl = load_template(args.template) if args.template else load_builtin_template()
    t0 = time.perf_counter()
    scan, guess = load_any_scan(args.scan, unit=args.unit, up=args.up, forward=args.forward)
    t_load = time.perf_counter() - t0
    if guess is not None:
        print(f"mesh: {guess.describe()}")
        for n in guess.notes:
            print(f"  note: {n}")
    cov = coverage_report(scan)
    print(f"scan: {scan.shape[1]} angles x {scan.shape[0]} heights; {cov['message']}")
    overrides = {}
    if args.landmarks:
        overrides = read_landmarks_file(args.landmarks, tmpl.feature_points)
        off = landmarks_off_scan(scan, overrides)
        if off:
            raise InputFileError(args.landmarks, "lies off the scan surface by "
                                 + ", ".join(f"{k}: {d:.1f} mm" for k, d in off.items()),
                                 field=next(iter(off)))
    progress = cli_progress("remesh ")
    t1 = time.perf_counter()
    try:
        session = RemeshSession(tmpl, scan, progress=progress)
        res = session.fit({k: np.array(v) for k, v in overrides.items()}, progress=progress,
                          texture=True)
    except ValueError as err:
        raise UserError(f"{args.scan}: {err}") from None
    t_fit = time.perf_counter() - t1
    print(f"{'landmark':<8} {'what':<30} {'cue':<10} {'confidence':>10} {'error mm':>9}")
    for k in sorted(res.landmarks, key=lambda n: [int(x) for x in n.split(".")]):
        f = res.landmarks[k]
        print(f"{k:<8} {FEATURE_NAMES.get(k, ''):<30} {f.cue:<10} {f.confidence:>10.2f} "
              f"{res.landmark_error.get(k, 0.0):>9.2f}")
    for w in res.warnings:
        print(f"warning: {w}")
    summ = res.summary()
    print(f"fit: {100 * summ['projected_share']:.0f}% of the skin on the scan surface, mean "
          f"distance to the scan before projection {summ['mean_surface_distance_mm']:.2f} mm; "
          f"load {t_load:.2f} s, fit {t_fit:.2f} s")
    name = args.name or args.scan.name.split(".")[0] or "scan"
    out = args.out
    if out.suffix.lower() == ".npz":
        from app.io.template_io import save_template

        save_template(res.character_template(tmpl, name=f"{tmpl.name}:{name}"), out)
        print(f"fitted head -> {out}")
    else:
        from app.io.project.characters import save_character
        from app.io.project.document import Project
        from app.model.remesh.fit import fit_character

        project = Project.load(out) if (out / "project.json").exists() or (
            out.with_suffix(".vsproj") / "project.json").exists() else Project.new(out.stem)
        try:
            character = fit_character(res, tmpl, name, source=str(args.scan))
        except ValueError as err:
            raise UserError(str(err)) from None
        save_character(project, character)
        where = project.save(out)
        print(f"character {name!r} -> {where}")
    if args.report:
        from app.io.atomic import atomic_write_text

        summ["coverage"] = cov
        summ["time_s"] = {"load": t_load, "fit": t_fit}
        atomic_write_text(args.report, json.dumps(summ, indent=1) + "\n")
    return 0
