"""Viseme Space figures (issue 8), from one command on the built-in reference library.

Run: ``python benchmarks/bench_viseme_space.py`` (about 2-4 minutes on the 2-core machine).

* the build itself (the two steps of ``build_viseme_space``: 10 persons x 10 train sentences,
  dots -> RBF warp, then PCA 16 -> whitening -> FastICA -> visemes), timed, and the stored size
  in a project;
* the RBF warp from the ground-truth 3D dots (head motion removed from the dots) against the
  ground-truth skin of the same frames, train and held-out sentences: mean and 95th percentile
  vertex error on the face and on the lips, lip vertex error (the build's warp: lips separate and
  the inner-lip correction of :mod:`app.model.viseme_space.lip_model`, each person's fitted on
  the other persons); in the same run (held-out sentences) the warp without the inner-lip
  correction (before issue 20) and, as the baseline, without the upper/lower lip separation;
* variance explained by the 16 components; reconstruction error of held-out-sentence frames;
* locality of the PCA and ICA modes (share of a mode's energy in its most-moved region);
* personalisation, leaving one reference person out: the person's visemes predicted from the
  other nine through its Face Space weights vs the mean of the nine and the most similar person,
  on the default library (``style_face_share`` 0.5: half of each person's speaking style follows
  the face) and on libraries built with the other shares of ``--face-shares`` (default 0: the
  style independent of the face), so the benefit of physiognomy is measured, not assumed;
* pictures of the 16 ICA and 16 PCA modes (+3 SD on the generic head, heat map of the
  displacement) into ``docs/img/`` (``--no-pictures`` to skip).

Nothing here depends on the speech simulator's dynamics: re-run it after the simulator changes.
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
from app.io.project.document import Project  # noqa: E402
from app.io.project.viseme_space import save_viseme_space, stored_bytes  # noqa: E402
from app.model.studio.library import STYLE_FACE_SHARE, simulate_performance  # noqa: E402
from app.model.viseme_space import warp as dw  # noqa: E402
from app.model.viseme_space.figures import (  # noqa: E402
    locality_table,
    personalisation_loo,
    reconstruction_errors,
)
from app.model.viseme_space.regions import face_regions, region_energy  # noqa: E402
from app.model.viseme_space.space import fit_viseme_space, one_blas_thread  # noqa: E402
from app.model.viseme_space.training import (  # noqa: E402
    PersonFrames,
    WarpErrors,
    library_lip_corrections,
    library_training_data,
    person_dot_layout,
)

REPO = Path(__file__).resolve().parents[1]


BUILD = "the build's warp (lips separate, inner-lip correction)"


def _fmt(e: dict) -> str:
    return (f"face mean {e['face_mean_mm']:.2f} / p95 {e['face_p95_mm']:.2f} mm, lips mean "
            f"{e['lips_mean_mm']:.2f} / p95 {e['lips_p95_mm']:.2f} mm, lip vertex error "
            f"{e['lip_vertex_error_mm']:.2f} mm")


def warp_pass(lib, persons, split: str):
    """Held-out frames (dots warp) and the warp errors of the lifted and the plain warp."""
    t = lib.template
    tris = t.triangles()
    face, lips = t.regions["face"], t.regions["lips"]
    mouth = t.vertices[lips].mean(axis=0)
    names = (BUILD, "lips separate, no inner-lip correction", "no lip separation (baseline)")
    errs = {name: WarpErrors() for name in names}
    corrections = library_lip_corrections(lib, {pid: person_dot_layout(lib, pid)
                                                for pid in persons})
    frames = []
    for pid in persons:
        p = lib.person(pid)
        lay = person_dot_layout(lib, pid)
        nd = lay.positions(p.shape, tris)
        side = dw.dot_side(t, lay)
        plain = dw.make_dot_warp(t, p.shape, nd, side)
        warps = dict(zip(names, (plain.with_lips(corrections[pid]), plain,
                                 dw.make_dot_warp(t, p.shape, nd, side, lip_gap_mm=0.0)),
                         strict=True))
        defs, labels, takes = [], [], []
        for k, s in enumerate(lib.sentences_of(split)):
            perf = simulate_performance(lib, pid, s.id)
            pose = perf.head_pose
            world = np.matmul(perf.skin, np.swapaxes(pose[:, :3, :3], 1, 2)) + pose[:, None, :3, 3]
            dots, _ = dw.remove_head_motion(lay.positions(world, tris), nd, mouth_centre=mouth)
            for name, w in warps.items():
                d = w.deformation(dots)
                errs[name].add(p.shape + d, perf.skin, face, lips)
                if name == BUILD:
                    defs.append(d.astype(np.float32))
            labels += perf.visemes
            takes.append(np.full(perf.n_frames, k))
        frames.append(PersonFrames(pid, p.shape, np.concatenate(defs), labels,
                                   np.concatenate(takes)))
    return frames, errs


def mode_pictures(space, template, out_dir: Path) -> list[Path]:
    from app.render.viseme_render import render_faces_png

    written = []
    for kind, modes, names in (("ica", space.components, space.names),
                               ("pca", space.pca_components,
                                [f"PCA {k + 1} ({100 * e:.1f} %)" for k, e in
                                 enumerate(space.explained)])):
        skins, heats, titles = [], [], []
        for k in range(16):
            d = space.mean + 3.0 * modes[k]
            skins.append(template.vertices + d)
            heats.append(np.linalg.norm(3.0 * modes[k], axis=1))
            titles.append(f"{k + 1}. {names[k]}" if kind == "ica" else names[k])
        written.append(render_faces_png(template, skins, out_dir / f"viseme_modes_{kind}.png",
                                        titles=titles, heats=heats, cols=4, panel=(300, 300),
                                        view="three_quarter", height_mm=150.0))
    return written


def personalisation_pass(train, lib, persons, seed: int, share: float) -> dict:
    """Leave-one-out personalisation on the training frames of ``lib`` (built with style face
    share ``share``), printed; returns :func:`personalisation_loo`'s figures."""
    t0 = time.perf_counter()
    loo = personalisation_loo(train, lib.template, seed=seed)
    m = loo["methods"]
    base = m["mean of others"]
    tag = " (the default)" if abs(share - STYLE_FACE_SHARE) < 1e-9 else ""
    print(f"\npersonalisation at style face share {share:g}{tag}, leaving one of {len(persons)} "
          f"persons out (mean vertex error of its 20 visemes; {time.perf_counter() - t0:.0f} s):")
    for name, e in m.items():
        print(f"  {name:16s} lips {e['lips_mm']:.2f} mm ({e['lips_mm'] / base['lips_mm']:.2f}x "
              f"the mean of the others), face {e['face_mm']:.2f} mm "
              f"({e['face_mm'] / base['face_mm']:.2f}x)")
    print("  target: personalised <= 0.8x the mean of the others")
    w_lo = min(x["weights_min"] for x in loo["per_person"])
    w_hi = max(x["weights_max"] for x in loo["per_person"])
    print(f"  Face Space weights of the left-out persons range {w_lo:+.2f} .. {w_hi:+.2f}")
    loo["style_face_share"] = share
    return loo


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-pictures", action="store_true")
    ap.add_argument("--pictures", type=Path, default=REPO / "docs" / "img")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--face-shares", default="0", metavar="S,S",
                    help="personalisation also on libraries built with these style face "
                         "shares (comma-separated, 0..1; '' for none; default: 0)")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    load = os.getloadavg()[0]
    print(f"load average at start {load:.1f} (2 cores)")
    lib = build_default_library()
    persons = [p.id for p in lib.references]
    out: dict = {"load_start": load}

    # 1. the build: the two steps of build_viseme_space (training frames from the dots, then the
    # fit), timed separately and kept for the leave-one-out evaluation
    werr = WarpErrors()
    t0 = time.perf_counter()
    with one_blas_thread():
        train = library_training_data(lib, persons=persons, warp_errors=werr)
    t_data = time.perf_counter() - t0
    space, vis = fit_viseme_space(train, lib.template, seed=args.seed)
    t_build = time.perf_counter() - t0
    space.info["data_seconds"] = t_data
    proj = Project.new("bench")
    save_viseme_space(proj, space, vis, np.stack([lib.person(p).shape for p in persons]))
    with tempfile.TemporaryDirectory() as d:
        path = proj.save(Path(d) / "bench.vsproj")
        disk = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    n_train = len(lib.sentences_of("train"))
    print(f"\nbuild: {len(persons)} persons x {n_train} train sentences, {space.info['frames']} "
          f"frames: {t_build:.1f} s (dots, warps and frames {space.info['data_seconds']:.1f} s, "
          f"PCA + ICA + visemes {space.info['fit_seconds']:.1f} s; target < 30 s); load now "
          f"{os.getloadavg()[0]:.1f}")
    print(f"stored: {stored_bytes(proj) / 2**20:.2f} MiB of arrays, {disk / 2**20:.2f} MiB on "
          f"disk (project folder)")
    out.update(build_s=t_build, data_s=space.info["data_seconds"],
               fit_s=space.info["fit_seconds"], stored_bytes=stored_bytes(proj), disk_bytes=disk)

    # 2. warp against ground truth, with the baseline (held-out sentences)
    with one_blas_thread():
        held, werr_held = warp_pass(lib, persons, "heldout")
    print("\nRBF warp from ground-truth dots vs ground-truth skin:")
    out["warp"] = {}
    for split, errs in (("train", {BUILD: werr}), ("held-out", werr_held)):
        for name, e in errs.items():
            s = e.summary()
            out["warp"][f"{split}: {name}"] = s
            print(f"  {split:8s} {name:30s} ({s['frames']} frames): {_fmt(s)}")
    a = out["warp"]["held-out: lips separate, no inner-lip correction"]
    b = out["warp"]["held-out: no lip separation (baseline)"]
    print(f"  ratio lips separate / baseline (held-out): lips mean "
          f"{a['lips_mean_mm'] / b['lips_mean_mm']:.2f}, lip vertex error "
          f"{a['lip_vertex_error_mm'] / b['lip_vertex_error_mm']:.2f}")

    # 3. variance, held-out reconstruction
    r = reconstruction_errors(space, held, lib.template)
    print(f"\nvariance explained by 16 components: {100 * space.info['variance_explained']:.2f} %"
          f" (paper: 98.5 %); first six: "
          + ", ".join(f"{100 * e:.1f}" for e in space.explained[:6])
          + f"; the persons' rank-16 factorisations (the PCA's input) keep "
            f"{100 * space.info['person_factor_kept']:.3f} % of their variance")
    print(f"held-out sentences ({r['frames']} frames) through Viseme Space and back: {_fmt(r)}")
    out.update(variance_explained=space.info["variance_explained"], heldout_reconstruction=r)

    # 4. locality
    rows = locality_table(space, lib.template)
    ica = float(np.mean([x["ica_share"] for x in rows]))
    pca = float(np.mean([x["pca_share"] for x in rows]))
    print(f"\nlocality (share of a mode's displacement energy in its most-moved region): mean ICA "
          f"{ica:.2f}, PCA {pca:.2f} (ratio {ica / pca:.2f}); ICA modes more local than the PCA "
          f"mode of the same rank: {sum(x['ica_share'] > x['pca_share'] for x in rows)}/16")
    for x in rows:
        print(f"  {x['k'] + 1:2d} {x['name']:<40s} {x['ica_region']:<11s} {x['ica_share']:.2f} | "
              f"PCA {x['pca_region']:<11s} {x['pca_share']:.2f}")
    rounding = [x for x in rows if "lip rounding" in x["name"] or "lips round" in x["name"]]
    regions = face_regions(lib.template)
    for x in rounding:
        sh = region_energy(space.components[x["k"]], regions)
        mouth = sh["upper lip"] + sh["lower lip"] + sh["lip corners"]
        print(f"  lip rounding: component {x['k'] + 1} '{x['name']}': {100 * mouth:.0f} % of its "
              f"energy on the lips and corners, {100 * sh['jaw/chin']:.0f} % on the jaw/chin")
        out.setdefault("rounding", []).append({"k": x["k"], "mouth_share": mouth,
                                               "jaw_share": sh["jaw/chin"]})
    if not rounding:
        print("  lip rounding: no component named so")
    share = np.asarray(space.info["person_share"])
    print(f"  components carried mostly (> 50 %) by one person's frames: "
          f"{int(np.sum(share.max(axis=0) > 0.5))}/16")
    out.update(locality_ica=ica, locality_pca=pca, modes=rows)
    other, _ = fit_viseme_space(train, lib.template, seed=args.seed + 1)
    a = space.components.reshape(16, -1)
    b = other.components.reshape(16, -1)
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    print(f"  a second build with seed {args.seed + 1}: same order and names "
          f"{other.names == space.names}, cosine of component k with component k: min "
          f"{cos.min():.4f}")
    out["seed_cosine_min"] = float(cos.min())

    # 5. personalisation, leave one out, at the library's style face share and at the others
    shares = [float(x) for x in args.face_shares.split(",") if x.strip()]
    lib_share = float(lib.meta.get("style_face_share", STYLE_FACE_SHARE))
    out["personalisation"] = personalisation_pass(train, lib, persons, args.seed, lib_share)
    out["personalisation_by_share"] = {lib_share: out["personalisation"]}
    for share in shares:
        if abs(share - lib_share) < 1e-9:
            continue
        other_lib = build_default_library(style_face_share=share)
        with one_blas_thread():
            other_train = library_training_data(other_lib, persons=persons)
        out["personalisation_by_share"][share] = personalisation_pass(
            other_train, other_lib, persons, args.seed, share)

    if not args.no_pictures:
        paths = mode_pictures(space, lib.template, args.pictures)
        print("\npictures: " + ", ".join(str(p) for p in paths))
    total = time.perf_counter() - t_all
    print(f"\ntotal {total:.0f} s; load average at the end {os.getloadavg()[0]:.1f}")
    out["total_s"] = total
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
