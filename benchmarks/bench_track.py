"""Track stage figures from one command.

Run: ``python benchmarks/bench_track.py`` (renders two short takes of the small library on first
use into ``--work``, default a folder under the system temp dir; a few minutes on 2 cores).

* accuracy against the simulated takes' ground truth, neighbour help on and off in the same run:
  median / 95th-percentile 2D error of tracked visible dots (px), error of the predicted samples
  of hidden dots, share of hidden-then-reappearing dots tracked again within 2 frames, identity
  swaps, 3D error after lifting through the depth frames (mm), share of samples per state, the
  start-frame assignment, and the head rotation error against the true head motion;
* speed: frames per second of the whole tracker (116 dots, frames in memory) at 640x480 and
  768x576, against bare ``cv2.calcOpticalFlowPyrLK`` (forward only, same window and pyramid)
  on the same frames in the same run;
* gap filling on the real AnimFace facial mocap (``../shared/data/animface-facial-mocap``,
  skipped when absent): gaps of 5 to 60 frames cut into real trajectories at seeded random
  places, filled by each method, RMS error (mm) against the real samples.

The benchmark takes are person ref01 reading s02 then s01 and ref02 reading s02 (the tracker
was first developed on ref00 / s01; the identity check and repair on these takes and, in their
second round, on held-out A and B too). ``--held-out`` adds A and B and the true held-out takes
C and D (other library seeds, so other faces; rendered for the second round and not looked at
before the final run). 2D figures are given twice: with the recorded visibility and with
:func:`app.capture.track_eval.strict_visibility` (``strict_*``: a dot another skin surface lies
in front of counts as hidden); the swap counts do not depend on visibility.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.capture.frames import open_source  # noqa: E402
from app.capture.gaps import fill_gaps  # noqa: E402
from app.capture.pipeline import run_tracking  # noqa: E402
from app.capture.track import TrackerSettings, track_dots  # noqa: E402
from app.capture.track_eval import (  # noqa: E402
    evaluate_2d,
    evaluate_3d,
    flag_quality,
    strict_visibility,
)
from app.io.template_io import load_builtin_template  # noqa: E402

TAKES = {"640x480": ("ref01", "s02,s01", 100), "768x576": ("ref02", "s02", 50)}
#: Takes beside the development ones (person, sentences, frames, size, library seed). A and B
#: were held out from the first identity check and repair, then looked at once (their swaps
#: were studied for the second round, so they are development takes now); C and D were
#: rendered for the second round and never looked at before the final run: the true held-out.
HELD_OUT = {"held-out A": ("ref03", "s01,s02", 100, "640x480", 0),
            "held-out B": ("ref01", "s02", 50, "768x576", 1),
            "fresh C": ("ref02", "s01,s02", 100, "640x480", 2),
            "fresh D": ("ref00", "s02,s01", 60, "768x576", 3)}


def _take(work: Path, size: str, spec=None) -> Path:
    person, sentence, n, size, seed = spec or (*TAKES[size], size, 0)
    out = work / (f"{person}_{sentence.replace(',', '+')}_{size}_{n}" +
                  (f"_seed{seed}" if seed else ""))
    if not (out / "groundtruth.npz").exists():
        from app.cli import main
        main(["library", "render", "--small", "--person", person, "--sentence", sentence,
              "--frames", str(n), "--size", size, "--out", str(out), "--overwrite",
              "--library-seed", str(seed)])
    return out


def _head_rot_err_deg(gt, motion) -> float:
    worst = 0.0
    for t in range(motion.shape[0]):
        rel = gt.head_to_camera[t] @ np.linalg.inv(gt.head_to_camera[0])
        c = (np.trace(rel[:3, :3].T @ motion[t][:3, :3]) - 1) / 2
        worst = max(worst, float(np.degrees(np.arccos(np.clip(c, -1, 1)))))
    return worst


CONFIGS = {"no check": dict(check=False, repair=False),
           "check only": dict(check=True, repair=False),
           "check + repair": dict(check=True, repair=True)}


def accuracy(path: Path) -> dict:
    """The take tracked without the identity check, with the check only (the flags' precision
    and recall: the positions are the unchecked tracker's) and with check and repair."""
    src = open_source(path)
    gt = src.groundtruth
    strict = strict_visibility(gt, load_builtin_template().triangles())
    out = {}
    for label, kw in CONFIGS.items():
        r = run_tracking(src, template=load_builtin_template(),
                         settings=TrackerSettings(**kw), fill="relational")
        e2 = evaluate_2d(r.tracks, gt.dots_2d, gt.dots_visible)
        # the same figures with the occlusion-checked visibility (swaps do not depend on it)
        e2s = evaluate_2d(r.tracks, gt.dots_2d, strict)
        e2.update({f"strict_{k}": e2s[k] for k in ("median_px", "p95_px",
                                                    "visible_tracked_share", "reacquired_share",
                                                    "reappear_events")})
        e3 = evaluate_3d(r.points_cam, gt.dots_3d, gt.dots_visible)
        a = r.assignment
        err0 = np.linalg.norm(a.positions - gt.dots_2d[0], axis=1)
        out[label] = {**e2, **{f"3d_{k}": v for k, v in e3.items()},
                      "assigned": a.n_assigned, "assigned_wrong": int(np.sum(err0 > 3.0)),
                      "head_rot_err_max_deg": _head_rot_err_deg(gt, r.head_motion)}
        if label == "check only":
            out[label]["flags"] = flag_quality(r.tracks, gt.dots_2d)
    out["frames"] = src.n_frames
    out["hidden_share"] = float(1 - gt.dots_visible.mean())
    out["strict_hidden_share"] = float(1 - strict.mean())
    out["samples_hidden_by_strict_rule"] = int((gt.dots_visible & ~strict).sum())
    return out


def speed(path: Path, repeats: int = 2) -> dict:
    import cv2

    src = open_source(path)
    gt = src.groundtruth
    frames = [src.gray(i) for i in range(src.n_frames)]
    p0 = gt.dots_2d[0].astype(np.float64)
    st = TrackerSettings()
    lk = dict(winSize=(st.win, st.win), maxLevel=st.levels,
              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))
    best_t = best_b = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        track_dots(None, p0, gt.dot_names, frames=frames, settings=st)
        best_t = min(best_t, time.perf_counter() - t0)
        t0 = time.perf_counter()
        pts = p0.astype(np.float32).reshape(-1, 1, 2)
        for i in range(1, len(frames)):
            pts, _, _ = cv2.calcOpticalFlowPyrLK(frames[i - 1], frames[i], pts, None, **lk)
        best_b = min(best_b, time.perf_counter() - t0)
    n = len(frames) - 1
    return {"tracker_fps": n / best_t, "bare_lk_fps": n / best_b,
            "ratio": (n / best_t) / (n / best_b), "realtime_x": n / best_t / src.fps}


def gap_filling(seed: int = 0, per_length: int = 40) -> dict | None:
    from app.datasets import dataset

    d = dataset("animface-facial-mocap")
    if d is None:
        return None
    rng = np.random.default_rng(seed)
    lengths = (5, 10, 20, 40, 60)
    methods = ("linear", "cubic", "spline", "relational")
    sq = {(m, L): [] for m in methods for L in lengths}
    for name in ("Cheeks", "Jaw", "Nose", "Eyebrows"):
        with np.load(d / f"{name}MoCap.npz", allow_pickle=False) as z:
            P = np.asarray(z["positions_cm"], dtype=np.float64) * 10.0          # mm
        valid = np.isfinite(P).all(2)
        rest = np.nanmedian(P, axis=0)
        for L in lengths:
            done = 0
            while done < per_length // 4:
                k = int(rng.integers(P.shape[1]))
                a = int(rng.integers(10, P.shape[0] - L - 10))
                if not valid[a - 10:a + L + 10, k].all():
                    continue
                v = valid.copy()
                v[a:a + L, k] = False
                for m in methods:
                    sub_p, sub_v = P, v
                    out, filled = fill_gaps(sub_p, sub_v, m, max_gap=1000, rest=rest)
                    e = out[a:a + L, k] - P[a:a + L, k]
                    sq[(m, L)].append(np.mean(np.sum(e ** 2, axis=1)))
                done += 1
    table = {L: {m: float(np.sqrt(np.mean(sq[(m, L)]))) for m in methods} for L in lengths}
    return {"rms_mm": table, "gaps_per_length": per_length // 4 * 4}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "vs-bench-track")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    ap.add_argument("--held-out", action="store_true",
                    help="also the held-out takes (A, B: seen once; C, D: never used while "
                         "developing)")
    ap.add_argument("--no-gaps", action="store_true", help="skip the AnimFace gap filling")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    import os
    res = {"load": os.getloadavg()[0]}
    t640 = _take(args.work, "640x480")
    t768 = _take(args.work, "768x576")
    res["accuracy_640x480"] = accuracy(t640)
    res["accuracy_768x576"] = accuracy(t768)
    res["speed_640x480"] = speed(t640)
    res["speed_768x576"] = speed(t768)
    if args.held_out:
        for name, spec in HELD_OUT.items():
            res[f"accuracy_{name}"] = accuracy(_take(args.work, spec[3], spec))
    res["gap_filling_animface"] = None if args.no_gaps else gap_filling()
    res["load_after"] = os.getloadavg()[0]
    text = json.dumps(res, indent=1, default=float)
    print(text)
    if args.json:
        args.json.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
