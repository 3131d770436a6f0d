"""The ``library`` group: build, inspect and render the simulated capture studio's reference library."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli.options import SEED, add_library_options, cli_progress
from app.errors import UserError

# The "library" group. Its actions are registered in LIBRARY_ACTIONS: each entry is a function
# add(lsub) that adds one sub-subcommand to the group's subparsers. Part A (build, list, stats)
# is here; the capture commands (render, export-scan) register themselves the same way with
# @_library_action in their own section, and may use _add_library_location(parser) and
# _open_library(args) to find the library the user means.
LIBRARY_ACTIONS: list = []


def _library_action(fn):
    LIBRARY_ACTIONS.append(fn)
    return fn


def _add_library(sub) -> None:
    p = sub.add_parser("library", help="build and inspect the built-in reference library",
                       description="The reference library: a simulated capture studio (labelled "
                                   "faces, prompt sentences, articulatory ground truth). See "
                                   "docs/library.md.")
    lsub = p.add_subparsers(title="actions", metavar="ACTION", required=True)
    for add in LIBRARY_ACTIONS:
        add(lsub)


def _add_library_location(p) -> None:
    """--library DIR / --project P.vsproj: where a stored library is (default: the user's one)."""
    add_library_options(p, library="library folder (default: ~/.local/share/viseme-studio/library)",
                        project="read the library stored in this project instead")


def _open_library(args: argparse.Namespace):
    """The stored library named by --library / --project (built-in default location)."""
    from app.io import library_io

    if getattr(args, "project", None):
        from app.io.project.document import Project

        return library_io.load_library_from_project(Project.load(args.project))
    return library_io.load_library(args.library or library_io.default_library_dir())


@_library_action
def _add_library_build(lsub) -> None:
    b = lsub.add_parser("build", help="build the reference library and store it",
                        description="Build the population (faces, labels, styles) and prompts "
                                    "deterministically and store the compact document.")
    b.add_argument("--out", type=Path, metavar="DIR",
                   help="library folder to write (default: ~/.local/share/viseme-studio/library)")
    b.add_argument("--project", type=Path, metavar="P.vsproj",
                   help="store the library inside this project (saved) instead of a folder")
    b.add_argument("--small", action="store_true",
                   help="the small test variant: 4 persons, 2 short sentences")
    b.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    b.add_argument("--ict", action="store_true",
                   help="build on the ICT Face Model (needs ../shared/data/ict-facekit)")
    b.add_argument("--style-face-share", type=float, default=None, metavar="S",
                   help="share (0-1) of the speaking style that follows the face (default "
                        "0.5; 0: styles independent of the faces)")
    b.set_defaults(func=_cmd_library_build)


def _cmd_library_build(args: argparse.Namespace) -> int:
    import time

    from app.io import library_io

    progress = cli_progress("building ")
    t0 = time.perf_counter()
    share = {} if args.style_face_share is None else {"style_face_share": args.style_face_share}
    if share and not 0.0 <= args.style_face_share <= 1.0:
        raise UserError(f"--style-face-share must be between 0 and 1, not "
                        f"{args.style_face_share}")
    if args.ict:
        from app.datasets import dataset

        d = dataset("ict-facekit")
        if d is None:
            raise UserError("ict-facekit data not found: set VISEME_STUDIO_DATA or place "
                            "../shared/data/ict-facekit beside the checkout")
        lib = library_io.build_ict_library(d, small=args.small, seed=args.seed, progress=progress,
                                           **share)
    else:
        lib = library_io.build_default_library(small=args.small, seed=args.seed,
                                               progress=progress, **share)
    elapsed = time.perf_counter() - t0
    if args.project:
        from app.io.project.document import Project, with_suffix

        path = with_suffix(args.project)
        project = Project.load(path) if path.exists() else Project.new(path.stem)
        library_io.save_library_to_project(lib, project)
        where = project.save(path)
    else:
        where = library_io.save_library(lib, args.out or library_io.default_library_dir())
    print(f"built {len(lib.persons)} faces ({len(lib.references)} reference persons), "
          f"{len(lib.sentences)} sentences in {elapsed:.2f} s -> {where}")
    return 0


@_library_action
def _add_library_list(lsub) -> None:
    li = lsub.add_parser("list", help="list the persons and sentences of a stored library")
    _add_library_location(li)
    li.set_defaults(func=_cmd_library_list)


def _cmd_library_list(args: argparse.Namespace) -> int:
    from app.io.library_io import library_summary

    for line in library_summary(_open_library(args)):
        print(line)
    return 0


@_library_action
def _add_library_stats(lsub) -> None:
    st = lsub.add_parser("stats", help="measure build time, disk size and simulation speed",
                         description="Build the library from scratch (timed), save and reload "
                                     "it, derive one texture and simulate every sentence of one "
                                     "reference person; print the figures.")
    st.add_argument("--small", action="store_true", help="measure the small test variant")
    st.add_argument("--seed", type=SEED, default=0)
    st.add_argument("--all", action="store_true", dest="derive_all",
                    help="also derive every texture and every performance (timed)")
    st.set_defaults(func=_cmd_library_stats)


def _cmd_library_stats(args: argparse.Namespace) -> int:
    import os

    from app.io.library_io import measure_build

    m = measure_build(small=args.small, seed=args.seed, derive_all=args.derive_all)
    print(f"library ({'small' if args.small else 'default'}, seed {args.seed}, "
          f"{os.cpu_count()} cores):")
    print(f"  faces {m['faces']} ({m['reference_persons']} reference), sentences "
          f"{m['sentences']} ({m['speech_seconds_per_person']:.1f} s of speech per person)")
    print(f"  build time        {m['build_s']:.2f} s (target < 60 s)")
    print(f"  disk size         {m['disk_bytes'] / 1024:.1f} KiB (library.json)")
    print(f"  save / load       {m['save_s']:.3f} s / {m['load_s']:.2f} s")
    print(f"  one texture       {m['texture_s']:.2f} s ({m['texture_shape'][1]}x"
          f"{m['texture_shape'][0]})")
    print(f"  simulate speech   {m['simulate_s_per_person']:.2f} s for {m['frames_per_person']} "
          f"frames of one person ({m['simulate_ms_per_frame']:.2f} ms/frame)")
    if args.derive_all:
        print(f"  all textures      {m['all_textures_s']:.2f} s ({m['faces']} faces)")
        print(f"  all performances  {m['all_performances_s']:.2f} s ({m['n_performances']} "
              "readings)")
        print(f"  build + derive    {m['build_s'] + m['all_textures_s'] + m['all_performances_s']:.2f}"
              " s")
    return 0


# --------------------------------------------------------------------------------------- capture
# Part B of the reference library: the simulated capture studio (recordings with painted dots,
# cylindrical neutral scans). Actions of the "library" group, registered with @_library_action.
def _add_capture_source(p) -> None:
    _add_library_location(p)
    p.add_argument("--small", action="store_true",
                   help="use the small test library, built in memory (no stored library needed)")
    p.add_argument("--library-seed", type=SEED, default=0,
                   help="seed of the library built in memory (default 0)")


def _capture_library(args: argparse.Namespace):
    """The library to capture from: --small (built in memory), a stored one, or (when none is
    stored at the default place) the default library built in memory."""
    from app.io import library_io

    if args.small:
        return library_io.build_default_library(small=True, seed=args.library_seed)
    if args.library or args.project or library_io.library_file(
            library_io.default_library_dir()).exists():
        return _open_library(args)
    print("no stored library: building the default one in memory "
          "(store it with 'viseme-studio library build')", file=sys.stderr)
    return library_io.build_default_library(seed=args.library_seed)


def _pick_person(lib, person: str | None):
    if person is None:
        return lib.references[0]
    try:
        return lib.person(person)
    except KeyError as err:
        raise UserError(str(err).strip('"')) from None


def _capture_performance(lib, person_id: str, sentences: str | None, take: int,
                         min_seconds: float = 0.0):
    """One sentence, several (comma-separated, read one after the other), or as many of the
    library's sentences as needed to last ``min_seconds``."""
    from app.model.studio.library import simulate_performance
    from app.render.capture_sim import ConcatenatedPerformance

    if sentences:
        ids = [s.strip() for s in sentences.split(",") if s.strip()]
    else:
        ids, total = [], 0.0
        for s in lib.sentences:
            ids.append(s.id)
            total += s.duration
            if total >= min_seconds:
                break
    perfs = []
    for sid in ids:
        try:
            perfs.append(simulate_performance(lib, person_id, sid, seed=take))
        except KeyError as err:
            raise UserError(str(err).strip('"')) from None
    return perfs[0] if len(perfs) == 1 else ConcatenatedPerformance(perfs)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise UserError(f"--size: {w}x{h} is outside 32..4096 pixels")
    return w, h


@_library_action
def _add_library_render(lsub) -> None:
    r = lsub.add_parser("render", help="render a recording (frames, depth, dots, ground truth)",
                        description="Render a simulated 25 fps RGB-D recording of a reference "
                                    "person reading, with 116 painted dots, into a recording "
                                    "folder (docs/recording-format.md).")
    r.add_argument("--out", type=Path, required=True, metavar="DIR", help="recording folder")
    r.add_argument("--person", help="person id (default: the first reference person)")
    r.add_argument("--sentence", metavar="ID[,ID...]",
                   help="sentence id(s), read one after the other (default: the first)")
    r.add_argument("--seconds", type=float, default=0.0,
                   help="without --sentence: read as many sentences as needed to last this long")
    r.add_argument("--take", type=SEED, default=0, help="which take (token variation), default 0")
    r.add_argument("--seed", type=SEED, default=0, help="seed of the camera defects (default 0)")
    r.add_argument("--size", default="640x480", help="image size WIDTHxHEIGHT (default 640x480)")
    r.add_argument("--frames", type=int, help="render only the first N frames")
    r.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    r.add_argument("--strip", type=Path, metavar="PNG",
                   help="also save a strip of frames with dots (the README picture)")
    _add_capture_source(r)
    r.set_defaults(func=_cmd_library_render)


def _cmd_library_render(args: argparse.Namespace) -> int:
    from app.capture.recording import open_recording
    from app.render.capture_sim import render_capture, save_recording_strip

    size = _parse_size(args.size)
    if args.frames is not None and args.frames < 1:
        raise UserError(f"--frames: expected at least 1 frame, got {args.frames}")
    if not 0 <= args.seconds <= 3600:
        raise UserError(f"--seconds: expected a length of 0 to 3600 s, got {args.seconds}")
    lib = _capture_library(args)
    person = _pick_person(lib, args.person)
    perf = _capture_performance(lib, person.id, args.sentence, args.take, args.seconds)
    tmpl = lib.person_template(person.id)
    stats = render_capture(perf, tmpl, tmpl.texture, args.out, seed=args.seed, size=size,
                           n_frames=args.frames, overwrite=args.overwrite,
                           meta={"library_seed": lib.seed, "take": args.take},
                           progress=cli_progress("render "))
    print(f"{person.id} reading {perf.sentence_id}: {stats.summary()} -> {args.out}")
    if args.strip:
        print(f"strip -> {save_recording_strip(open_recording(args.out), args.strip)}")
    return 0


@_library_action
def _add_library_export_scan(lsub) -> None:
    e = lsub.add_parser("export-scan", help="export a person's cylindrical neutral scan",
                        description="Simulate a cylindrical scan (range + colour on an angle x "
                                    "height grid, with scanner noise and dropouts) of a person's "
                                    "neutral face; .npz file or a folder of range/texture PNGs.")
    e.add_argument("--out", type=Path, required=True,
                   help="NAME.scan.npz, or a folder for range.png + texture.png + scan.json")
    e.add_argument("--person", help="person id (default: the first reference person)")
    e.add_argument("--seed", type=SEED, default=0, help="seed of pose and scanner noise")
    e.add_argument("--angles", type=int, default=512,
                   help="columns over 360 degrees (16..8192, default 512)")
    e.add_argument("--height-step", type=float, default=1.0,
                   help="mm between rows (0.05..20, default 1.0)")
    e.add_argument("--clean", action="store_true", help="no noise, dropouts or pose offset")
    e.add_argument("--preview", type=Path, metavar="PNG", help="also save a preview picture")
    _add_capture_source(e)
    e.set_defaults(func=_cmd_library_export_scan)


def _cmd_library_export_scan(args: argparse.Namespace) -> int:
    import time

    from app.io.scans.cylindrical import save_scan, save_scan_preview
    from app.model.remesh.scan import ScanGrid, ScannerDefects, simulate_neutral_scan

    if not 16 <= args.angles <= 8192 or not 0.05 <= args.height_step <= 20:
        raise UserError("--angles must be within 16..8192 and --height-step within 0.05..20 mm")
    lib = _capture_library(args)
    person = _pick_person(lib, args.person)
    tmpl = lib.person_template(person.id)
    t0 = time.perf_counter()
    defects = None
    if args.clean:
        defects = ScannerDefects(noise_mm=0, stripe_mm=0, grazing_cos=0, cavity_dropout=0,
                                 cavity_noise_mm=0, dark_dropout=0, random_dropout=0,
                                 spike_rate=0, color_noise=0)
    scan = simulate_neutral_scan(tmpl, seed=args.seed, grid=ScanGrid(
        n_angles=args.angles, height_step=args.height_step), defects=defects,
        pose_jitter=not args.clean, source=f"reference library person {person.id}")
    scan.meta.update({"person": person.id, "library_seed": lib.seed})
    where = save_scan(scan, args.out)
    print(f"{person.id}: scan {scan.shape[1]} angles x {scan.shape[0]} heights, "
          f"{100 * scan.coverage():.1f}% with range data, {time.perf_counter() - t0:.2f} s "
          f"-> {where}")
    if args.preview:
        print(f"preview -> {save_scan_preview(scan, args.preview)}")
    return 0


@_library_action
def _add_library_capture_stats(lsub) -> None:
    c = lsub.add_parser("capture-stats", help="measure the capture studio (render time, hidden "
                                              "dots, scan)",
                        description="Render a recording of the first reference person lasting "
                                    "--seconds (several sentences read one after the other) into "
                                    "a temporary folder, and simulate one neutral scan; print "
                                    "render time and the share of dots hidden per frame.")
    c.add_argument("--seconds", type=float, default=10.0, help="recording length (default 10)")
    c.add_argument("--seed", type=SEED, default=0)
    c.add_argument("--size", default="640x480", help="image size (default 640x480)")
    _add_capture_source(c)
    c.set_defaults(func=_cmd_library_capture_stats)


def _cmd_library_capture_stats(args: argparse.Namespace) -> int:
    import os
    import tempfile
    import time

    from app.model.remesh.scan import simulate_neutral_scan
    from app.render.capture_sim import render_capture

    size = _parse_size(args.size)
    if not 0 < args.seconds <= 3600:
        raise UserError(f"--seconds: expected a recording length of 0 to 3600 s, got "
                        f"{args.seconds}")
    lib = _capture_library(args)
    person = lib.references[0]
    perf = _capture_performance(lib, person.id, None, 0, args.seconds)
    n = min(perf.n_frames, int(round(args.seconds * perf.fps)))
    tmpl = lib.person_template(person.id)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "rec"
        st = render_capture(perf, tmpl, tmpl.texture, out, seed=args.seed, size=size,
                            n_frames=n, progress=cli_progress("render "))
        disk = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        phones = [str(p) for p in perf.phones[:st.n_frames]]
    t0 = time.perf_counter()
    scan = simulate_neutral_scan(tmpl, seed=args.seed)
    t_scan = time.perf_counter() - t0
    h = st.hidden_share
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"capture studio ({os.cpu_count()} cores, load {load:.1f}), {person.id} reading "
          f"{perf.sentence_id}:")
    print(f"  recording         {st.n_frames} frames = {st.n_frames / perf.fps:.1f} s at "
          f"{perf.fps:g} fps, {size[0]}x{size[1]}, {disk / 2 ** 20:.1f} MiB")
    target = " (target < 60 s)" if abs(st.n_frames / perf.fps - 10.0) < 0.05 else ""
    print(f"  render time       {st.seconds:.1f} s{target}, "
          f"{1000 * st.seconds / st.n_frames:.0f} ms/frame, {st.subframes.mean():.2f} renders/frame")
    print(f"  hidden dots       mean {100 * h.mean():.1f}%, min {100 * h.min():.1f}%, "
          f"max {100 * h.max():.1f}% of 116 per frame")
    groups = {"p b m": {"P", "B", "M"}, "f v": {"F", "V"}, "o u w": {"OW", "UW", "UH", "W"},
              "other speech": None, "silence": {"SIL"}}
    named = set().union(*(g for g in groups.values() if g))
    parts = []
    for label, members in groups.items():
        sel = [i for i, p in enumerate(phones)
               if (p in members if members is not None else p not in named)]
        if sel:
            parts.append(f"{label} {100 * h[sel].mean():.1f}% ({len(sel)} frames)")
    print(f"  ... by phoneme    {', '.join(parts)}")
    print(f"  neutral scan      {t_scan:.2f} s, {scan.shape[1]}x{scan.shape[0]} samples, "
          f"{100 * scan.coverage():.1f}% with range data")
    return 0


# -------------------------------------------------------------------------------------- dynamics
@_library_action
def _add_library_dynamics(lsub) -> None:
    dy = lsub.add_parser(
        "dynamics", help="measure the speech dynamics against real articulography figures",
        description="Simulate every reference person reading every sentence at 100 and at 25 "
                    "frames/s, measure lip aperture, lip protrusion and jaw the way "
                    "articulography does, and print each figure beside real speech and its "
                    "target (see docs/library.md).")
    _add_capture_source(dy)
    dy.add_argument("--persons", metavar="IDS", help="comma-separated person ids (default: "
                    "every reference person)")
    dy.add_argument("--sentences", metavar="IDS", help="comma-separated sentence ids "
                    "(default: every sentence)")
    dy.add_argument("--take", type=int, default=0, help="take (seed) of the readings")
    dy.set_defaults(func=_cmd_library_dynamics)


def _cmd_library_dynamics(args: argparse.Namespace) -> int:
    import time

    from app.model.studio.dynamics import measure_library, report_lines

    lib = _capture_library(args)
    persons = [p.strip() for p in args.persons.split(",")] if args.persons else None
    sentences = [s.strip() for s in args.sentences.split(",")] if args.sentences else None
    try:
        for pid in persons or []:
            lib.person(pid)
        for sid in sentences or []:
            lib.sentence(sid)
    except KeyError as err:
        raise UserError(str(err.args[0])) from None
    t0 = time.perf_counter()
    figs = measure_library(lib, persons=persons, sentences=sentences, seed=args.take,
                           progress=cli_progress("simulating "))
    n_p = len(persons or lib.references)
    n_s = len(sentences or lib.sentences)
    print(f"speech dynamics of {n_p} persons x {n_s} sentences (take {args.take}, style face "
          f"share {lib.meta.get('style_face_share', 'n/a')}), {time.perf_counter() - t0:.1f} s")
    for line in report_lines(figs):
        print(line)
    return 0


def add_commands(sub) -> None:
    _add_library(sub)
