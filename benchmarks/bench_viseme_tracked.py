"""Viseme Space from tracked takes against the same takes' ground-truth dots, in one run.

Run: ``python benchmarks/bench_viseme_tracked.py`` (renders and tracks the takes on first use
into ``--work``, default a folder under the system temp dir, and keeps them: the first run takes
some minutes on 2 cores, re-runs a minute).

For a few reference persons of the built-in library reading several train sentences, every take
is rendered (``library render``: 640x480 RGB-D, 116 painted dots, camera defects), tracked
(``track``: C3D in the camera frame, relational gap filling) and read back from the C3D file with
the recording's phonemes -- the path a capture technician takes with ``viseme-space build
--takes``. Viseme Space is then built twice on the same frames and persons, through the same
code (:func:`app.model.viseme_space.tracked.tracked_person_frames`: head motion removed from the
dots, RBF warp, PCA 16 + ICA, visemes):

* **tracked**: the tracked dots (lost samples handled by the documented rule);
* **ground-truth dots**: the simulator's true 3D dots of the same takes;

and, as a ceiling, from the ground-truth skin of the same sentences. Each person's warp carries
the inner-lip correction fitted on the library's *other* reference persons
(:mod:`app.model.viseme_space.lip_model`; ``--plain-warp``: the RBF warp alone, as before it);
``open_aperture_ratio`` is the warped over the true inner-lip aperture on the frames of
``vowel_open``. Reported, with the ratio
tracked / ground truth: the dot warp against the true skin (face and lip means, lip vertex
error: mean over frames of the largest lip-vertex error), the variance explained by the 16
components, the similarity of the ICA modes (cosine of the mode shapes, matched one-to-one by
the Hungarian method) and of the PCA subspaces (mean squared cosine of the principal angles), and
the viseme error on the held-out sentences: each person's visemes decoded from the space against
the mean true skin deformation of that viseme's frames in the held-out sentences (lip and face
vertex means, mm; the held-out sentences are never rendered or used to build), and the held-out
frames' true skin through each space and back (reconstruction error). Variants of the lost-sample
rule in the same run: slips kept (no leave-one-out check), predicted samples counted, filled
samples counted (with the default thresholds and with the first ones, 25 % / 60 %).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.io.library_io import build_default_library  # noqa: E402
from app.io.takes import ground_truth_take, load_take  # noqa: E402
from app.model.viseme_space.figures import reconstruction_errors, true_visemes  # noqa: E402
from app.model.viseme_space.space import fit_viseme_space  # noqa: E402
from app.model.viseme_space.tracked import tracked_person_frames  # noqa: E402
from app.model.viseme_space.training import (  # noqa: E402
    WarpErrors,
    library_lip_corrections,
    library_training_data,
    open_aperture_ratio,
    person_dot_layout,
)

PERSONS = "ref01,ref02,ref03,ref04"
SENTENCES = "p02,p03,p04,p05,p06"


def _take_stamp(lib, pid: str, sid: str) -> str:
    """Fingerprint of what a take renders: the person's head and the simulated performance, so a
    take rendered before a change of the library, its simulator or the template is not reused."""
    import hashlib

    from app.model.studio.library import simulate_performance

    perf = simulate_performance(lib, pid, sid)
    h = hashlib.sha1(np.ascontiguousarray(lib.person_template(pid).vertices, dtype=np.float64))
    h.update(np.ascontiguousarray(perf.actions, dtype=np.float64))
    h.update(np.ascontiguousarray(perf.times, dtype=np.float64))
    return h.hexdigest()


def _take(lib, work: Path, pid: str, sid: str) -> tuple[Path, Path, dict]:
    """Render (once) and track (once) one take; (recording, markers, tracking figures)."""
    from app.cli import main

    rec = work / f"{pid}_{sid}"
    c3d = work / f"{pid}_{sid}.c3d"
    info = work / f"{pid}_{sid}.json"
    figures = json.loads(info.read_text()) if info.exists() else {}
    stamp = _take_stamp(lib, pid, sid)
    if figures.get("stamp") != stamp:      # the library or the head changed since: render again
        (rec / "groundtruth.npz").unlink(missing_ok=True)
        figures = {}
    if not (rec / "groundtruth.npz").exists():
        t0 = time.perf_counter()
        main(["library", "render", "--person", pid, "--sentence", sid, "--out", str(rec),
              "--overwrite"])
        figures = {"render_s": time.perf_counter() - t0, "stamp": stamp}
        c3d.unlink(missing_ok=True)
    if not c3d.exists():
        t0 = time.perf_counter()
        main(["track", str(rec), "--out", str(c3d)])
        figures["track_s"] = time.perf_counter() - t0
        info.write_text(json.dumps(figures))
    return rec, c3d, figures


def mode_similarity(a: np.ndarray, b: np.ndarray) -> dict:
    """Cosine of (k, n, 3) mode shapes matched one-to-one (absolute value, Hungarian)."""
    from scipy.optimize import linear_sum_assignment

    fa = a.reshape(len(a), -1)
    fb = b.reshape(len(b), -1)
    fa = fa / np.linalg.norm(fa, axis=1, keepdims=True)
    fb = fb / np.linalg.norm(fb, axis=1, keepdims=True)
    c = np.abs(fa @ fb.T)
    r, k = linear_sum_assignment(-c)
    m = c[r, k]
    return {"matched_mean": float(m.mean()), "matched_min": float(m.min()),
            "above_0.9": int(np.sum(m > 0.9)), "same_rank": int(np.sum(k == r))}


def subspace_similarity(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared cosine of the principal angles between the spans of two mode sets."""
    qa, _ = np.linalg.qr(a.reshape(len(a), -1).T)
    qb, _ = np.linalg.qr(b.reshape(len(b), -1).T)
    s = np.linalg.svd(qa.T @ qb, compute_uv=False)
    return float(np.mean(s ** 2))


def viseme_errors(space, vis, heldout: dict, template) -> dict:
    """Each person's visemes decoded vs the true held-out visemes (mean over persons and
    visemes present in both)."""
    lips, face = template.regions["lips"], template.regions["face"]
    el, ef, n = [], [], 0
    for pid, truth in heldout.items():
        for v, true_def in truth.items():
            p = vis.persons.get(pid, {}).get(v)
            if p is None:
                continue
            e = np.linalg.norm(space.decode(p.mean) - true_def, axis=-1)
            el.append(e[lips].mean())
            ef.append(e[face].mean())
            n += 1
    return {"lips_mm": float(np.mean(el)), "face_mm": float(np.mean(ef)), "visemes": n}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "vs-bench-vstrack")
    ap.add_argument("--persons", default=PERSONS)
    ap.add_argument("--sentences", default=SENTENCES)
    ap.add_argument("--json", type=Path, help="also write the figures as JSON")
    ap.add_argument("--plain-warp", action="store_true",
                    help="the RBF warp alone, without the inner-lip correction (as before it)")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    persons = args.persons.split(",")
    sentences = args.sentences.split(",")
    res: dict = {"load_before": os.getloadavg(), "persons": persons, "sentences": sentences}
    lib = build_default_library()
    t = lib.template
    takes: dict[str, dict[str, list]] = {"tracked": {}, "ground-truth dots": {}}
    track_info = []
    for pid in persons:
        for sid in sentences:
            rec, c3d, info = _take(lib, args.work, pid, sid)
            track_info.append(info)
            takes["tracked"].setdefault(pid, []).append(
                load_take(c3d, phones=rec, person=pid))
            takes["ground-truth dots"].setdefault(pid, []).append(ground_truth_take(rec))
    flags = np.concatenate([tk.flags.ravel() for v in takes["tracked"].values() for tk in v])
    res["frames"] = int(sum(tk.n_frames for v in takes["tracked"].values() for tk in v))
    res["sample_states"] = {name: float(np.mean(flags == k)) for k, name in
                            enumerate(("missing", "tracked", "predicted", "filled"))}
    res["render_s"] = float(sum(i.get("render_s") or 0 for i in track_info))
    res["track_s"] = float(sum(i.get("track_s") or 0 for i in track_info))
    lip_fix = {} if args.plain_warp else library_lip_corrections(
        lib, {pid: person_dot_layout(lib, pid) for pid in persons})
    fp = t.feature_points
    mouth = (fp["2.2"], fp["2.3"])
    res["inner_lips"] = not args.plain_warp
    spaces = {}
    variants = {"tracked": ("tracked", {}), "ground-truth dots": ("ground-truth dots", {}),
                "tracked, slips kept": ("tracked", {"outlier_mm": None}),
                "tracked, predicted samples counted": ("tracked", {"use_predicted": True}),
                "tracked, filled samples counted": ("tracked", {"use_filled": True}),
                "tracked, filled counted, first thresholds": (
                    "tracked", {"use_filled": True, "max_lost": 0.25, "max_lost_lips": 0.6})}
    per_frame = {}
    for src, (kind, rule) in variants.items():
        per = takes[kind]
        t0 = time.perf_counter()
        we = WarpErrors(mouth=mouth)
        reps: list = []
        data = [tracked_person_frames(pid, t, lib.person(pid).shape, person_dot_layout(lib, pid),
                                      per[pid], warp_errors=we, reports=reps,
                                      lip_correction=lip_fix.get(pid), **rule)
                for pid in persons]
        per_frame[src] = (we, reps)
        space, vis = fit_viseme_space(data, t, missing="skip")
        spaces[src] = (space, vis)
        res[src] = {"warp": we.summary(), "variance_explained": float(space.explained.sum()),
                    "open_aperture_ratio": open_aperture_ratio(data, we),
                    "frames_kept": int(sum(r.kept for r in reps)),
                    "dots_left_out_share": float(np.average([r.lost_share for r in reps],
                                                            weights=[r.kept for r in reps])),
                    "slips": int(sum(r.slips for r in reps)),
                    "seconds": time.perf_counter() - t0}
    # the ground-truth dots' warp on the frames the tracked build kept
    we_gt, _ = per_frame["ground-truth dots"]
    we_tr, reps_tr = per_frame["tracked"]
    same = WarpErrors()
    for i, rep in enumerate(reps_tr):
        same.face.append(np.delete(we_gt.face[i], rep.dropped, axis=0))
        same.lips.append(np.delete(we_gt.lips[i], rep.dropped, axis=0))
    res["ground-truth dots"]["warp_on_tracked_kept_frames"] = same.summary()
    # the same persons and sentences through the library's own ground-truth path, and the skin
    for src in ("dots", "skin"):
        data = library_training_data(lib, persons=persons, sentences=sentences, source=src,
                                     inner_lips=not args.plain_warp)
        spaces[f"library {src}"] = fit_viseme_space(data, t, missing="skip")
        res[f"library {src}"] = {"variance_explained":
                                 float(spaces[f"library {src}"][0].explained.sum())}
    held = library_training_data(lib, persons=persons, sentences="heldout", source="skin")
    heldout = {d.person_id: true_visemes(d) for d in held}
    res["heldout_frames"] = int(sum(d.n_frames for d in held))
    ref_space = spaces["ground-truth dots"][0]
    for name, (space, vis) in spaces.items():
        r = res.setdefault(name, {})
        r["visemes_heldout"] = viseme_errors(space, vis, heldout, t)
        r["heldout_skin_reconstruction"] = reconstruction_errors(space, held, t)
        r["ica_vs_gt_dots"] = mode_similarity(space.components, ref_space.components)
        r["pca_subspace_vs_gt_dots"] = subspace_similarity(space.pca_components,
                                                           ref_space.pca_components)
    a, b = res["tracked"], res["ground-truth dots"]
    res["ratios_tracked_over_gt"] = {
        "warp_lip_vertex_error": a["warp"]["lip_vertex_error_mm"] / b["warp"]["lip_vertex_error_mm"],
        "warp_lips_mean": a["warp"]["lips_mean_mm"] / b["warp"]["lips_mean_mm"],
        "warp_face_mean": a["warp"]["face_mean_mm"] / b["warp"]["face_mean_mm"],
        "variance_explained": a["variance_explained"] / b["variance_explained"],
        "viseme_lips": a["visemes_heldout"]["lips_mm"] / b["visemes_heldout"]["lips_mm"],
        "viseme_face": a["visemes_heldout"]["face_mm"] / b["visemes_heldout"]["face_mm"]}
    res["load_after"] = os.getloadavg()
    text = json.dumps(res, indent=1, default=float)
    print(text)
    if args.json:
        args.json.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
