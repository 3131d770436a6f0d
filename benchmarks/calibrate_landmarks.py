"""Calibration of the Remesh landmark confidences (issue 26): how often a landmark found with a
given cue and raw score lies within ``CALIBRATION_MM`` of the true point.

Run: ``python benchmarks/calibrate_landmarks.py [--set dev|held-out]``. The development set
(``dev``, what the table in ``app/model/remesh/features.py`` was read from): the ICT generic
neutral head and ICT identities 0..5 (textured GLB and bare PLY, full head, face crop, holes),
the MediaPipe face (bare and with painted lips) and the simulated library scans of reference
persons 10..13. The held-out set (``held-out``, never used to set anything): ICT identities
100..105 (same variants) and ``identity000.obj`` as shipped. Prints, per feature and cue, the
count, the share within ``CALIBRATION_MM`` and the mean raw and calibrated confidence, then the
reliability of the calibrated confidence (bins of confidence against the share within).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from app.io.scans.load import load_any_scan  # noqa: E402
from app.model.remesh.features import CALIBRATION_MM, detect_features  # noqa: E402
from tests import scan_variants as sv  # noqa: E402


def _mesh_rows(head, tmp: Path, tag: str):
    rows = []
    for variant in (head, sv.crop_face(head), sv.punch_holes(head, n=5, seed=1)):
        for fmt, colour in ((".glb", True), (".ply", False)):
            if variant is None:
                continue
            p = sv.write_variant(variant, tmp / f"{tag}{fmt}", np.eye(3), "cm", colour=colour)
            scan, _g = load_any_scan(p, unit="cm", up="+y", forward="+z")
            try:
                det = detect_features(scan)
            except ValueError:
                continue
            for k, f in det.features.items():
                if k in variant.truth:
                    err = float(np.linalg.norm(f.position - variant.truth[k]))
                    rows.append((k, f.cue, f.raw_confidence, f.confidence, err))
    return rows


def _library_rows(persons):
    from app.io.library_io import build_default_library
    from app.model.head.template import apply_transform
    from app.model.remesh.fit import anchor_positions
    from app.model.remesh.scan import simulate_neutral_scan

    lib = build_default_library()
    rows = []
    for p in lib.references[persons[0]:persons[1]]:
        tm = lib.person_template(p.id)
        scan = simulate_neutral_scan(tm, seed=1)
        det = detect_features(scan)
        names = list(det.features)
        truth = apply_transform(np.array(scan.meta["head_to_scanner"]),
                                anchor_positions(tm, names))
        for k, n in enumerate(names):
            f = det.features[n]
            rows.append((n, f.cue, f.raw_confidence, f.confidence,
                         float(np.linalg.norm(f.position - truth[k]))))
    return rows


def collect(which: str):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if which == "dev":
            heads = [sv.ict_head()] + [sv.ict_head(s) for s in range(6)]
            rows += _library_rows((10, 14))
            mp = sv.mediapipe_face()
            if mp is not None:
                for fmt, colour in ((".glb", True), (".ply", False)):
                    p = sv.write_variant(mp, tmp / f"mp{fmt}", np.eye(3), "cm", colour=colour)
                    scan, _g = load_any_scan(p, unit="cm", up="+y", forward="+z")
                    det = detect_features(scan)
                    rows += [(k, f.cue, f.raw_confidence, f.confidence,
                              float(np.linalg.norm(f.position - mp.truth[k])))
                             for k, f in det.features.items() if k in mp.truth]
        else:
            heads = [sv.ict_head(s) for s in range(100, 106)]
        for i, h in enumerate(heads):
            if h is None:
                print("ICT data not found: skipped")
                break
            rows += _mesh_rows(h, tmp, f"h{i}")
            print(f"  {h.name}: {len(rows)} landmarks so far", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", choices=["dev", "held-out"], default="dev")
    args = ap.parse_args()
    rows = collect(args.set)
    print(f"\n{args.set} set: share within {CALIBRATION_MM:g} mm by feature and cue")
    print(f"  {'FP':<5} {'cue':<10} {'n':>4} {'within':>7} {'raw':>6} {'calibr.':>7} "
          f"{'median mm':>9}")
    groups: dict = {}
    for k, cue, raw, cal, err in rows:
        groups.setdefault((k, cue), []).append((raw, cal, err))
    for (k, cue), g in sorted(groups.items()):
        g = np.array(g)
        print(f"  {k:<5} {cue:<10} {len(g):4d} {np.mean(g[:, 2] < CALIBRATION_MM):7.2f} "
              f"{g[:, 0].mean():6.2f} {g[:, 1].mean():7.2f} {np.median(g[:, 2]):9.1f}")
    a = np.array([(r[3], r[4]) for r in rows])
    print("  reliability of the calibrated confidence (bin: n, mean confidence, share within)")
    for lo, hi in ((0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.01)):
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.any():
            print(f"    [{lo:.1f}, {min(hi, 1):.1f}): {m.sum():4d} {a[m, 0].mean():.2f} "
                  f"{np.mean(a[m, 1] < CALIBRATION_MM):.2f}")
    within = a[:, 1] < CALIBRATION_MM
    print(f"  Brier score {np.mean((a[:, 0] - within) ** 2):.3f} (always guessing the share "
          f"{within.mean():.2f}: {np.mean((within.mean() - within) ** 2):.3f})")


if __name__ == "__main__":
    main()
