"""Accuracy and speed of the Remesh stage (fit the head template to a scan).

Run: ``python benchmarks/bench_remesh.py [--persons N] [--no-baseline]`` (the ICT part needs
../shared/data or $VISEME_STUDIO_DATA; the baseline needs ``pip install trimesh``).

* **Library scans** (ground truth known): each reference person's simulated cylindrical scan
  (scanner noise, dropouts, a random sitting pose): mean and 95th-percentile vertex error over
  the skin, over the face region, at the feature points, in mm and as % of the head width; with
  the detected landmarks and with the true landmarks (what a technician's corrections could give
  at best).
* **Real meshes**: the ICT neutral and identity000 OBJ (cm, y up) and the same rescaled to metres
  and turned Z-up (written as PLY): the import's guess, the error of the fitted feature points
  against the ICT model's 68 landmarks, and the mean distance of the fitted face to the ICT
  surface, after the automatic fit and after correcting the three worst landmarks as the tab would
  (moved to the true landmark, snapped onto the scan).
* **Baseline**: ``trimesh.registration.nricp_amberg`` from the same start (the landmarks'
  similarity alignment) with the same landmarks on the same scans: error and time, and the ratio.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from app.datasets import dataset  # noqa: E402
from app.io.library_io import build_default_library  # noqa: E402
from app.io.scans.load import load_any_scan  # noqa: E402
from app.io.scans.meshes import read_mesh, write_ply  # noqa: E402
from app.io.template_io import load_builtin_template  # noqa: E402
from app.model.head.template import FP_TO_MULTIPIE68, apply_transform  # noqa: E402
from app.model.remesh.fit import (  # noqa: E402
    RemeshSession,
    _weighted_similarity,
    anchor_positions,
    vertex_errors,
)
from app.model.remesh.scan import simulate_neutral_scan  # noqa: E402
from app.model.remesh.surface_distance import point_mesh_distance  # noqa: E402


def _baseline(template, scan, names, targets, start):
    """nricp_amberg of the template (started at ``start`` (n, 3)) onto the scan's surface."""
    import trimesh
    from trimesh.registration import nricp_amberg

    v, q, _uv = scan.to_mesh()
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    target = trimesh.Trimesh(v, tris, process=False)
    tri = template.triangles()
    used = np.unique(tri)                       # vertices no face uses would make it singular
    remap = -np.ones(template.n_vertices, dtype=np.int64)
    remap[used] = np.arange(len(used))
    src = trimesh.Trimesh(np.asarray(start)[used], remap[tri], process=False)
    keep = [k for k, n in enumerate(names) if remap[template.feature_points[n]] >= 0]
    lm = np.array([remap[template.feature_points[names[k]]] for k in keep])
    t0 = time.perf_counter()
    out = nricp_amberg(src, target, source_landmarks=lm,
                       target_positions=np.asarray(targets)[keep], use_faces=False,
                       distance_threshold=10.0)
    dt = time.perf_counter() - t0
    res = np.array(start, dtype=np.float64)
    res[used] = np.asarray(out)
    return res, dt


def library_part(n_persons: int, baseline: bool) -> None:
    lib = build_default_library()
    tmpl = lib.template
    rows, rows_o, rows_b, times, times_b = [], [], [], [], []
    det_err: dict[str, list[float]] = {}
    print(f"Library scans ({n_persons} reference persons, seed 0; errors in mm, % of head width)")
    print(f"  {'person':<7} {'mean':>6} {'p95':>6} {'face':>6} {'FPs':>6} {'%':>5} {'time s':>7}"
          f" | true landmarks: {'mean':>6} {'%':>5}" + (" | nricp: mean   %   time s"
                                                       if baseline else ""))
    for p in lib.references[:n_persons]:
        tm = lib.person_template(p.id)
        scan = simulate_neutral_scan(tm, seed=0)
        truth = apply_transform(np.array(scan.meta["head_to_scanner"]), tm.vertices)
        t0 = time.perf_counter()
        ses = RemeshSession(tmpl, scan)
        res = ses.fit()
        dt = time.perf_counter() - t0
        e = vertex_errors(tmpl, res.skin_scan, truth)
        names = list(ses.detection.features)
        true_lm = apply_transform(np.array(scan.meta["head_to_scanner"]),
                                  anchor_positions(tm, names))
        eo = vertex_errors(tmpl, ses.fit(dict(zip(names, true_lm, strict=True))).skin_scan,
                           truth)
        for k, n in enumerate(names):
            det_err.setdefault(n, []).append(
                float(np.linalg.norm(ses.detection.features[n].position - true_lm[k])))
        rows.append(e)
        rows_o.append(eo)
        times.append(dt)
        line = (f"  {p.id:<7} {e['mean_mm']:6.2f} {e['p95_mm']:6.2f} {e['face_mean_mm']:6.2f} "
                f"{e['fp_mean_mm']:6.2f} {e['mean_pct']:5.2f} {dt:7.2f} | "
                f"{'':>16}{eo['mean_mm']:6.2f} {eo['mean_pct']:5.2f}")
        if baseline:
            det = [ses.detection.features[n].position for n in names]
            lm_names = [n for n in names if n not in ("3.5", "3.6")]
            lm_pos = [ses.detection.features[n].position for n in lm_names]
            src = np.array([tmpl.vertices[tmpl.feature_points[n]] for n in names])
            r, s, t = _weighted_similarity(src, np.array(det), np.ones(len(names)))
            start = s * tmpl.vertices @ r.T + t
            b, tb = _baseline(tmpl, scan, lm_names, lm_pos, start)
            eb = vertex_errors(tmpl, b, truth)
            rows_b.append(eb)
            times_b.append(tb)
            line += f" | {eb['mean_mm']:11.2f} {eb['mean_pct']:5.2f} {tb:7.2f}"
        print(line, flush=True)

    def avg(rs, k):
        return float(np.mean([r[k] for r in rs]))

    print(f"  {'mean':<7} {avg(rows, 'mean_mm'):6.2f} {avg(rows, 'p95_mm'):6.2f} "
          f"{avg(rows, 'face_mean_mm'):6.2f} {avg(rows, 'fp_mean_mm'):6.2f} "
          f"{avg(rows, 'mean_pct'):5.2f} {np.mean(times):7.2f} | {'':>16}"
          f"{avg(rows_o, 'mean_mm'):6.2f} {avg(rows_o, 'mean_pct'):5.2f}"
          + (f" | {avg(rows_b, 'mean_mm'):11.2f} {avg(rows_b, 'mean_pct'):5.2f} "
             f"{np.mean(times_b):7.2f}" if baseline else ""))
    if baseline:
        print(f"  ratio nricp / ours: error {avg(rows_b, 'mean_mm') / avg(rows, 'mean_mm'):.2f}, "
              f"time {np.mean(times_b) / np.mean(times):.1f}x (ours includes feature detection)")
    print("  detection error (mm, median over persons): " + ", ".join(
        f"{n} {np.median(v):.2f}" for n, v in sorted(det_err.items(), key=lambda kv: [
            int(x) for x in kv[0].split(".")])))
    # speed of an interactive re-fit (after a landmark move) and of the first fit
    ses = RemeshSession(tmpl, scan)
    moved = {"8.3": ses.detection.features["8.3"].position + np.array([2.0, 1.0, 0.0])}
    t_re = []
    for _ in range(5):
        t0 = time.perf_counter()
        ses.fit(moved)
        t_re.append(time.perf_counter() - t0)
    v, _q, _uv = scan.to_mesh()
    print(f"  speed: first fit (features + fit) median {np.median(times):.2f} s on a scan of "
          f"{len(v)} samples; re-fit after a landmark move median {np.median(t_re):.2f} s "
          f"(load {os.getloadavg()[0]:.1f})")
    head = avg(rows, "head_width_mm")
    print(f"  head width (without ears) {head:.0f} mm; target: mean under 1 % "
          f"({head / 100:.2f} mm)")


def _ict_truth(mesh_v_mm: np.ndarray, names):
    lm = np.load(dataset("ict-facekit") / "ict_face_model_light.npz")["landmarks_multipie68"]
    return {n: mesh_v_mm[list(lm[list(FP_TO_MULTIPIE68[n])])].mean(axis=0) for n in names}


def _surface_distance(points: np.ndarray, v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    from app.model.head.template import quads_to_triangles

    return point_mesh_distance(points, v, quads_to_triangles(np.asarray(faces)))


def ict_part(baseline: bool) -> None:
    d = dataset("ict-facekit")
    if d is None:
        print("ICT part skipped: ../shared/data/ict-facekit not found")
        return
    tmpl = load_builtin_template()
    face = tmpl.regions["face"]
    lm_names = [n for n in FP_TO_MULTIPIE68 if n in tmpl.feature_points]
    print("\nReal meshes: ICT Face Model OBJs (landmark error: fitted FPs vs the ICT 68 "
          "landmarks, mm; surface: mean distance of the fitted face vertices to the ICT mesh)")
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("generic_neutral_mesh", "identity000"):
            obj = d / f"{name}.obj"
            mesh = read_mesh(obj)
            # the same head in metres, Z up (x left, -y = forward... y forward), as PLY
            rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)  # y up -> z up
            ply = Path(tmp) / f"{name}_m_zup.ply"
            write_ply(ply, mesh.vertices @ rot.T / 100.0, mesh.faces)
            for path, label in ((obj, "OBJ cm y-up"), (ply, "PLY m z-up")):
                t0 = time.perf_counter()
                scan, guess = load_any_scan(path)
                t_imp = time.perf_counter() - t0
                # ground truth in the scan frame: the file's vertices in mm, head frame
                from app.io.scans.load import UNITS_MM, frame_matrix

                mv = read_mesh(path).vertices @ frame_matrix(guess.up, guess.forward).T * \
                    UNITS_MM[guess.unit]
                truth = _ict_truth(mv, lm_names)
                t1 = time.perf_counter()
                ses = RemeshSession(tmpl, scan)
                res = ses.fit()
                t_fit = time.perf_counter() - t1
                fitted = anchor_positions(tmpl, lm_names, res.skin_scan)
                err = {n: float(np.linalg.norm(fitted[k] - truth[n]))
                       for k, n in enumerate(lm_names)}
                sd = _surface_distance(res.skin_scan[face], mv, mesh.faces)
                # correct the three worst detected landmarks as the tab would: drop each at the
                # true point, snapped onto the scan along its cylinder ray
                det = [n for n in ses.detection.features if n in truth]
                worst = sorted(det, key=lambda n: -err[n])[:3]
                fixes = {n: _snap(scan, truth[n]) for n in worst}
                res2 = ses.fit(fixes)
                fitted2 = anchor_positions(tmpl, lm_names, res2.skin_scan)
                err2 = {n: float(np.linalg.norm(fitted2[k] - truth[n]))
                        for k, n in enumerate(lm_names)}
                sd2 = _surface_distance(res2.skin_scan[face], mv, mesh.faces)
                det_err = [err[n] for n in det]
                det_err2 = [err2[n] for n in det]
                print(f"  {name} ({label}): import {guess.describe()} in {t_imp:.2f} s; fit "
                      f"{t_fit:.2f} s")
                print(f"    automatic: detected landmarks median {np.median(det_err):.2f} max "
                      f"{np.max(det_err):.2f} mm; all {len(lm_names)} FPs median "
                      f"{np.median(list(err.values())):.2f} mm; face surface mean "
                      f"{sd.mean():.2f} mm (p95 {np.percentile(sd, 95):.2f})")
                print(f"    after fixing {', '.join(worst)}: detected landmarks median "
                      f"{np.median(det_err2):.2f} max {np.max(det_err2):.2f} mm; all FPs median "
                      f"{np.median(list(err2.values())):.2f} mm; face surface mean "
                      f"{sd2.mean():.2f} mm (p95 {np.percentile(sd2, 95):.2f})", flush=True)
                if baseline and label.startswith("OBJ"):
                    names = list(ses.detection.features)
                    src = np.array([tmpl.vertices[tmpl.feature_points[n]] for n in names])
                    pos = np.array([ses.detection.features[n].position for n in names])
                    r, s, t = _weighted_similarity(src, pos, np.ones(len(names)))
                    nm = [n for n in names if n not in ("3.5", "3.6")]
                    b, tb = _baseline(tmpl, scan, nm, [ses.detection.features[n].position
                                                       for n in nm],
                                      s * tmpl.vertices @ r.T + t)
                    fb = anchor_positions(tmpl, lm_names, b)
                    eb = [float(np.linalg.norm(fb[k] - truth[n])) for k, n in enumerate(lm_names)]
                    sdb = _surface_distance(b[face], mv, mesh.faces)
                    print(f"    nricp_amberg (same landmarks): all FPs median {np.median(eb):.2f}"
                          f" mm; face surface mean {sdb.mean():.2f} mm; {tb:.2f} s")


def _snap(scan, p):
    a, y, _r = scan.cylindrical_coords(np.asarray(p).reshape(1, 3))[0]
    r = scan.radius_at(np.array([a]), np.array([y]))[0]
    if not np.isfinite(r):
        return np.asarray(p, dtype=float)
    return np.array([scan.axis_x + r * np.sin(a), y, scan.axis_z + r * np.cos(a)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--persons", type=int, default=10)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--no-ict", action="store_true")
    args = ap.parse_args()
    baseline = not args.no_baseline
    if baseline:
        try:
            import trimesh  # noqa: F401
        except ImportError:
            print("baseline skipped: trimesh is not installed (pip install trimesh)")
            baseline = False
    print(f"load average {os.getloadavg()[0]:.1f} at start")
    if args.persons > 0:
        library_part(args.persons, baseline)
    if not args.no_ict:
        ict_part(baseline)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
