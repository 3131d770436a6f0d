"""``viseme-studio batch animate MANIFEST --out DIR`` and ``viseme-studio batch track TAKES...
--out DIR``: many items of ``animate`` / ``track`` on dask.distributed (:mod:`app.batch`).

Each manifest line becomes the command line of one ``animate`` (parsed by the ``animate``
parser itself) and runs through the same :func:`app.cli.animate.animate_item` as the single
command; each take runs through :func:`app.cli.track.track_item`. The characters and speech
models (``animate``) and the head template (``track``) are resolved once, on the client, and
sent to each worker once.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shlex
import sys
from pathlib import Path

from app.cli.options import add_cluster_options
from app.errors import UserError

#: the manifest columns of ``batch animate`` (CSV header or JSON keys)
COLUMNS = {
    "id": "the item's name: its outputs are DIR/ID.FORMAT (letters, digits, . _ -)",
    "character": "a character of the project, or a library face id (default: the built-in face)",
    "project": "project folder with the character (and its Viseme Space, if it has one)",
    "text": "text to speak (espeak-ng speech, aligned)",
    "audio": "speech audio (WAV/FLAC), with 'transcript' or alone (the words recognised)",
    "transcript": "UTF-8 transcript of 'audio'",
    "phonemes": "phoneme file: .TextGrid, .lab, .tsv/.csv or .pho (kind from the suffix)",
    "with_audio": "with 'phonemes': the sound for an MP4",
    "emotions": "expressions NAME[:I]@T0-T1, ';'-separated (a list in JSON)",
    "articulation": "articulation strength 0.5..1.5 (needs animate --articulation)",
    "formats": "output formats, e.g. 'glb curves.csv' (default: --formats)",
    "fps": "frames per second (default 25)",
    "options": "more animate options, e.g. '--variant radius --no-seal'",
}
_ALIASES = {"emotion": "emotions", "format": "formats", "phoneme_file": "phonemes"}
_PHONEME_OPTION = {".textgrid": "--textgrid", ".lab": "--lab", ".tsv": "--tsv", ".csv": "--tsv",
                   ".pho": "--pho"}
_FORMATS = ("glb", "mp4", "csv", "curves.csv", "arkit.csv", "obj", "ply")
_NOT_IN_OPTIONS = ("--out", "--save-as", "--list-emotions", "--project", "--character", "-h",
                   "--help", "--words-out")


def add_commands(sub) -> None:
    from app.cli.track import add_track_options

    g = sub.add_parser("batch", help="many animate or track items at once, on dask.distributed",
                       description="Run thousands of dialogue lines (batch animate) or an "
                                   "archive of takes (batch track) on a dask.distributed "
                                   "cluster: an embedded local one sized to the machine, or "
                                   "--scheduler ADDRESS. Outputs are atomic and recorded in "
                                   "DIR/batch-done.jsonl (input hash, output hash, time): a "
                                   "rerun skips what is done and redoes what is missing or "
                                   "stale. Failed items are listed in DIR/batch-failures.tsv "
                                   "and do not stop the batch (exit code 1 when any failed).")
    gs = g.add_subparsers(title="batch commands", metavar="KIND")
    cols = "; ".join(f"{k}: {v}" for k, v in COLUMNS.items())
    a = gs.add_parser("animate", help="animate every line of a manifest (CSV or JSON lines)",
                      description="Each line of MANIFEST is one 'viseme-studio animate': "
                                  f"columns {cols}. Relative paths are from the manifest's "
                                  "folder. The same code as 'animate', so the outputs are the "
                                  "same bytes.")
    a.add_argument("manifest", type=Path, help="MANIFEST.csv or MANIFEST.jsonl")
    a.add_argument("--out", type=Path, required=True, help="output folder")
    a.add_argument("--formats", default="glb",
                   help=f"formats of lines without 'formats' (default glb; of {', '.join(_FORMATS)})")
    add_cluster_options(a)
    a.set_defaults(func=_cmd_batch_animate)
    t = gs.add_parser("track", help="track every take of an archive",
                      description="Each TAKE (recording folder or video) is one "
                                  "'viseme-studio track', with the options below for all; the "
                                  "markers go to DIR/<take name>.c3d (or .csv).")
    t.add_argument("takes", type=Path, nargs="+", metavar="TAKE", help="recording folders or videos")
    t.add_argument("--out", type=Path, required=True, help="output folder")
    t.add_argument("--format", choices=("c3d", "csv"), default="c3d",
                   help="marker file format (default c3d)")
    add_track_options(t)
    add_cluster_options(t)
    t.set_defaults(func=_cmd_batch_track)
    g.set_defaults(func=lambda args: g.print_help() or 2)


# -------------------------------------------------------------------------- the item functions
#: what the items import, loaded by each worker when it starts
_ANIMATE_MODULES = ("app.cli.batch", "app.cli.animate", "app.export", "app.export.tables",
                    "app.export.glb", "app.model.animation.animate",
                    "app.model.animation.performance", "app.model.speech.transcription",
                    "app.io.phoneme_files")
_TRACK_MODULES = ("app.cli.batch", "app.cli.track", "app.capture.pipeline", "app.capture.frames",
                  "app.io.markers")

def _animate_one(payload, rig) -> None:
    """On a worker: one manifest line (its parsed ``animate`` arguments and output paths)."""
    from app.cli.animate import animate_item

    args, outs = payload
    animate_item(args, rig, outs)


def _track_one(args, template) -> None:
    from app.cli.track import track_item

    track_item(args, template)


# ------------------------------------------------------------------------------- manifest lines
def _animate_parser():
    """The ``animate`` command's own parser (the one ``viseme-studio animate`` uses)."""
    from app.cli import animate

    top = argparse.ArgumentParser(prog="viseme-studio")
    sub = top.add_subparsers()
    animate.add_commands(sub)
    return sub.choices["animate"]


def _parse(parser, argv: list[str]):
    """argparse's own parse, its error as a UserError instead of an exit."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return parser.parse_args(argv)
    except SystemExit:
        msg = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        raise UserError(msg[-1].split("error: ", 1)[-1] if msg else "bad options") from None


def _as_list(value, sep: str = ";") -> list[str]:
    if value is None:
        return []
    if isinstance(value, list):
        return [str(v).strip() for v in value if str(v).strip()]
    text = str(value)
    parts = text.split(sep) if sep in text else text.split()
    return [p.strip() for p in parts if p.strip()]


def _line_argv(row, base: Path, default_formats: list[str], has_articulation: bool):
    """(argv of ``animate`` without --out, formats) for one manifest row."""
    def path(v) -> str:
        p = Path(str(v)).expanduser()
        return str(p if p.is_absolute() else base / p)

    f = {_ALIASES.get(k, k): v for k, v in row.fields.items()}
    unknown = sorted(set(f) - set(COLUMNS))
    if unknown:
        raise UserError(f"unknown column {', '.join(unknown)}; the columns are "
                        f"{', '.join(COLUMNS)}")
    row = type(row)(row.line, f)
    argv: list[str] = []
    sources = [k for k in ("text", "audio", "phonemes") if row.get(k) is not None]
    if len(sources) != 1:
        raise UserError("give one phoneme source: 'text', 'audio' (with or without "
                        "'transcript'), or "
                        f"'phonemes' (this line has {', '.join(sources) or 'none'})")
    if row.get("text") is not None:
        argv += ["--text", str(row.get("text"))]
    elif row.get("audio") is not None:
        argv += ["--audio", path(row.get("audio"))]
        if row.get("transcript") is not None:                  # else the words are recognised
            argv += ["--transcript", path(row.get("transcript"))]
    else:
        p = path(row.get("phonemes"))
        opt = _PHONEME_OPTION.get(Path(p).suffix.lower())
        if opt is None:
            raise UserError(f"{p}: not a phoneme file (.TextGrid, .lab, .tsv, .csv or .pho)")
        argv += [opt, p]
    if row.get("transcript") is not None and row.get("audio") is None:
        raise UserError("'transcript' goes with 'audio'")
    if row.get("with_audio") is not None:
        argv += ["--with-audio", path(row.get("with_audio"))]
    if row.get("project") is not None:
        argv += ["--project", path(row.get("project"))]
    if row.get("character") is not None:
        argv += ["--character", str(row.get("character")).strip()]
    if row.get("fps") is not None:
        argv += ["--fps", str(row.get("fps")).strip()]
    for e in _as_list(row.get("emotions")):
        argv += ["--emotion", e]
    if row.get("articulation") is not None:
        if not has_articulation:
            raise UserError("'articulation' is not available yet: this animate has no "
                            "--articulation option (issue 20 is pending)")
        argv += ["--articulation", str(row.get("articulation")).strip()]
    if row.get("options") is not None:
        extra = row.get("options")
        extra = [str(x) for x in extra] if isinstance(extra, list) else shlex.split(str(extra))
        bad = [x for x in extra if x.split("=", 1)[0] in _NOT_IN_OPTIONS]
        if bad:
            raise UserError(f"'options' may not set {bad[0]} (the batch sets it)")
        argv += extra
    formats = _as_list(row.get("formats"), ",") or default_formats
    for fmt in formats:
        if fmt.lstrip(".").lower() not in _FORMATS:
            raise UserError(f"format {fmt!r}: choose from {', '.join(_FORMATS)}")
    formats = list(dict.fromkeys(fmt.lstrip(".").lower() for fmt in formats))
    return argv, formats


def _input_files(args) -> list[Path]:
    return [Path(getattr(args, k)) for k in ("tsv", "pho", "lab", "textgrid", "audio",
                                             "transcript", "with_audio", "phone_map")
            if getattr(args, k, None) is not None]


def _files_digest(paths: list[Path]) -> list:
    from app.batch.ledger import file_digest

    out = []
    for p in paths:
        try:
            out.append([str(p), file_digest(p)])
        except OSError:
            out.append([str(p), "unreadable"])
    return out


def _rig_digest(rig) -> str:
    from app.batch.ledger import content_digest

    ch, t = rig.character, rig.character.template
    points = {k: [getattr(v, "mean", None), getattr(v, "cov", None)]
              for k, v in rig.visemes.items()}
    return content_digest(ch.name, ch.weights, t.vertices, t.faces, t.texture,
                          rig.space.components, rig.space.mean, list(rig.space.names), points,
                          rig.arkit_shapes)


def animate_items(manifest: Path, out: Path, default_formats: list[str]):
    """(items, shared rigs) of a manifest: each line parsed by the ``animate`` parser, each
    distinct (project, character) resolved once."""
    from app.batch.ledger import content_digest, file_signature
    from app.batch.manifest import ID_RE, read_manifest
    from app.batch.runner import Item
    from app.cli.animate import animate_rig, check_animate_args

    parser = _animate_parser()
    has_articulation = "--articulation" in parser.format_help()
    rows = read_manifest(manifest)
    if manifest.suffix.lower() in (".csv", ".tsv") and rows:        # one header for every row
        unknown = sorted(set(rows[0].fields) - set(COLUMNS) - set(_ALIASES))
        if unknown:
            raise UserError(f"{manifest}: unknown column {', '.join(unknown)}; the columns are "
                            f"{', '.join(COLUMNS)}")
    lines: list[tuple] = []                  # (row, args or None, formats, problem)
    for row in rows:
        args, formats, problem = None, [], row.problem
        if problem is None and not ID_RE.match(row.id):
            problem = (f"id {row.id!r:.60}: use letters, digits, '.', '_' and '-' (it names "
                       "the output files)")
        if problem is None:
            try:
                argv, formats = _line_argv(row, manifest.parent, default_formats,
                                           has_articulation)
                args = _parse(parser, argv + ["--out", str(out / f"{row.id}.{formats[0]}")])
                check_animate_args(args)
            except UserError as err:
                problem = f"line {row.line}: {err}"
        lines.append((row, args, formats, problem))
    rigs, rig_problem, rig_hash = {}, {}, {}
    wants_emotions: dict[str, bool] = {}
    keys = {}
    for row, args, _, problem in lines:
        if args is not None and problem is None:
            key = f"{args.project or ''}|{args.character or ''}"
            keys[row.line] = key
            wants_emotions[key] = wants_emotions.get(key, False) or bool(args.emotion)
            rigs.setdefault(key, args)
    shared = {}
    for key, args in rigs.items():
        try:
            rig, _ = animate_rig(args, emotions=wants_emotions[key])
        except UserError as err:
            rig_problem[key] = str(err)
            continue
        shared[key] = rig
        rig_hash[key] = _rig_digest(rig)
    items = []
    for row, args, formats, problem in lines:
        outputs = [f"{row.id}.{fmt}" for fmt in formats]
        key = keys.get(row.line)
        if problem is None and key in rig_problem:
            problem = f"line {row.line}: {rig_problem[key]}"
        payload = None if args is None else (args, [out / o for o in outputs])
        argv = None if args is None else {k: (str(v) if isinstance(v, Path) else v)
                                           for k, v in sorted(vars(args).items())
                                           if k not in ("func", "out")}
        project = None                      # a character not found: fixing the project is
        if key in rig_problem and args.project is not None:       # a new input
            try:
                project = file_signature(args.project)
            except OSError:
                project = "unreadable"
        h = content_digest("animate", argv, outputs, row.fields if args is None else None,
                           _files_digest(_input_files(args)) if args is not None else None,
                           rig_hash.get(key), project)
        items.append(Item(row.id, h, outputs, payload, key if problem is None else None,
                          problem))
    return items, shared


def track_items(args, out: Path):
    """(items, shared template) of ``batch track``: one item per take, the options for all."""
    from app.batch.ledger import content_digest, file_digest, file_signature
    from app.batch.runner import Item
    from app.io.template_io import load_builtin_template

    template = load_builtin_template()
    t_hash = content_digest(template.vertices, template.faces)
    opts = {k: (str(v) if isinstance(v, Path) else v) for k, v in sorted(vars(args).items())
            if k not in ("func", "takes", "out", "format", "scheduler", "workers",
                         "retry_failed", "redo", "chunk")}
    layout = None
    if args.layout is not None:
        try:
            layout = file_digest(args.layout)
        except OSError:
            layout = "unreadable"
    items, names = [], {}
    for take in args.takes:
        name = take.name if take.is_dir() else take.stem
        problem = None
        if name in names:
            problem = f"{take}: another take ({names[name]}) has the same name {name!r}"
        names.setdefault(name, take)
        try:
            sig = file_signature(take)
        except OSError as err:
            sig, problem = None, problem or f"{take}: cannot read ({err.strerror or err})"
        output = f"{name}.{args.format}"
        one = argparse.Namespace(**{k: v for k, v in vars(args).items() if k != "takes"})
        one.recording, one.out = take, out / output
        h = content_digest("track", str(take), sig, opts, layout, t_hash, output)
        items.append(Item(name, h, [output], one, "template", problem))
    return items, {"template": template}


# ------------------------------------------------------------------------------------- commands
def _report(kind: str, s, out: Path) -> int:
    per = sum(s.item_seconds) / len(s.item_seconds) if s.item_seconds else 0.0
    failed = s.failed + s.errors + s.failed_before
    print(f"batch {kind}: {s.total} items: {s.done + s.done_before} done ({s.done_before} "
          f"earlier), {failed} failed ({s.failed_before} earlier, input unchanged); "
          f"{s.run} run" + (f" on {s.workers} workers in {s.wall:.1f} s ({per:.2f} s per item; "
                            f"start {s.startup:.1f} s)" if s.run else "") + f" -> {out}")
    if failed:
        print(f"failures: {s.failures_file}", file=sys.stderr)
    return 1 if failed else 0


def _cmd_batch_animate(args: argparse.Namespace) -> int:
    from app.batch.runner import run_batch

    formats = [f.strip() for f in args.formats.replace(",", " ").split() if f.strip()]
    items, shared = animate_items(args.manifest, args.out, formats or ["glb"])
    s = run_batch(items, _animate_one, shared, args.out, scheduler=args.scheduler,
                  workers=args.workers, retry_failed=args.retry_failed, redo=args.redo,
                  label="animate", preload=_ANIMATE_MODULES, chunk=args.chunk)
    return _report("animate", s, args.out)


def _cmd_batch_track(args: argparse.Namespace) -> int:
    from app.batch.runner import run_batch

    items, shared = track_items(args, args.out)
    s = run_batch(items, _track_one, shared, args.out, scheduler=args.scheduler,
                  workers=args.workers, retry_failed=args.retry_failed, redo=args.redo,
                  label="track", preload=_TRACK_MODULES, chunk=args.chunk or 1)
    return _report("track", s, args.out)
