"""How far the trajectory gets towards its targets (issue 20, spline step).

Run: ``python benchmarks/bench_reach.py [--lam L] [--hold H]``

The built-in default face speaks the library's sentences (train and held-out) with the default
speech model and settings. At every key of a confident viseme -- p b m (closure), open vowels
(AA AE AH), rounded vowels (UW UH AO OW W) -- the *reach* is the share of the target's
deformation the curve attains along it in Viseme Space:
``(c(t_k) - rest) . (v_k - rest) / |v_k - rest|^2`` (1: on the target, 0: at rest), before the
articulation gain; the median and 10th percentile per class are printed. Target: 0.9.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

CLASSES = {"bilabial": {"P", "B", "M"}, "open": {"AA", "AE", "AH"},
           "rounded": {"UW", "UH", "AO", "OW", "W"}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lam", type=float, default=None)
    ap.add_argument("--hold", type=float, default=None)
    args = ap.parse_args(argv)
    from app.io.speech_model import default_character, default_library, default_speech_model
    from app.model.animation.animate import rest_coordinates
    from app.model.animation.trajectory import (
        animation_defaults,
        fit_trajectory,
        keys_from_instances,
    )
    from app.model.speech.transcription import transcribe
    from app.model.viseme_space.targets import unit_phone

    d = animation_defaults()
    lib = default_library()
    space, vis = default_speech_model(lib)
    ch = default_character(lib)
    visemes = vis.personalise(ch.weights)
    rest = rest_coordinates(space)
    reach: dict[str, list[float]] = {c: [] for c in CLASSES}
    for s in lib.sentences:
        trn = transcribe(s.phoneme_track(), min_pause=d["min_pause"])
        keys = keys_from_instances(trn.visemes, visemes, hold=args.hold)
        curve = fit_trajectory(keys, variant=d["variant"], lam=args.lam)
        by_time = {round(k.time, 6): k for k in keys}
        for inst in trn.visemes:
            unit = unit_phone(inst.phoneme, inst.viseme) if inst.phoneme else None
            cls = next((c for c, ph in CLASSES.items() if unit in ph), None)
            if cls is None:
                continue
            for t in (round(0.5 * (inst.start + inst.end), 6),):
                k = by_time.get(t)
                if k is None:             # held instances have two keys: take both
                    ks = [kk for kk in keys if inst.start < kk.time < inst.end]
                else:
                    ks = [k]
                for kk in ks:
                    v = kk.point - rest
                    c = curve(np.array([kk.time]))[0] - rest
                    reach[cls].append(float(c @ v / max(v @ v, 1e-12)))
    lam = d["lam"][d["variant"]] if args.lam is None else args.lam
    hold = d["hold"] if args.hold is None else args.hold
    print(f"default face, {len(lib.sentences)} library sentences, variant {d['variant']}, "
          f"lambda {lam:g}, hold {hold:g} s")
    for c, v in reach.items():
        print(f"  {c:<9} keys {len(v):4d}: reach median {np.median(v):.2f}, "
              f"10th percentile {np.percentile(v, 10):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
