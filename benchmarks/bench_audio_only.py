"""Lip sync from audio alone against audio + transcript (issue 21).

Run: ``python benchmarks/bench_audio_only.py [--mode auto --mode words --mode phones]`` (needs
../shared/data or $VISEME_STUDIO_DATA).

On the real recordings of ``mfa-aligned-speech``, with the Montreal Forced Aligner's TextGrids as
the reference, for the transcript path (``align`` with the recording's ``.lab``, the baseline,
measured in the same run) and for each audio-only mode (``recognise``):

* viseme frame agreement: the share of 100 Hz frames whose viseme (``transcribe`` with the
  ``animate`` defaults) is the one the TextGrid's phones give; for the audio-only path also the
  agreement with the transcript path's visemes;
* the median absolute phone-boundary difference (paired speech phones, as ``bench_align.py``);
* the real-time factor (wall time, worker start and model loading included / audio duration),
  and the CPU time of the worker processes per audio second ("cpu"), which depends less on what
  else the shared machine runs; the load average at the start and the end is printed.

``--dev`` runs the same on the synthetic ``espeak-mbrola`` sentences (exact timings) instead:
the set to look at while changing the recogniser, so that the real recordings stay unseen.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.datasets import dataset  # noqa: E402
from app.io.audio import read_audio  # noqa: E402
from app.io.phoneme_files import read_pho, read_textgrid  # noqa: E402
from app.model.animation.trajectory import animation_defaults  # noqa: E402
from app.model.speech.align import align  # noqa: E402
from app.model.speech.phonemes import boundary_differences  # noqa: E402
from app.model.speech.recognise import recognise  # noqa: E402
from app.model.speech.transcription import transcribe, viseme_agreement  # noqa: E402


def _median(xs):
    xs = sorted(xs)
    k = len(xs)
    if not k:
        return float("nan")
    return xs[k // 2] if k % 2 else 0.5 * (xs[k // 2 - 1] + xs[k // 2])


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cases(dev: bool):
    if dev:
        root = dataset("espeak-mbrola")
        for pho in sorted(root.glob("s*.pho")):
            yield pho.stem, pho.with_suffix(".wav"), pho.with_suffix(".txt").read_text(
                encoding="utf-8"), read_pho(pho)
        return
    root = dataset("mfa-aligned-speech")
    for name in ("acoustic_corpus", "cold_corpus", "cold_corpus3"):
        yield (name, root / f"{name}.wav", (root / f"{name}.lab").read_text(encoding="utf-8"),
               read_textgrid(root / f"{name}.TextGrid"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", action="append", choices=("auto", "words", "phones"),
                    help="audio-only modes to measure (default: auto)")
    ap.add_argument("--dev", action="store_true", help="the espeak-mbrola development set")
    ap.add_argument("--word-option", action="append", default=[], metavar="KEY=VALUE",
                    help="a pocketsphinx setting of the word recogniser over the defaults, e.g. "
                         "fwdflat=yes, lw=10 or beam=1e-80 (repeatable)")
    args = ap.parse_args()
    word_options = {}
    for opt in args.word_option:
        key, _, value = opt.partition("=")
        word_options[key] = ({"yes": True, "no": False}.get(value.lower()) if value.lower() in
                             ("yes", "no") else float(value) if key != "loglevel" else value)
    if word_options:
        print(f"word recogniser settings over the defaults: {word_options}")
    modes = args.mode or ["auto"]
    mp = float(animation_defaults()["min_pause"])
    vis = lambda track: transcribe(track, min_pause=mp)  # noqa: E731
    totals: dict[str, dict] = {}

    def add(key, dur, secs, agree_ref, agree_tr, diffs, cpu):
        t = totals.setdefault(key, {"dur": 0.0, "secs": 0.0, "ref": 0.0, "tr": 0.0, "d": [],
                                    "cpu": 0.0})
        t["dur"] += dur
        t["secs"] += secs
        t["cpu"] += cpu
        t["ref"] += agree_ref * dur
        t["tr"] += (agree_tr or 0.0) * dur
        t["d"] += diffs

    print(f"load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{'recording':<16} {'path':<22} {'visemes=ref':>11} {'=transcript':>11} "
          f"{'median |d|':>10} {'paired':>9} {'RTF':>6} {'cpu':>6}")
    for name, wav, text, ref in _cases(args.dev):
        audio = read_audio(wav)
        ref_tr = vis(ref)
        c0 = _child_cpu()
        base = align(audio, text)
        cpu = _child_cpu() - c0
        base_tr = vis(base.track)
        m = boundary_differences(ref, base.track)
        a_ref = viseme_agreement(ref_tr, base_tr)
        add("transcript", audio.duration, base.seconds, a_ref, 1.0, [abs(x) for x in
                                                                      m["differences"]], cpu)
        print(f"{name:<16} {'audio + transcript':<22} {100 * a_ref:10.1f}% {'':>11} "
              f"{1000 * m['median_abs']:8.1f} ms {m['matched']:>4}/{m['reference_phones']:<4} "
              f"{base.seconds / audio.duration:6.3f} {cpu / audio.duration:6.3f}", flush=True)
        for mode in modes:
            c0 = _child_cpu()
            res = recognise(audio, mode=mode, word_options=word_options)
            cpu = _child_cpu() - c0
            tr = vis(res.track)
            m = boundary_differences(ref, res.track)
            a_ref, a_tr = viseme_agreement(ref_tr, tr), viseme_agreement(base_tr, tr)
            add(mode, audio.duration, res.seconds, a_ref, a_tr, [abs(x) for x in
                                                                 m["differences"]], cpu)
            print(f"{'':<16} {'audio only, ' + mode:<22} {100 * a_ref:10.1f}% {100 * a_tr:10.1f}% "
                  f"{1000 * m['median_abs']:8.1f} ms {m['matched']:>4}/{m['reference_phones']:<4} "
                  f"{res.seconds / audio.duration:6.3f} {cpu / audio.duration:6.3f}  [{res.path}"
                  f"{f', phone loop {res.phone_loop_seconds:.1f} s' if res.path != 'words' else ''}]",
                  flush=True)
            print(f"{'':<16}   recognised: {res.text[:150]}")
    print("all (duration-weighted agreement, median over all boundaries, total RTF):")
    for key, t in totals.items():
        label = "audio + transcript" if key == "transcript" else f"audio only, {key}"
        tr = "" if key == "transcript" else f"{100 * t['tr'] / t['dur']:10.1f}%"
        print(f"{'':<16} {label:<22} {100 * t['ref'] / t['dur']:10.1f}% {tr:>11} "
              f"{1000 * _median(t['d']):8.1f} ms {'':>9} {t['secs'] / t['dur']:6.3f} "
              f"{t['cpu'] / t['dur']:6.3f}")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
