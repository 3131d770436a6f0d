"""``viseme-studio track``: detect, assign and track the painted dots of a take, write markers.

Calls the same model code as the Track tab (:mod:`app.capture.pipeline`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.errors import UserError


def add_track_options(p) -> None:
    """The options of one take's tracking (``track`` and ``batch track`` share them)."""
    p.add_argument("--layout", type=Path, help="dot layout (dots.json) when the recording has "
                                               "no groundtruth.npz naming its dots")
    p.add_argument("--start", type=int, default=0, help="start frame, face neutral (default 0)")
    p.add_argument("--frames", type=int, help="track only this many frames")
    p.add_argument("--fill", choices=("relational", "spline", "linear", "none"),
                   default="relational", help="gap filling (default relational)")
    p.add_argument("--max-gap", type=int, default=50, help="longest gap to fill, frames")
    p.add_argument("--no-neighbours", action="store_true",
                   help="switch off the neighbour prediction of lost dots")
    p.add_argument("--no-repair", action="store_true",
                   help="flag doubtful identities (state 4) but do not re-assign them")
    p.add_argument("--no-check", action="store_true",
                   help="switch off the identity check (no doubtful flags, no repair)")
    p.add_argument("--dot-radius", type=float, default=3.5, help="dot radius in the image, px")
    p.add_argument("--head-frame", action="store_true",
                   help="write the dots with the rigid head motion removed")


def add_commands(sub) -> None:
    p = sub.add_parser("track", help="track the painted dots of a recording and write C3D/CSV",
                       description="Find the painted dots in the start frame, give each its "
                                   "identity from the dot layout, track them through the take "
                                   "(Lucas-Kanade with forward-backward and appearance checks; "
                                   "lost dots predicted from their neighbours), lift them to 3D "
                                   "through the depth frames, fill gaps and write labelled "
                                   "marker trajectories. Prints the share of samples per state "
                                   "and, for simulated takes, the error against the truth.")
    p.add_argument("recording", type=Path, help="recording folder or video file")
    p.add_argument("--out", type=Path, required=True,
                   help="marker file to write: .c3d or .csv (3D, mm, camera frame); a video "
                        "without depth is tracked in 2D and written as .csv (pixels)")
    add_track_options(p)
    p.set_defaults(func=_cmd_track)
    f = sub.add_parser("fill-gaps", help="fill the gaps of marker trajectories (C3D or CSV)",
                       description="Read labelled 3D marker trajectories (C3D, CSV, or an "
                                   "AnimFace .npz with positions_cm), fill every gap up to "
                                   "--max-gap frames and write C3D or CSV; filled samples are "
                                   "marked (C3D residual 0, CSV flag 3).")
    f.add_argument("markers", type=Path, help=".c3d, .csv or AnimFace .npz")
    f.add_argument("--out", type=Path, required=True, help=".c3d or .csv to write")
    f.add_argument("--method", choices=("relational", "spline", "cubic", "linear"),
                   default="relational", help="gap filling (default relational)")
    f.add_argument("--max-gap", type=int, default=120, help="longest gap to fill, frames")
    f.set_defaults(func=_cmd_fill_gaps)


def track_item(args: argparse.Namespace, template=None, *, progress=None):
    """The work of one ``track``: ``args.recording`` -> the markers at ``args.out``.
    ``template``: the built-in head template already loaded (a batch sends it to each worker
    once); None loads it. ``progress``: a ProgressFn or None. Returns (TrackResult, source,
    seconds). ``viseme-studio track`` and ``viseme-studio batch track`` both call this."""
    import time

    from app.capture.frames import open_source
    from app.capture.pipeline import run_tracking
    from app.capture.track import TrackerSettings
    from app.io.markers import MarkerSet, write_c3d, write_csv

    suffix = args.out.suffix.lower()
    if suffix not in (".c3d", ".csv"):
        raise UserError(f"{args.out}: the output must end in .c3d or .csv")
    src = open_source(args.recording)
    flat = not (src.has_depth and src.camera is not None)
    if flat and suffix == ".c3d":
        raise UserError(f"{args.recording}: no depth frames, so the dots can only be tracked in "
                        f"2D (pixels); write them with --out FILE.csv (lifting them to 3D needs "
                        f"registered depth frames or a second camera view)")
    layout = None
    if args.layout is not None:
        from app.model.head.dot_layout import load_dot_layout
        layout = load_dot_layout(args.layout)
    if not 0 <= args.start < src.n_frames:
        raise UserError(f"--start {args.start}: the take has frames 0..{src.n_frames - 1}")
    stop = None if args.frames is None else args.start + max(2, args.frames)
    st = TrackerSettings(neighbours=not args.no_neighbours, radius_px=args.dot_radius,
                         check=not args.no_check, repair=not (args.no_check or args.no_repair))
    t0 = time.perf_counter()
    if template is None:
        from app.io.template_io import load_builtin_template

        template = load_builtin_template()
    res = run_tracking(src, template=template, settings=st, start=args.start, stop=stop,
                       fill=None if args.fill == "none" else args.fill, max_gap=args.max_gap,
                       layout=layout, progress=progress)
    dt = time.perf_counter() - t0
    if flat:
        from app.io.markers import write_csv_2d

        write_csv_2d(list(res.names), res.tracks.positions, res.tracks.flags, src.fps, args.out)
    else:
        pts = res.points_head if args.head_frame else res.points_cam
        ms = MarkerSet(list(res.names), pts, res.tracks.flags, src.fps)
        (write_c3d if suffix == ".c3d" else write_csv)(ms, args.out)
    return res, src, dt


def _cmd_track(args: argparse.Namespace) -> int:
    import numpy as np

    from app.capture.track_eval import evaluate_2d, evaluate_3d
    from app.cli.options import cli_progress

    res, src, dt = track_item(args, progress=cli_progress("track "))
    a = res.assignment
    T = res.tracks.n_frames
    print(f"assigned {a.n_assigned} of {len(a.index)} dots in frame {args.start} "
          f"(median confidence {np.median(a.confidence[a.index >= 0]):.2f})")
    shares = res.tracks.flag_shares()
    print(f"{T} frames in {dt:.1f} s ({T / dt:.1f} frames/s): "
          + ", ".join(f"{k} {100 * v:.1f} %" for k, v in shares.items()))
    for note in res.notes:
        print(f"note: {note}")
    gt = src.groundtruth
    if gt is not None:
        e2 = evaluate_2d(res.tracks, gt.dots_2d, gt.dots_visible)
        e3 = evaluate_3d(res.points_cam, gt.dots_3d, gt.dots_visible, args.start)
        print(f"vs ground truth: 2D median {e2['median_px']:.2f} px, 95th pct "
              f"{e2['p95_px']:.2f} px; re-acquired within 2 frames "
              f"{100 * e2['reacquired_share']:.0f} % of {e2['reappear_events']}; identity swaps "
              f"{e2['swaps']}; 3D median {e3['median_mm']:.2f} mm, 95th pct {e3['p95_mm']:.2f} mm")
    print(f"markers -> {args.out}")
    return 0


def read_markers(path: Path):
    """C3D, CSV or an AnimFace-style .npz (markers, positions_cm[, time_frames]) -> MarkerSet."""

    from app.io.markers import read_c3d, read_csv, read_marker_npz

    suffix = path.suffix.lower()
    if suffix == ".c3d":
        return read_c3d(path)
    if suffix == ".csv":
        return read_csv(path)
    if suffix == ".npz":
        return read_marker_npz(path)
    raise UserError(f"{path}: expected a .c3d, .csv or .npz marker file")


def _cmd_fill_gaps(args: argparse.Namespace) -> int:
    import numpy as np

    from app.capture.gaps import fill_gaps, find_gaps
    from app.capture.track import FILLED, MISSING
    from app.io.markers import MarkerSet, write_c3d, write_csv

    suffix = args.out.suffix.lower()
    if suffix not in (".c3d", ".csv"):
        raise UserError(f"{args.out}: the output must end in .c3d or .csv")
    ms = read_markers(args.markers)
    valid = ms.flags != MISSING
    gaps = find_gaps(valid)
    pts, filled = fill_gaps(ms.points, valid, args.method, max_gap=args.max_gap)
    flags = np.where(filled, FILLED, ms.flags)
    out = MarkerSet(ms.labels, np.where(filled[..., None], pts, ms.points), flags, ms.rate)
    (write_c3d if suffix == ".c3d" else write_csv)(out, args.out)
    n_long = sum(1 for _, a, b in gaps if b - a + 1 > args.max_gap)
    print(f"{len(ms.labels)} markers, {ms.n_frames} frames: {len(gaps)} gaps, "
          f"{int(filled.sum())} samples filled ({args.method}), {n_long} gaps longer than "
          f"{args.max_gap} frames left open -> {args.out}")
    return 0
