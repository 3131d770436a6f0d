"""Alignment accuracy and speed of the speech input (issue 4).

Run: ``python benchmarks/bench_align.py`` (needs ../shared/data or $VISEME_STUDIO_DATA).

* pocketsphinx phone boundaries vs the Montreal Forced Aligner's TextGrids on the three real
  recordings of ``mfa-aligned-speech``: median absolute boundary difference, share within 20 ms
  and 50 ms, per recording;
* the same against the exact ``.pho`` timings of ``espeak-mbrola`` (the WAVs were synthesised
  from those files);
* alignment real-time factor (wall time / audio duration, worker process start included);
* transcription of a one-hour phoneme track, against the time of merely copying it (baseline).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.datasets import dataset  # noqa: E402
from app.io.audio import read_audio  # noqa: E402
from app.io.phoneme_files import read_pho, read_textgrid  # noqa: E402
from app.model.speech.align import align  # noqa: E402
from app.model.speech.phonemes import Phone, PhonemeTrack, boundary_differences  # noqa: E402
from app.model.speech.transcription import transcribe  # noqa: E402


def _row(name, ref, res, audio_s):
    m = boundary_differences(ref, res.track)
    d = sorted(m["differences"])
    bias = d[len(d) // 2] if d else float("nan")
    print(f"  {name:<18} {audio_s:6.1f} s  median |d| {1000 * m['median_abs']:5.1f} ms  "
          f"<=20 ms {100 * m['within_20ms']:5.1f}%  <=50 ms {100 * m['within_50ms']:5.1f}%  "
          f"median signed {1000 * bias:+5.1f} ms  paired {m['matched']}/{m['reference_phones']}"
          f"  RTF {res.seconds / audio_s:.3f} (decoding alone {res.worker_seconds / audio_s:.3f})",
          flush=True)
    return m, res.seconds, audio_s, res.worker_seconds


def _summary(rows):
    diffs = [abs(x) for m, *_ in rows for x in m["differences"]]
    diffs.sort()
    k = len(diffs)
    med = diffs[k // 2] if k % 2 else 0.5 * (diffs[k // 2 - 1] + diffs[k // 2])
    secs = sum(r[1] for r in rows)
    dur = sum(r[2] for r in rows)
    work = sum(r[3] for r in rows)
    print(f"  {'all':<18} {dur:6.1f} s  median |d| {1000 * med:5.1f} ms  "
          f"<=20 ms {100 * sum(d <= 0.02 + 1e-9 for d in diffs) / k:5.1f}%  "
          f"<=50 ms {100 * sum(d <= 0.05 + 1e-9 for d in diffs) / k:5.1f}%  RTF {secs / dur:.3f} "
          f"(decoding alone {work / dur:.3f})")


def bench_mfa(root: Path, window: float = 30.0):
    print(f"pocketsphinx vs Montreal Forced Aligner (mfa-aligned-speech), window {window:g} s:")
    rows = []
    for name in ("acoustic_corpus", "cold_corpus", "cold_corpus3"):
        audio = read_audio(root / f"{name}.wav")
        text = (root / f"{name}.lab").read_text(encoding="utf-8")
        res = align(audio, text, window=window)
        rows.append(_row(name, read_textgrid(root / f"{name}.TextGrid"), res, audio.duration))
        for w in res.warnings:
            print(f"      note: {w[:110]}")
    _summary(rows)


def bench_long(root: Path, repeat: int = 1):
    """The three recordings in a row (78 s), ``repeat`` times: the default 30 s windows must carry
    the words over. Prints the peak memory of the aligner worker process too."""
    import resource

    import numpy as np

    from app.model.speech.signal import Audio

    samples, phones, texts, t = [], [], [], 0.0
    for _ in range(repeat):
        for name in ("acoustic_corpus", "cold_corpus", "cold_corpus3"):
            a = read_audio(root / f"{name}.wav")
            ref = read_textgrid(root / f"{name}.TextGrid")
            samples += [a.samples, np.zeros(8000, np.float32)]
            phones += [Phone(p.label, p.start + t, p.end + t) for p in ref.phones]
            texts.append((root / f"{name}.lab").read_text(encoding="utf-8"))
            t += a.duration + 0.5
    audio = Audio(np.concatenate(samples), 16000)
    label = "all three in a row" if repeat == 1 else f"three x {repeat} in a row"
    print(f"the three MFA recordings in a row{f' {repeat} times' if repeat > 1 else ''}, "
          f"default window:")
    res = align(audio, " ".join(texts))
    _row(label, PhonemeTrack(phones), res, audio.duration)
    # ru_maxrss of the children: the largest worker so far (kB on Linux)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"      {audio.duration / 60:.1f} min of audio aligned in {res.seconds:.0f} s; peak worker "
          f"memory (largest child process so far) {peak:.0f} MB")


def bench_mbrola(root: Path):
    print("pocketsphinx vs exact MBROLA timings (espeak-mbrola):")
    rows = []
    for pho in sorted(root.glob("s*.pho")):
        audio = read_audio(pho.with_suffix(".wav"))
        text = pho.with_suffix(".txt").read_text(encoding="utf-8")
        res = align(audio, text)
        rows.append(_row(pho.stem, read_pho(pho), res, audio.duration))
    _summary(rows)


def bench_transcribe(hours: float = 1.0):
    import random

    rng = random.Random(0)
    labels = ["SIL", "DH", "AH", "K", "W", "IH", "B", "R", "AW", "N", "F", "AA", "S", "JH", "M",
              "P", "OW", "V", "ER", "L", "EY", "Z", "IY", "D", "AO", "G", "T", "UW", "AY", "SH"]
    phones, t = [], 0.0
    while t < hours * 3600:
        d = rng.uniform(0.04, 0.16)
        phones.append(Phone(rng.choice(labels), t, t + d))
        t += d
    t0 = time.perf_counter()
    track = PhonemeTrack(phones)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = transcribe(track)
    t_tr = time.perf_counter() - t0
    print(f"transcription of a {hours:.0f}-hour track ({len(phones)} phones): {t_tr:.2f} s "
          f"({len(tr.visemes)} visemes, {len(tr.tongue)} tongue intervals); baseline "
          f"(validating the track): {t_build:.2f} s, ratio {t_tr / t_build:.1f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-align", action="store_true", help="only the transcription timing")
    ap.add_argument("--window", type=float, action="append",
                    help="word-pass window(s) in s for the MFA recordings (default 30; repeat "
                         "to compare, e.g. --window 30 --window 8 forces the windowed path)")
    ap.add_argument("--repeat", type=int, default=0, metavar="N",
                    help="also align the three recordings repeated N times in one file "
                         "(8: 10.5 minutes; speed and worker memory on long audio)")
    args = ap.parse_args(argv)
    if not args.skip_align:
        mfa, mb = dataset("mfa-aligned-speech"), dataset("espeak-mbrola")
        if mfa is None or mb is None:
            print("third-party data not found: set VISEME_STUDIO_DATA or place ../shared/data")
        else:
            for w in args.window or [30.0]:
                bench_mfa(mfa, w)
            bench_long(mfa)
            if args.repeat > 0:
                bench_long(mfa, args.repeat)
            bench_mbrola(mb)
    bench_transcribe()


if __name__ == "__main__":
    main()
