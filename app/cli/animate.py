"""``viseme-studio animate``: phonemes (text, audio + transcript, or a phoneme file) -> a talking
face exported as GLB, MP4, CSV, OBJ/PLY sequence (SPEC steps 7-8 and the exporters)."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from app.cli.options import add_project_option
from app.cli.speech import (
    add_speech_options,
    audio_only_track,
    check_speech_options,
    phone_map_of,
)
from app.errors import UserError


def add_commands(sub) -> None:
    p = sub.add_parser(
        "animate",
        help="make a face speak: text, audio (with or without a transcript) or a phoneme file "
             "-> GLB/MP4/CSV",
        description="Transcribe the phonemes to visemes, fit the spline trajectory through the "
                    "character's personalised visemes in Viseme Space, add emotions, and export. "
                    "Without --character and --project it animates the built-in default face "
                    "(a face of the reference library that is not a reference person).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--text", help="text to speak (espeak-ng speech, aligned; the sound goes "
                                    "into the MP4)")
    src.add_argument("--audio", type=Path, help="speech audio (WAV/FLAC); with --transcript it "
                                                "is aligned to the words, without one the words "
                                                "(or phones) are recognised first (English)")
    src.add_argument("--textgrid", type=Path, help="Praat TextGrid (Montreal Forced Aligner)")
    src.add_argument("--lab", type=Path, help="HTK or Festival label file")
    src.add_argument("--tsv", type=Path, help="TSV/CSV table: start, end, phone (s)")
    src.add_argument("--pho", type=Path, help="espeak-ng/MBROLA .pho file")
    p.add_argument("--transcript", type=Path, help="UTF-8 transcript of --audio (optional)")
    add_speech_options(p)
    p.add_argument("--with-audio", type=Path, metavar="WAV",
                   help="with a phoneme file: the sound to put in the MP4 (time 0 = phoneme 0)")
    p.add_argument("--out", type=Path,
                   help="output: NAME.glb, NAME.mp4, NAME.csv (feature points), "
                        "NAME.curves.csv, NAME.arkit.csv, NAME.obj or NAME.ply (sequences)")
    p.add_argument("--character", help="character name in --project, or a reference library "
                                       "face id (e.g. face12, ref03); default: the built-in face")
    add_project_option(p, "project with the character and, if it has one, its Viseme Space "
                          "(else the built-in speech model); --save-as stores the performance "
                          "there")
    p.add_argument("--fps", type=float, default=25.0, help="frames per second (default 25; "
                                                           "24-120 typical)")
    p.add_argument("--emotion", action="append", default=[], metavar="NAME[:I]@T0-T1",
                   help="add an expression from T0 to T1 s at intensity I (default 1), e.g. "
                        "joy@0.5-2.0 or sadness:0.6@1-3; repeatable; --list-emotions lists them")
    p.add_argument("--list-emotions", action="store_true", help="print the 30 expressions")
    p.add_argument("--variant", choices=("full", "radius", "equal"), default=None,
                   help="attraction model: full ellipsoid (W = S^-1), the ellipsoid radius "
                        "towards the previous viseme (1/r), or equal weights (default: the "
                        "evaluated best)")
    p.add_argument("--lambda", dest="lam", type=float, default=None,
                   help="smoothing weight of the spline (default: the evaluated one for the "
                        "variant)")
    p.add_argument("--min-pause", type=float, default=None, metavar="S",
                   help="inner silences shorter than S s are not pauses (default: the evaluated "
                        "value)")
    p.add_argument("--bilabial-lead", type=float, default=0.03,
                   help="seconds by which p/b/m visemes start early (default 0.03)")
    p.add_argument("--no-seal", action="store_true",
                   help="do not force the lips shut during p b m")
    p.add_argument("--save-as", metavar="NAME",
                   help="also store the performance in --project under this name (saved)")
    p.set_defaults(func=_cmd_animate)


def _phoneme_track(args, progress, tmp: Path):
    """(PhonemeTrack, audio path or None, source dict, notes)."""
    from app.io import phoneme_files as pf

    if args.audio is None and args.transcript is not None:
        raise UserError("--transcript goes with --audio")
    check_speech_options(args)
    if args.text is not None:
        from app.io.speech_input import text_to_track

        if not args.text.strip():
            raise UserError("--text is empty")
        wav = tmp / "speech.wav"
        res, _ = text_to_track(args.text, wav, progress=progress)
        return res.track, wav, {"kind": "text", "text": args.text}, list(res.warnings)
    if args.audio is not None and args.transcript is None:
        track, notes, meta = audio_only_track(args, progress)
        return track, args.audio, {"kind": "audio", "path": str(args.audio), **meta}, notes
    if args.audio is not None:
        from app.io.speech_input import align_files

        res = align_files(args.audio, args.transcript, progress=progress)
        return (res.track, args.audio, {"kind": "audio", "path": str(args.audio),
                                         "transcript": str(args.transcript)}, list(res.warnings))
    phone_map = phone_map_of(args)
    for kind, reader in (("textgrid", pf.read_textgrid), ("lab", pf.read_lab),
                         ("tsv", pf.read_table), ("pho", pf.read_pho)):
        path = getattr(args, kind)
        if path is not None:
            track = reader(path, phone_map=phone_map)
            source = {"kind": kind, "path": str(path)}
            if args.phone_map is not None:
                source["phone_map"] = str(args.phone_map)
            return track, args.with_audio, source, list(track.warnings)
    raise UserError("give a phoneme source")          # argparse makes this unreachable


def _check_audio(audio: Path | None, end: float) -> None:
    if audio is None:
        return
    from app.io.audio import read_audio

    a = read_audio(audio, rate=None, check=False)
    if a.duration < end - 0.05:
        raise UserError(f"{audio}: the audio lasts {a.duration:.2f} s but the phonemes run to "
                        f"{end:.2f} s; give the audio they were aligned to")


def _character(args, library):
    """(Character, project or None). ``library`` is built here only when needed (a callable)."""
    from app.io.speech_model import default_character
    from app.model.face_space.character import character_from_person

    project = None
    if args.project is not None:
        from app.io.project.document import Project

        project = Project.load(args.project)
    if args.character is None:
        return default_character(library()), project
    if project is not None:
        from app.io.project.characters import list_characters, load_character

        if args.character in list_characters(project):
            return load_character(project, args.character), project
    lib = library()
    try:
        return character_from_person(lib, args.character), project
    except KeyError:
        where = f" in {args.project} or" if project is not None else ""
        raise UserError(f"no character {args.character!r}{where} in the reference library "
                        f"(faces {lib.persons[0].id}..{lib.persons[-1].id})") from None


def _project_has_space(project) -> bool:
    from app.io.project.viseme_space import has_viseme_space

    return has_viseme_space(project)


@dataclass(eq=False)
class AnimateRig:
    """What an ``animate`` item is played on: the character, its speech model (the project's
    Viseme Space or the built-in one) and its personalised visemes; ``arkit_shapes`` the ARKit
    expression shapes of an ICT character when emotions are asked for (else None). Resolved
    once per character; a batch sends it to each worker once."""

    character: object
    space: object
    visemes: dict
    arkit_shapes: dict | None = None


def animate_rig(args: argparse.Namespace, *, emotions: bool | None = None, progress=None):
    """(AnimateRig, project or None) for ``args.character`` in ``args.project`` (the built-in
    default face without them); ``emotions``: whether the ARKit shapes are needed (default:
    whether ``args.emotion`` has any)."""
    from app.io.speech_model import default_library, default_speech_model

    built = []

    def library():
        if not built:
            built.append(default_library())
        return built[0]

    character, project = _character(args, library)
    if character.weights is None:
        raise UserError(f"character {character.name!r} has no Face Space weights; project it "
                        "onto the reference persons first")
    if project is not None and _project_has_space(project):
        from app.io.project.viseme_space import load_viseme_space

        space, vis, _ = load_viseme_space(project)
    else:
        space, vis = default_speech_model(library(), progress=progress)
    if space.n_vertices != character.template.n_vertices:
        raise UserError(f"character {character.name!r} is on a template with "
                        f"{character.template.n_vertices} vertices; the speech model on "
                        f"{space.n_vertices}: not the same topology")
    shapes = None
    if args.emotion if emotions is None else emotions:
        from app.io.speech_model import arkit_shapes_for

        shapes = arkit_shapes_for(character.template)      # the ICT model: ARKit mixes
    return AnimateRig(character, space, dict(vis.personalise(character.weights)), shapes), project


def check_animate_args(args: argparse.Namespace) -> None:
    """The checks of ``animate``'s options that need no file (raise :class:`UserError`)."""
    if args.out is None:
        raise UserError("--out is required: NAME.glb, NAME.mp4, NAME.csv, ...")
    if not any(getattr(args, k) is not None
               for k in ("text", "audio", "textgrid", "lab", "tsv", "pho")):
        raise UserError("give a phoneme source: --text, --audio (with or without --transcript), "
                        "--textgrid, --lab, --tsv or --pho")
    if args.save_as and args.project is None:
        raise UserError("--save-as needs --project (the project to store the performance in)")
    if not 1.0 <= args.fps <= 240.0:
        raise UserError(f"--fps {args.fps}: give a frame rate between 1 and 240")


@dataclass
class AnimateResult:
    doc: object
    clip: object
    character: str
    outputs: list
    notes: list
    project: object = None
    t_synth: float = 0.0
    t_export: float = 0.0


def animate_item(args: argparse.Namespace, rig: AnimateRig | None = None, outs=None, *,
                 progress=None) -> AnimateResult:
    """The work of one ``animate``: phoneme source -> transcription -> trajectory -> export to
    ``outs`` (default ``[args.out]``). ``rig``: the character and speech model already resolved
    (a batch resolves it once); None resolves it here from ``args``. ``progress``: a factory
    ``prefix -> ProgressFn`` for the bars (None: quiet). ``viseme-studio animate`` and
    ``viseme-studio batch animate`` both call this, so their outputs are the same bytes."""
    import tempfile

    from app.export import export_clip
    from app.model.animation.animate import animate_performance
    from app.model.animation.emotions import parse_emotion_spec
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe

    check_animate_args(args)
    bar = progress or (lambda prefix: None)
    outs = [Path(o) for o in (outs or [args.out])]
    defaults = animation_defaults()
    emotions = [parse_emotion_spec(s) for s in args.emotion]
    tmp = Path(tempfile.mkdtemp(prefix="viseme-animate-"))  # the speech of --text
    try:
        track, audio, source, notes = _phoneme_track(args, bar("align "), tmp)
        _check_audio(audio, track.end)
        for e in emotions:
            if e.keys[0][0] >= track.end:
                raise UserError(f"--emotion {e.name}: starts at {e.keys[0][0]:g} s, after the "
                                f"speech ends ({track.end:.2f} s)")
        min_pause = defaults["min_pause"] if args.min_pause is None else args.min_pause
        tr = transcribe(track, bilabial_lead=args.bilabial_lead, min_pause=min_pause)
        project = None
        if rig is None:
            rig, project = animate_rig(args, progress=bar("speech model "))
        character = rig.character
        doc = PerformanceDoc(name=args.save_as or outs[0].stem.split(".")[0] or "performance",
                             source=source, transcription=tr, character=character.name,
                             fps=args.fps, variant=args.variant or defaults["variant"],
                             lam=args.lam, emotions=emotions, audio=str(audio) if audio else None)
        fields = None
        if emotions and rig.arkit_shapes is not None:
            from app.model.animation.emotions import expression_fields

            fields = expression_fields(character.template, sorted({e.name for e in emotions}),
                                       arkit_shapes=rig.arkit_shapes)
        t0 = time.perf_counter()
        clip = animate_performance(doc, character.template, rig.space, rig.visemes,
                                   seal=not args.no_seal, emotion_fields=fields)
        t_synth = time.perf_counter() - t0
        t0 = time.perf_counter()
        written = [export_clip(clip, o, progress=bar("export ")) for o in outs]
        t_export = time.perf_counter() - t0
    finally:
        if not args.save_as:       # a stored performance keeps its synthesised speech
            shutil.rmtree(tmp, ignore_errors=True)
    return AnimateResult(doc, clip, character.name, written, notes, project, t_synth, t_export)


def _cmd_animate(args: argparse.Namespace) -> int:
    from app.cli.options import cli_progress
    from app.model.animation.emotions import load_emotions

    if args.list_emotions:
        for e in load_emotions().expressions.values():
            print(f"{e.name:<18} {e.emotion:<18} intensity {e.intensity:.2f}")
        return 0
    res = animate_item(args, progress=cli_progress)
    doc, clip = res.doc, res.clip
    if args.save_as:
        from app.io.project.performances import save_performance

        save_performance(res.project, doc)
        res.project.save()
    for n in res.notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"{res.character}: {len(doc.transcription.visemes)} visemes, {clip.n_frames} frames "
          f"at {clip.fps:g} fps ({clip.duration:.2f} s), variant {doc.variant}; synthesis "
          f"{1000 * res.t_synth:.0f} ms, export {res.t_export:.1f} s -> {res.outputs[0]}")
    return 0
