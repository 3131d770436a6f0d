"""``viseme-space build`` and ``viseme-space show``: Viseme Space from the command line.

Both call the same model code as the Viseme Space tab (:mod:`app.model.viseme_space.space`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.options import add_library_options, open_project
from app.errors import InputFileError, UserError


def add_commands(sub) -> None:
    p = sub.add_parser("viseme-space", help="build Viseme Space (ICA) and show visemes",
                       description="Viseme Space: 16 independent components of speech motion "
                                   "learned from the reference persons' captures, each person's "
                                   "visemes as points with covariance ellipsoids, and visemes "
                                   "personalised to a character by its Face Space weights.")
    vsub = p.add_subparsers(title="actions", metavar="ACTION", required=True)
    b = vsub.add_parser("build", help="build Viseme Space and print its figures",
                        description="Build from the reference library's train sentences, or "
                                    "with --takes from tracked takes of the actors (dots -> "
                                    "head motion removed -> RBF warp -> PCA 16 -> whitening -> "
                                    "FastICA) and print the warp error, variance explained, "
                                    "held-out reconstruction error, locality of the modes, "
                                    "build time and stored size.")
    _add_source_args(b)
    b.add_argument("--source", choices=("dots", "skin"), default="dots",
                   help="train on the ground-truth 3D dots through the RBF warp (default) or on "
                        "the ground-truth skin")
    b.add_argument("--takes", nargs="+", metavar="[PERSON=]TAKE",
                   help="learn from tracked takes instead of the library's ground truth: "
                        "recording folders (tracked now), .c3d / .csv marker files written by "
                        "'track', or folders of takes (NAME.c3d with NAME.TextGrid / .lab / "
                        ".tsv / .pho or the recording NAME/ beside it); PERSON= names the "
                        "reader (a reference person of the library or an --actor; a recording "
                        "names its own, a marker file in a folder is read by the part of its "
                        "name before the first '_')")
    b.add_argument("--phones", nargs="+", metavar="FILE",
                   help="the phonemes of each take, in the order of --takes: a TextGrid, .lab, "
                        ".tsv or .pho file, or a simulated recording folder (its ground truth); "
                        "'-' for a recording folder's own")
    b.add_argument("--actor", action="append", default=[], metavar="ID=NEUTRAL.obj,DOTS.json",
                   help="a person outside the library: the template mesh fitted to their "
                        "neutral face (OBJ on the template's topology) and their dot layout")
    b.add_argument("--use-predicted", action="store_true",
                   help="with --takes: also use samples the tracker predicted from the "
                        "neighbours (default: only tracked samples count)")
    b.add_argument("--use-filled", action="store_true",
                   help="with --takes: also use gap-filled samples (default: only tracked "
                        "samples count)")
    b.add_argument("--slip-mm", type=float, default=None, metavar="MM",
                   help="with --takes: a dot whose motion differs from its neighbours' warp by "
                        "more than this is left out of that frame (default 4 mm; 0 = off)")
    b.add_argument("--plain-warp", action="store_true",
                   help="warp the dots with the RBF warp alone, without the inner-lip "
                        "correction learned from the library's reference persons (the warp "
                        "before issue 20; it loses 10-30 %% of the open-vowel aperture)")
    b.add_argument("--seed", type=int, default=0, help="FastICA seed (default 0)")
    b.add_argument("--no-heldout", action="store_true",
                   help="skip the reconstruction error of the held-out sentences")
    b.set_defaults(func=_cmd_build)
    s = vsub.add_parser("show", help="render a viseme on a character (personalised, copied)",
                        description="Render the character's neutral face and the viseme "
                                    "personalised to it (weighted by its Face Space weights); "
                                    "with --copy-from also the viseme copied from one reference "
                                    "person.")
    s.add_argument("viseme", help="viseme name, e.g. vowel_close_rounded (see 'transcribe')")
    s.add_argument("--character", required=True,
                   help="a person of the library (e.g. face12 or ref03) or an OBJ file on the "
                        "template's topology")
    s.add_argument("--out", required=True, type=Path, help="PNG file to write")
    s.add_argument("--copy-from", metavar="PERSON", help="also show this reference person's viseme")
    s.add_argument("--view", default="front", choices=("front", "three_quarter", "side"),
                   help="camera (default front)")
    _add_source_args(s)
    s.set_defaults(func=_cmd_show)


def _add_source_args(p) -> None:
    add_library_options(p, project="project: its reference library is used (else the built-in "
                                   "one) and Viseme Space is stored in it (build) or read from it "
                                   "(show)",
                        library="a stored reference library folder",
                        small="the small test library (visemes it lacks are left out)")


def _library(args):
    from app.io import library_io

    if args.library:
        return library_io.load_library(args.library)
    project = open_project(args, must_exist=False)
    if project is not None and project.get_value(library_io.PROJECT_KEY) is not None:
        return library_io.load_library_from_project(project)
    return library_io.build_default_library(small=args.small)


def _fmt(e: dict) -> str:
    return (f"face mean {e['face_mean_mm']:.2f} mm, p95 {e['face_p95_mm']:.2f} mm; lips mean "
            f"{e['lips_mean_mm']:.2f} mm, p95 {e['lips_p95_mm']:.2f} mm; lip vertex error "
            f"{e['lip_vertex_error_mm']:.2f} mm")


def _cmd_build(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from app.cli.options import cli_progress
    from app.io.project.document import Project, with_suffix
    from app.io.project.viseme_space import save_viseme_space, stored_bytes
    from app.model.viseme_space.figures import locality_table, reconstruction_errors
    from app.model.viseme_space.space import fit_viseme_space, one_blas_thread
    from app.model.viseme_space.training import (
        WarpErrors,
        library_training_data,
        open_aperture_ratio,
    )

    lib = _library(args)
    missing = "skip" if lib.small else "error"
    progress = cli_progress("viseme space ")
    source = "tracked" if args.takes else args.source
    fp = lib.template.feature_points
    mouth = (fp["2.2"], fp["2.3"]) if "2.2" in fp and "2.3" in fp else None
    werr = WarpErrors(mouth=mouth) if source in ("dots", "tracked") else None
    t0 = time.perf_counter()
    if args.takes:
        if args.source != "dots":
            raise UserError("--source chooses the library's ground truth; with --takes the "
                            "tracked dots are used")
        data, reports = _tracked_data(args, lib, werr, lambda f, m="": progress(0.7 * f, m))
        missing = "skip"
    else:
        if args.phones or args.actor:
            raise UserError("--phones and --actor go with --takes")
        with one_blas_thread():
            data = library_training_data(lib, source=args.source, warp_errors=werr,
                                         progress=lambda f, m="": progress(0.7 * f, m),
                                         inner_lips=not args.plain_warp)
    t_data = time.perf_counter() - t0
    space, vis = fit_viseme_space(data, lib.template, seed=args.seed, missing=missing,
                                  progress=lambda f, m="": progress(0.7 + 0.3 * f, m),
                                  info={"source": source,
                                        "sentences": "tracked takes" if args.takes else "train",
                                        "library_seed": int(lib.seed),
                                        "template": lib.template_name})
    t_total = time.perf_counter() - t0
    space.info.update(data_seconds=round(t_data, 3), build_seconds=round(t_total, 3))
    if args.takes:
        for r in reports:
            print(r.summary())
        space.info["takes"] = [r.to_info() for r in reports]
        print(f"Viseme Space from {len(data)} persons x {len(reports)} tracked takes, "
              f"{space.info['frames']} frames (source: tracked)")
    else:
        n_train = len(lib.sentences_of("train"))
        print(f"Viseme Space from {len(data)} reference persons x {n_train} train sentences, "
              f"{space.info['frames']} frames (source: {args.source})")
    if werr is not None and werr.face:
        w = werr.summary()
        print(f"dot warp vs ground-truth skin ({w['frames']} frames): {_fmt(w)}")
        ratio = open_aperture_ratio(data, werr)
        if ratio is not None:
            w["open_aperture_ratio"] = ratio
            print(f"open-vowel inner-lip aperture, warped / true: {ratio:.2f} ("
                  + ("the RBF warp alone" if args.plain_warp else "with the inner-lip "
                     "correction") + ")")
        space.info["warp"] = {k: round(v, 4) for k, v in w.items()}
    print(f"variance explained by {space.n_components} components: "
          f"{100 * space.info['variance_explained']:.2f} % (per component: "
          + " ".join(f"{100 * e:.1f}" for e in space.explained[:6]) + " ...)")
    lib_persons = all(_is_reference(lib, d.person_id) for d in data)
    if not args.no_heldout and lib.sentences_of("heldout") and lib_persons:
        with one_blas_thread():
            held = library_training_data(lib, persons=[d.person_id for d in data],
                                         sentences="heldout",
                                         source="dots" if args.takes else args.source,
                                         inner_lips=not args.plain_warp)
        r = reconstruction_errors(space, held, lib.template)
        print(f"held-out sentences ({len(lib.sentences_of('heldout'))}, {r['frames']} frames), "
              f"reconstruction: {_fmt(r)}")
        space.info["heldout_reconstruction"] = {k: round(v, 4) for k, v in r.items()}
    rows = locality_table(space, lib.template)
    ica = float(np.mean([r["ica_share"] for r in rows]))
    pca = float(np.mean([r["pca_share"] for r in rows]))
    print(f"locality (share of a mode's displacement energy in its most-moved region), mean "
          f"over the {len(rows)} modes: ICA {ica:.2f}, PCA {pca:.2f}")
    for r in rows:
        print(f"  {r['k'] + 1:2d} {r['name']:<40s} {r['ica_region']:<11s} {r['ica_share']:.2f}  "
              f"max {r['max_mm']:4.1f} mm/SD  | PCA {r['k'] + 1:2d}: {r['pca_region']:<11s} "
              f"{r['pca_share']:.2f} ({100 * r['pca_explained']:.1f} %)")
    space.info.update(locality_ica=round(ica, 4), locality_pca=round(pca, 4))
    n_vis = len(vis.viseme_names())
    print(f"visemes: {n_vis} per person (frames per viseme and person: "
          f"{min(p.n_samples for v in vis.persons.values() for p in v.values())}-"
          f"{max(p.n_samples for v in vis.persons.values() for p in v.values())})")
    print(f"build time {t_total:.1f} s (dots, warp and frames {t_data:.1f} s, PCA + ICA + "
          f"visemes {space.info['fit_seconds']:.1f} s)")
    neutrals = np.stack([d.neutral for d in data])
    if args.project:
        from app.io import library_io

        path = with_suffix(args.project)
        project = open_project(args, must_exist=False) or Project.new(path.stem)
        if project.get_value(library_io.PROJECT_KEY) is None:
            library_io.save_library_to_project(lib, project)
        save_viseme_space(project, space, vis, neutrals)
        where = project.save(path)
        print(f"stored {stored_bytes(project) / 2**20:.2f} MiB of arrays -> {where}")
    else:
        tmp = Project.new("size")
        save_viseme_space(tmp, space, vis, neutrals)
        print(f"stored size {stored_bytes(tmp) / 2**20:.2f} MiB (not saved: give --project)")
    return 0


def _is_reference(lib, pid: str) -> bool:
    try:
        return bool(lib.person(pid).is_reference)
    except KeyError:
        return False


def _tracked_data(args, lib, werr, progress):
    """PersonFrames and take reports of ``build --takes``."""
    from app.io.takes import (
        is_recording,
        scan_take_folder,
        split_take_arg,
        takes_training_data,
    )
    from app.model.head.dot_layout import load_dot_layout
    from app.model.viseme_space.space import one_blas_thread
    from app.model.viseme_space.training import person_dot_layout

    phones = list(args.phones or [])
    if phones and len(phones) != len(args.takes):
        raise UserError(f"--phones: {len(phones)} files for {len(args.takes)} takes (give one "
                        "per take, '-' for a recording's own)")
    actors = {}
    for spec in args.actor:
        aid, sep, rest = spec.partition("=")
        obj, comma, dots = rest.partition(",")
        if not (sep and comma and aid and obj and dots):
            raise UserError(f"--actor {spec!r}: expected ID=NEUTRAL.obj,DOTS.json")
        _, neutral, _ = read_character(obj, lib)
        layout = load_dot_layout(Path(dots), len(lib.template.triangles()))
        actors[aid] = (neutral, layout)

    def person_data(pid: str):
        if pid in actors:
            return actors[pid]
        if not _is_reference(lib, pid):
            raise UserError(f"{pid} is neither a reference person of the library nor an "
                            "--actor ID=NEUTRAL.obj,DOTS.json")
        return lib.person(pid).shape, person_dot_layout(lib, pid)

    specs = []
    for i, text in enumerate(args.takes):
        person, path = split_take_arg(text)
        ph = phones[i] if phones else None
        if path.is_dir() and not is_recording(path):
            if person or (ph not in (None, "-")):
                raise UserError(f"{path}: a folder of takes names its persons and phonemes "
                                "itself (no PERSON= or --phones for it)")
            specs.extend(scan_take_folder(path))
            continue
        specs.append((person, path, None if ph in (None, "-") else Path(ph)))
    rule = {}
    if args.use_predicted:
        rule["use_predicted"] = True
    if args.use_filled:
        rule["use_filled"] = True
    if args.slip_mm is not None:
        if not 0 <= args.slip_mm <= 100:
            raise UserError(f"--slip-mm: expected 0 to 100 mm, got {args.slip_mm}")
        rule["outlier_mm"] = args.slip_mm or None
    reports: list = []
    with one_blas_thread():
        data = takes_training_data(specs, person_data, lib.template, warp_errors=werr,
                                   reports=reports, rule=rule, progress=progress,
                                   library=None if args.plain_warp else lib)
    return data, reports


def read_character(spec: str, lib):
    """``(template, neutral (n, 3) mm, label)`` of a library person id or an OBJ file."""
    import numpy as np

    path = Path(spec)
    if path.suffix.lower() == ".obj":
        from app.io.scans.meshes import read_obj_vertices

        v = read_obj_vertices(path)
        n = lib.template.n_vertices
        if len(v) < n:
            raise InputFileError(path, f"{len(v)} vertices; a character must be on the "
                                 f"template's topology ({n} vertices)")
        v = v[:n]  # the skin comes first; a character export adds its parts after it
        from dataclasses import replace

        return replace(lib.template, vertices=v), v, path.stem
    try:
        lib.person(spec)
    except KeyError as err:
        raise UserError(f"--character: {err.args[0]}") from None
    t = lib.person_template(spec)
    return t, np.asarray(t.vertices), spec


def _cmd_show(args: argparse.Namespace) -> int:
    from app.io.project.viseme_space import has_viseme_space, load_viseme_space
    from app.model.viseme_space.space import build_viseme_space, face_space_weights, viseme_skin

    lib = _library(args)
    project = open_project(args, must_exist=False)
    if project is not None and has_viseme_space(project):
        space, vis, neutrals = load_viseme_space(project)
    else:
        import numpy as np

        from app.cli.options import cli_progress

        print("no Viseme Space in a project: building it from the library's train sentences")
        space, vis = build_viseme_space(lib, progress=cli_progress("viseme space "),
                                        missing="skip" if lib.small else "error")
        neutrals = np.stack([lib.person(p).shape for p in vis.person_ids])
    names = vis.viseme_names()
    if args.viseme not in names:
        raise UserError(f"unknown viseme {args.viseme!r}; this Viseme Space has: "
                        f"{', '.join(names)}")
    template, neutral, label = read_character(args.character, lib)
    face = template.regions.get("face")
    weights = face_space_weights(neutrals, vis.person_ids, neutral, vertices=face)
    personal = vis.personalise(weights)
    skins = [neutral, viseme_skin(space, personal[args.viseme], neutral)]
    titles = [f"{label}\nneutral", f"{args.viseme}\npersonalised"]
    if args.copy_from:
        copied = vis.copy_from(args.copy_from)
        skins.append(viseme_skin(space, copied[args.viseme], neutral))
        titles.append(f"{args.viseme}\ncopied from {args.copy_from}")
    from app.render.viseme_render import render_faces_png

    out = render_faces_png(template, skins, args.out, titles=titles, neutral=neutral,
                           view=args.view, cols=len(skins))
    top = sorted(weights.items(), key=lambda kv: -abs(kv[1]))[:4]
    print(f"Face Space weights of {label}: " + ", ".join(f"{k} {v:+.2f}" for k, v in top)
          + (" ..." if len(weights) > 4 else ""))
    print(f"wrote {out}")
    return 0
