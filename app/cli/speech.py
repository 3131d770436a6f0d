"""The ``transcribe`` command: a phoneme source (files, audio + transcript, text) -> visemes."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cli.options import cli_progress
from app.errors import UserError


def _add_transcribe(sub) -> None:
    p = sub.add_parser(
        "transcribe",
        help="phonemes (TextGrid, .lab, TSV, .pho, audio + transcript, or text) -> visemes",
        description="Turn a phoneme source into the time-stamped viseme list and tongue track "
                    "of the Transcription tool; prints the phoneme and viseme tracks.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--textgrid", type=Path, help="Praat TextGrid (Montreal Forced Aligner)")
    src.add_argument("--lab", type=Path, help="HTK or Festival label file")
    src.add_argument("--tsv", type=Path, help="TSV/CSV table: start, end, phone (s)")
    src.add_argument("--pho", type=Path, help="espeak-ng/MBROLA .pho file")
    src.add_argument("--audio", type=Path, help="speech audio (WAV/FLAC); with --transcript it "
                                                "is aligned to the words, without one the words "
                                                "(or phones) are recognised first (English)")
    src.add_argument("--text", help="text to speak with espeak-ng and align")
    p.add_argument("--transcript", type=Path, help="UTF-8 transcript of --audio (optional)")
    add_speech_options(p)
    p.add_argument("--tier", help="TextGrid phone tier (default: the one named 'phones')")
    p.add_argument("--bilabial-lead", type=float, default=0.03,
                   help="seconds by which p/b/m visemes start early (default 0.03)")
    p.add_argument("--min-pause", type=float, default=None, metavar="S",
                   help="inner silences shorter than S seconds are not pauses: no neutral viseme, "
                        "lip context across them (the 30-70 ms gaps aligners leave between "
                        "words; 0: every silence is a pause; default: the value the animation "
                        "evaluation chose, see docs/animation.md)")
    p.add_argument("--out", type=Path, help="write the transcription as JSON")
    p.add_argument("--tsv-out", type=Path, help="write the viseme list as TSV")
    p.add_argument("--phones-out", type=Path,
                   help="write the phoneme track (.TextGrid, .lab, .tsv/.csv or .pho by suffix)")
    p.add_argument("--wav-out", type=Path,
                   help="with --text: keep the synthesised speech here (default: a temp file)")
    p.add_argument("--allow-mismatch", action="store_true",
                   help="with --audio: keep an alignment that looks like it does not match the "
                        "transcript (a warning instead of an error)")
    p.add_argument("--quiet", action="store_true", help="do not print the tracks")
    p.set_defaults(func=_cmd_transcribe)


def _cmd_transcribe(args: argparse.Namespace) -> int:
    import tempfile

    from app.io import phoneme_files as pf
    from app.model.speech.transcription import transcribe

    notes: list[str] = []
    meta: dict = {}
    if args.audio is None and args.transcript is not None:
        raise UserError("--transcript goes with --audio")
    check_speech_options(args)
    if args.audio is not None and args.transcript is None:
        track, notes, meta = audio_only_track(args, cli_progress("recognise "))
        meta = {"audio": str(args.audio), **meta}
    elif args.audio is not None:
        from app.io.speech_input import align_files

        res = align_files(args.audio, args.transcript, progress=cli_progress("align "),
                          strict=not args.allow_mismatch)
        track, notes = res.track, res.warnings
        meta = {"audio": str(args.audio), "oov": res.oov, "fit_per_frame": res.mean_fit}
        notes.append(f"aligned {track.end:.1f} s of audio in {res.seconds:.1f} s "
                     f"(real-time factor {res.real_time_factor:.3f})")
    elif args.text is not None:
        from app.io.speech_input import text_to_track

        wav = args.wav_out or Path(tempfile.mkdtemp(prefix="viseme-tts-")) / "speech.wav"
        res, _ = text_to_track(args.text, wav, progress=cli_progress("align "))
        track, notes = res.track, res.warnings
        meta = {"audio": str(wav), "text": args.text, "oov": res.oov}
        notes.append(f"speech written to {wav}")
    elif args.textgrid is not None:
        track = pf.read_textgrid(args.textgrid, tier=args.tier, phone_map=phone_map_of(args))
    elif args.lab is not None:
        track = pf.read_lab(args.lab, phone_map=phone_map_of(args))
    elif args.tsv is not None:
        track = pf.read_table(args.tsv, phone_map=phone_map_of(args))
    else:
        track = pf.read_pho(args.pho, phone_map=phone_map_of(args))
    if args.min_pause is None:
        from app.model.animation.trajectory import animation_defaults

        args.min_pause = float(animation_defaults()["min_pause"])
    notes = [*track.warnings, *notes]
    result = transcribe(track, bilabial_lead=args.bilabial_lead, min_pause=args.min_pause)
    result.meta = {**meta, "notes": list(notes)}
    if not args.quiet:
        print(f"phonemes ({len(track.phones)}, {track.duration:.2f} s, from {track.source}):")
        print("  " + " ".join(f"{p.label}@{p.start:.2f}" for p in track.phones))
        print(f"visemes ({len(result.visemes)}):")
        for v in result.visemes:
            print(f"  {v.start:8.3f} {v.end:8.3f}  {v.viseme:<22} {v.phoneme}")
        print(f"tongue ({len(result.tongue)} intervals): " + " ".join(
            f"{s:.2f}-{e:.2f}" for s, e in result.tongue))
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    if args.out:
        pf.write_transcription_json(result, args.out)
    if args.tsv_out:
        pf.write_visemes_tsv(result, args.tsv_out)
    if args.phones_out:
        suffix = args.phones_out.suffix.lower()
        writer = {".textgrid": pf.write_textgrid, ".lab": pf.write_lab, ".pho": pf.write_pho}.get(
            suffix, pf.write_table)
        writer(track, args.phones_out)
    return 0


def add_speech_options(p) -> None:
    """The options of audio-only input and of foreign phone sets (transcribe and animate)."""
    p.add_argument("--recognition", choices=("auto", "words", "phones"), default="auto",
                   help="--audio without --transcript: recognise words, then align them "
                        "('words'), recognise phones with pocketsphinx's phone loop ('phones'), "
                        "or words with the phone loop where word recognition is unsure "
                        "('auto', the default)")
    p.add_argument("--words-out", type=Path, metavar="TXT",
                   help="--audio without --transcript: write the recognised words here, to "
                        "correct and pass back as --transcript")
    p.add_argument("--phone-map", type=Path, metavar="TSV",
                   help="phone file labels outside ARPAbet and IPA: a table 'label<TAB>ARPAbet "
                        "phones or viseme name' (e.g. German or Mandarin phone sets)")


def check_speech_options(args) -> None:
    """One clear error for an option without the input it goes with."""
    audio_only = args.audio is not None and args.transcript is None
    phone_file = any(getattr(args, k, None) is not None for k in ("textgrid", "lab", "tsv", "pho"))
    if args.phone_map is not None and not phone_file:
        raise UserError("--phone-map goes with a phone file (--textgrid, --lab, --tsv, --pho)")
    if args.words_out is not None and not audio_only:
        raise UserError("--words-out goes with --audio without --transcript (the recognised "
                        "words)")


def phone_map_of(args) -> dict | None:
    """The ``--phone-map`` table (read once), or None."""
    if getattr(args, "phone_map", None) is None:
        return None
    if not hasattr(args, "_phone_map"):
        from app.io.phone_map import read_phone_map

        args._phone_map = read_phone_map(args.phone_map)
    return args._phone_map


def audio_only_track(args, progress):
    """``--audio`` without ``--transcript``: (track, notes, source metadata)."""
    from app.io.speech_input import recognise_file, recognition_notes, write_words

    res = recognise_file(args.audio, mode=args.recognition, progress=progress)
    notes = recognition_notes(res)
    if args.words_out is not None:
        write_words(res, args.words_out)
        notes.append(f"recognised words written to {args.words_out}")
    meta = {"recognition": res.path, "recognised": res.text,
            "phone_loop_spans": [list(s) for s in res.phone_loop_spans]}
    return res.track, notes, meta


def add_commands(sub) -> None:
    _add_transcribe(sub)
