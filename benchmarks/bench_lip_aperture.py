"""The dot warp's inner-lip aperture against the true skin's (issue 20, warp step), before and after
the inner-lip correction, in one run.

Run: ``python benchmarks/bench_lip_aperture.py [--persons ref00,ref01] [--speech-model]
[--json out.json]``

Every reference person of the built-in library reads the train and the held-out sentences; the
painted dots (studio frame, head motion included, removed again from the dots alone) go through

* **plain warp**: the RBF warp alone (``library_training_data(..., inner_lips=False)``, the warp
  before this change);
* **inner-lip correction**: the same warp with :mod:`app.model.viseme_space.lip_model` (each
  person corrected by the model fitted on the *other* persons' train sentences: leave one person
  out, never the person's own ground truth).

Printed per person and as median / worst over the persons: the open-vowel aperture ratio warped /
true (mean inner-lip aperture FP 2.2 above 2.3 over the frames of AA, and of all open vowels AA AE
AH AY AW), and the **p b m crossing**: the mean warped aperture over the frames of P B M whose
true lips are closed (true aperture < 0.5 mm; negative: the warped lips pass through each other).
For the plain warp on the train sentences also where the aperture goes: the height error of the
upper (FP 2.2) and lower (FP 2.3) inner lip on AA (warped minus true, mm) and how far the
nearest upper-lip dot is from FP 2.2. Then the warp errors against the true skin on the held-out
sentences (face and lips mean and 95th percentile, lip vertex error: the mean over frames of the
largest lip-vertex error), as ``viseme-space build`` prints them.

``--speech-model``: Viseme Space built from each warp's train frames (and from the true skin, for
reference), and the inner-lip aperture of the decoded AA target and ``vowel_open`` viseme, mean
over the reference persons, and of the default face's personalised AA target.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

OPEN = ("AA", "AE", "AH", "AY", "AW")
BILABIAL = ("P", "B", "M")
WARPS = {"plain warp": False, "inner-lip correction": True}


def per_person(data, werr) -> dict[str, dict]:
    """Aperture figures per person from the frames ``data`` and the warp errors' heights."""
    h = np.concatenate(werr.heights, axis=1)
    out, start = {}, 0
    for pf in data:
        sl = slice(start, start + pf.n_frames)
        start += pf.n_frames
        wu, wl, tu, tl = h[:, sl]
        warped, true = wu - wl, tu - tl
        ph = np.array([str(p) for p in pf.phones])
        aa, op = ph == "AA", np.isin(ph, OPEN)
        closed = np.isin(ph, BILABIAL) & (true < 0.5)
        out[pf.person_id] = {
            "aa_ratio": float(warped[aa].mean() / true[aa].mean()),
            "open_ratio": float(warped[op].mean() / true[op].mean()),
            "aa_true_mm": float(true[aa].mean()), "aa_warped_mm": float(warped[aa].mean()),
            "pbm_crossing_mm": float(warped[closed].mean()),
            "pbm_crossing_min_mm": float(warped[closed].min()),
            "aa_upper_error_mm": float((wu - tu)[aa].mean()),
            "aa_lower_error_mm": float((wl - tl)[aa].mean()),
        }
    return out


def summary(rows: dict[str, dict]) -> dict:
    aa = np.array([r["aa_ratio"] for r in rows.values()])
    op = np.array([r["open_ratio"] for r in rows.values()])
    cr = np.array([r["pbm_crossing_mm"] for r in rows.values()])
    return {"aa_ratio_median": float(np.median(aa)), "aa_ratio_worst": float(aa.min()),
            "open_ratio_median": float(np.median(op)), "open_ratio_worst": float(op.min()),
            "pbm_crossing_mean_mm": float(cr.mean()), "pbm_crossing_worst_mm": float(cr.min())}


def nearest_upper_dot(lib, pid: str, fp22: int) -> float:
    """mm from FP 2.2 to the nearest dot on the upper side of the lips (neutral face)."""
    from app.model.viseme_space.training import person_dot_layout
    from app.model.viseme_space.warp import dot_side

    t = lib.template
    lay = person_dot_layout(lib, pid)
    neutral = np.asarray(lib.person(pid).shape)
    nd = lay.positions(neutral, t.triangles())
    up = dot_side(t, lay) < 0.5
    return float(np.linalg.norm(nd[up] - neutral[fp22], axis=1).min())


def model_apertures(space, vis, neutrals: dict, idx, character=None) -> dict:
    """Inner-lip aperture (mm) of the decoded AA target and vowel_open viseme, mean over the
    persons, and of ``character``'s personalised AA target."""
    u, lo = idx["upper_inner"], idx["lower_inner"]

    def ap(point, neutral):
        s = neutral + space.decode(point.mean)
        return float(s[u, 1] - s[lo, 1])

    out = {"aa_target_mm": float(np.mean([ap(vis.targets[p]["AA"], neutrals[p])
                                           for p in vis.person_ids if "AA" in vis.targets[p]])),
           "vowel_open_mm": float(np.mean([ap(vis.persons[p]["vowel_open"], neutrals[p])
                                           for p in vis.person_ids
                                           if "vowel_open" in vis.persons[p]]))}
    if character is not None:
        m = vis.personalise(character.weights)
        if "AA" in m.targets:
            out["default_face_aa_target_mm"] = ap(m.targets["AA"],
                                                  np.asarray(character.template.vertices))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--persons", help="comma-separated reference persons (default: all)")
    ap.add_argument("--speech-model", action="store_true",
                    help="also build Viseme Space from each warp and measure the AA target")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    from app.io.speech_model import default_character, default_library
    from app.model.animation.measures import mouth_indices
    from app.model.viseme_space.space import fit_viseme_space, one_blas_thread
    from app.model.viseme_space.training import WarpErrors, library_training_data

    t0 = time.perf_counter()
    lib = default_library()
    t = lib.template
    idx = mouth_indices(t)
    mouth = (idx["upper_inner"], idx["lower_inner"])
    persons = args.persons.split(",") if args.persons else None
    res: dict = {"load_before": os.getloadavg(), "warps": {}}
    character = default_character(lib) if args.speech_model else None
    for name, lips in WARPS.items():
        res["warps"][name] = fig = {}
        for split in ("train", "heldout"):
            werr = WarpErrors(mouth=mouth)
            with one_blas_thread():
                data = library_training_data(lib, persons=persons, sentences=split,
                                             warp_errors=werr, inner_lips=lips)
            fig[split] = {"persons": per_person(data, werr), "warp": werr.summary()}
            fig[split]["summary"] = summary(fig[split]["persons"])
            if split == "train" and args.speech_model:
                space, vis = fit_viseme_space(data, t, missing="skip")
                fig["speech_model"] = model_apertures(
                    space, vis, {d.person_id: d.neutral for d in data}, idx, character)
            del data
    if args.speech_model:
        with one_blas_thread():
            data = library_training_data(lib, persons=persons, sentences="train", source="skin")
        space, vis = fit_viseme_space(data, t, missing="skip")
        res["true skin speech model"] = model_apertures(
            space, vis, {d.person_id: d.neutral for d in data}, idx, character)
        del data
    res["seconds"] = time.perf_counter() - t0
    res["load_after"] = os.getloadavg()

    plain = res["warps"]["plain warp"]["train"]["persons"]
    print("Where the plain warp loses the aperture (train sentences, AA frames; height error "
          "warped - true, mm):")
    print(f"  {'person':<7} {'true':>6} {'warped':>7}  {'upper 2.2':>9} {'lower 2.3':>9}  "
          "nearest upper-lip dot to 2.2")
    for pid, r in plain.items():
        print(f"  {pid:<7} {r['aa_true_mm']:6.2f} {r['aa_warped_mm']:7.2f}  "
              f"{r['aa_upper_error_mm']:+9.2f} {r['aa_lower_error_mm']:+9.2f}  "
              f"{nearest_upper_dot(lib, pid, mouth[0]):5.1f} mm")
    for split in ("train", "heldout"):
        print(f"\n{split} sentences: AA aperture ratio warped / true per person, plain -> "
              "corrected")
        a, b = (res["warps"][w][split]["persons"] for w in WARPS)
        print("  " + "  ".join(f"{pid} {a[pid]['aa_ratio']:.2f}->{b[pid]['aa_ratio']:.2f}"
                               for pid in a))
        print(f"  {'warp':<22} {'AA median':>9} {'worst':>6} {'open median':>11} {'worst':>6} "
              f"{'p b m crossing mean':>19} {'worst':>7}")
        for w in WARPS:
            s = res["warps"][w][split]["summary"]
            print(f"  {w:<22} {s['aa_ratio_median']:9.3f} {s['aa_ratio_worst']:6.3f} "
                  f"{s['open_ratio_median']:11.3f} {s['open_ratio_worst']:6.3f} "
                  f"{s['pbm_crossing_mean_mm']:16.2f} mm {s['pbm_crossing_worst_mm']:7.2f}")
    print("\nwarp vs true skin, held-out sentences:")
    for w in WARPS:
        e = res["warps"][w]["heldout"]["warp"]
        print(f"  {w:<22} face {e['face_mean_mm']:.3f} / p95 {e['face_p95_mm']:.2f} mm, lips "
              f"{e['lips_mean_mm']:.3f} / p95 {e['lips_p95_mm']:.2f} mm, lip vertex error "
              f"{e['lip_vertex_error_mm']:.2f} mm ({e['frames']} frames)")
    if args.speech_model:
        print("\nViseme Space built from the train frames: inner-lip aperture of the decoded")
        rows = [(w, res["warps"][w]["speech_model"]) for w in WARPS] + \
            [("true skin", res["true skin speech model"])]
        for w, m in rows:
            extra = f", default face AA target {m['default_face_aa_target_mm']:.2f} mm" \
                if "default_face_aa_target_mm" in m else ""
            print(f"  {w:<22} AA target {m['aa_target_mm']:.2f} mm, vowel_open viseme "
                  f"{m['vowel_open_mm']:.2f} mm (mean over the persons){extra}")
    print(f"\n{res['seconds']:.0f} s, load {res['load_before'][0]:.1f} -> "
          f"{res['load_after'][0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
