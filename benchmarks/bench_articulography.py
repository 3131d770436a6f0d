"""Real articulography in the loop (issue 20): the default face against a real speaker's lips and
jaw.

Run: ``python benchmarks/bench_articulography.py [--json out.json] [--data DIR]``

For every sentence of ``articulography-emu/`` (third-party data, never in the repository; see
``../shared/data/articulography-emu/README.md``: electromagnetic articulography of real speech,
lips and jaw in mm at 200 Hz, with the phone timing), the built-in default face is animated
from the sentence's phones alone (the same path as ``viseme-studio animate --tsv``) and
compared with the real sensors over the speech (first to last non-silent phone):

* lip distance: the synthesis's outer lip midpoints (FP 8.1 to 8.2) against the distance of the
  upper- and lower-lip coils (UL-LL);
* jaw: the synthesis's chin drop (FP 2.10 below its rest height) against the lower-incisor coil
  (JAW) moving down.

For each: Pearson r of the two curves (the synthesis resampled to 200 Hz) and the range ratio,
the 5-95 % span of the synthesis over that of the speaker. Baseline: one open-ness number per
phone, placed at the phone's centre and linearly interpolated -- the library's mean of the same
measure for that phone (over the reference persons' train sentences, so in mm and never fitted
to these recordings). Nothing here is tuned to these sentences: they are a development set,
the held-out real recordings are measured elsewhere.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

MEASURES = ("lip_distance", "jaw")


def read_sentence(folder: Path, name: str):
    """(PhonemeTrack, times (N,) s, {"lip_distance", "jaw"} (N,) mm) of one recording."""
    from app.model.speech.phonemes import Phone, PhonemeTrack

    rows = [ln.split("\t") for ln in (folder / f"{name}_phones.tsv").read_text().splitlines()[1:]
            if ln.strip()]
    phones = [Phone("SIL" if lab.strip().lower() in ("sp", "sil", "") else lab.strip().upper(),
                    float(a), float(b)) for a, b, lab in rows]
    track = PhonemeTrack(phones, source=f"{name} (EMU phones)")
    z = np.load(folder / f"{name}_ema.npz")
    sensors = [str(s) for s in z["sensors"]]
    sig = np.asarray(z["signal"], dtype=np.float64)[:, :, :3]
    rate = float(z["srate"])
    ul, ll, jaw = (sig[:, sensors.index(k)] for k in ("UL", "LL", "JAW"))
    times = np.arange(len(sig)) / rate
    real = {"lip_distance": np.linalg.norm(ul - ll, axis=1), "jaw": -jaw[:, 2]}
    return track, times, real


def library_phone_means(lib) -> dict[str, dict[str, float]]:
    """measure -> phone -> the library's mean over the middle third of each token (reference
    persons, train sentences): the open-ness number of the baseline."""
    from app.model.animation import measures as sm
    from app.model.studio.library import simulate_performance

    idx = sm.mouth_indices(lib.template)
    acc: dict[str, dict[str, list[float]]] = {m: {} for m in MEASURES}
    for p in lib.references:
        for s in lib.sentences_of("train"):
            perf = simulate_performance(lib, p.id, s.id)
            ms = sm.mouth_measures(perf.skin, p.shape, idx)
            for lab, a, b in s.phones:
                key = "SIL" if sm.phone_class(lab) is None else lab
                mk = sm.middle_third(perf.times, a, b)
                for m in MEASURES:
                    acc[m].setdefault(key, []).append(float(ms[m][mk].mean()))
    return {m: {k: float(np.mean(v)) for k, v in d.items()} for m, d in acc.items()}


def baseline_curve(track, times, means: dict[str, float]) -> np.ndarray:
    """One number per phone at its centre (the library's mean; a phone it never saw takes the
    mean over all its phones), linearly interpolated."""
    fallback = float(np.mean([v for k, v in means.items() if k != "SIL"]))
    c = [0.5 * (p.start + p.end) for p in track.phones]
    v = [means.get(p.label, fallback) for p in track.phones]
    return np.interp(times, c, v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="the articulography-emu folder (default: "
                                              "../shared/data/articulography-emu)")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    args = ap.parse_args(argv)
    from app.datasets import dataset
    from app.io.speech_model import default_character, default_library, default_speech_model
    from app.model.animation import measures as sm
    from app.model.animation.animate import animate_performance
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe

    folder = args.data or dataset("articulography-emu")
    if folder is None or not Path(folder).is_dir():
        print("articulography-emu is not there (../shared/data or $VISEME_STUDIO_DATA): "
              "nothing to measure")
        return 0
    folder = Path(folder)
    names = sorted(p.name[:-len("_ema.npz")] for p in folder.glob("*_ema.npz"))
    lib = default_library()
    space, vis = default_speech_model(lib)
    ch = default_character(lib)
    visemes = vis.personalise(ch.weights)
    idx = sm.mouth_indices(ch.template)
    means = library_phone_means(lib)
    results = {}
    print(f"{'sentence':<30} {'measure':<13} {'real span':>9} {'synth span':>10} {'ratio':>6} "
          f"{'r':>6} {'baseline r':>10} {'baseline ratio':>14}")
    for name in names:
        track, t_real, real = read_sentence(folder, name)
        trn = transcribe(track, min_pause=animation_defaults()["min_pause"])
        doc = PerformanceDoc(name="emu", source={"kind": "tsv", "path": name}, transcription=trn)
        clip = animate_performance(doc, ch.template, space, visemes)
        ms = sm.mouth_measures(clip.skins(), ch.template.vertices, idx)
        speech = [p for p in track.phones if p.label != "SIL"]
        win = (t_real >= speech[0].start) & (t_real <= speech[-1].end) & \
            np.isfinite(real["lip_distance"]) & np.isfinite(real["jaw"])
        t = t_real[win]
        res = {}
        for m in MEASURES:
            synth = np.interp(t, clip.times, ms[m])
            truth = real[m][win]
            base = baseline_curve(track, t, means[m])
            res[m] = {"real_span_mm": sm.span(truth), "synth_span_mm": sm.span(synth),
                      "range_ratio": sm.range_ratio(synth, truth),
                      "r": sm.correlation(synth, truth),
                      "baseline_r": sm.correlation(base, truth),
                      "baseline_range_ratio": sm.range_ratio(base, truth)}
            x = res[m]
            print(f"{name:<30} {m:<13} {x['real_span_mm']:7.2f}mm {x['synth_span_mm']:8.2f}mm "
                  f"{x['range_ratio']:6.2f} {x['r']:6.2f} {x['baseline_r']:10.2f} "
                  f"{x['baseline_range_ratio']:14.2f}")
        results[name] = res
    summary = {m: {k: float(np.median([results[n][m][k] for n in names]))
                   for k in ("range_ratio", "r", "baseline_r", "baseline_range_ratio")}
               for m in MEASURES}
    for m, d in summary.items():
        print(f"median over {len(names)} sentences, {m}: range ratio {d['range_ratio']:.2f}, "
              f"r {d['r']:.2f} (baseline r {d['baseline_r']:.2f}, its range ratio "
              f"{d['baseline_range_ratio']:.2f})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"sentences": results, "median": summary}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
