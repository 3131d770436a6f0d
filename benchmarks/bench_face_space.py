"""Face Space figures (issue 7): reconstruction, attribute independence, projection, speed.

Run: ``python benchmarks/bench_face_space.py [--ict] [--plot docs/img/face_space_loo.png]
[--speed-only | --sweep-only]``
(``--ict`` adds the ICT Face Model population; needs ../shared/data/ict-facekit).

* Leave-one-out reconstruction: for each of the 40 faces, the Face Space of the other 39 (the
  product's :func:`fit_pca`), the left-out face encoded with the first k components and decoded;
  shape error = mean per-vertex distance on the skin (mm), texture error = RMS over texels and
  channels (grey levels), against k. k = 0 is the mean face: the baseline.
* Attribute independence on held-out faces (5 folds): the Face Space and its attributes are
  learned on 32 faces; each of the 8 held-out faces is moved +2 SD along gender (then age); the
  change of every label is judged by an independent predictor, ridge regression of the labels on
  the raw skin coordinates trained on the same 32 faces (a different model from the one that
  made the directions), in label SDs. Baseline: directions from one regression per label
  (Blanz & Vetter's formula applied to each label alone), which leak correlated labels.
* Projection onto the 10 reference persons: each reference person's weight on itself and the
  largest |weight| on another; for the 30 other faces, the RMS residual of the affine projection
  against the best single reference person and against the mean of the references.
* Attribute sweep (issue 25 item 15): the average face moved along age (and gender) from the
  youngest to the oldest label of the population, against the data's own change: the mean face of
  the oldest third minus that of the youngest third, scaled to the same span of years (mm of
  vertex displacement: largest, RMS over the skin, cosine between the two fields) and, where the
  library's shape model knows it, the displacement the population was generated with; plus the
  head height (skin's vertical extent) and lower face length (subnasale to chin) at both ends.
* Responsiveness: a slider value change to updated vertices (attribute move + decoding skin,
  parts and jaw pivots in float32, the tab's drag path; float64 beside it), median of 200; and to a rendered frame in an off-screen 800 x 800 view
  (vertices moved in place + render), median of 20 (and the fastest: the machine is shared);
  baseline: rebuilding the head's actors.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.io import face_space_io as fio  # noqa: E402
from app.model.face_space.space import (  # noqa: E402
    build_face_space,
    fit_pca,
    load_attribute_specs,
    population_from_library,
)


def loo(pop, max_k: int | None = None) -> dict:
    n = pop.n_faces
    n_skin = pop.layout[0][1]
    ks = list(range(0, (max_k or n - 1) + 1))
    shape_err = np.zeros((n, len(ks)))
    tex_err = np.zeros((n, len(ks))) if pop.textures is not None else None
    for i in range(n):
        keep = [j for j in range(n) if j != i]
        s = fit_pca(pop.shapes[keep])
        c = s.encode(pop.shapes[i])
        truth = pop.shapes[i, : 3 * n_skin].reshape(n_skin, 3)
        for a, k in enumerate(ks):
            rec = s.decode(c[:k])[: 3 * n_skin].reshape(n_skin, 3)
            shape_err[i, a] = np.linalg.norm(rec - truth, axis=1).mean()
        if tex_err is not None:
            x = pop.textures.reshape(n, -1).astype(np.float32)
            t = fit_pca(x[keep])
            ct = ((x[i] - t.mean) @ t.components.T) / t.sd
            for a, k in enumerate(ks):
                kk = min(k, t.n_components)
                rec = t.mean + (ct[:kk] * t.sd[:kk]) @ t.components[:kk]
                tex_err[i, a] = np.sqrt(np.mean((np.clip(rec, 0, 255) - x[i]) ** 2))
        print(f"  leave-one-out {i + 1}/{n}", end="\r", flush=True)
    print()
    out = {"k": ks, "shape_mm": shape_err.mean(axis=0).tolist()}
    if tex_err is not None:
        out["texture_grey"] = tex_err.mean(axis=0).tolist()
    return out


def independence(pop, folds: int = 5, seed: int = 0) -> dict:
    from sklearn.linear_model import RidgeCV

    specs = load_attribute_specs()
    names = [s.name for s in specs]
    n = pop.n_faces
    n_skin = pop.layout[0][1]
    order = np.random.default_rng(seed).permutation(n)
    res = {m: {a: {b: [] for b in names} for a in names} for m in ("joint", "separate")}
    labels = np.column_stack([pop.labels[nm] for nm in names])
    for f in range(folds):
        test = order[f::folds]
        train = np.setdiff1d(order, test)
        sub = pop.subset(list(train))
        space = build_face_space(sub, attributes=specs)
        sd = labels[train].std(axis=0, ddof=1)
        skins = pop.shapes[:, : 3 * n_skin]
        judge = RidgeCV(alphas=np.logspace(-2, 5, 30)).fit(skins[train], labels[train])
        cs_train = space.coefficients
        # baseline: one regression per label, each alone
        sep = {}
        for j, nm in enumerate(names):
            lc = labels[train, j] - labels[train, j].mean()
            sep[nm] = (lc @ cs_train) / (lc @ lc)          # coefficient change per label unit
        for i in test:
            c = space.shape.encode(pop.shapes[i])
            base = judge.predict(space.shape.decode(c)[None, : 3 * n_skin])[0]
            for j, nm in enumerate(names):
                for method in ("joint", "separate"):
                    d = (space.shape.attributes[nm].direction if method == "joint"
                         else sep[nm])
                    moved = c + 2.0 * sd[j] * d
                    pred = judge.predict(space.shape.decode(moved)[None, : 3 * n_skin])[0]
                    for b, other in enumerate(names):
                        res[method][nm][other].append((pred[b] - base[b]) / sd[b])
    return {m: {a: {b: float(np.mean(v)) for b, v in row.items()} for a, row in r.items()}
            for m, r in res.items()}


def projection(space, pop) -> dict:
    refs = space.reference_skins
    self_w, other_w = [], []
    for j, rid in enumerate(space.reference_ids):
        w, _ = space.project(refs[j])
        self_w.append(w[rid])
        other_w.append(max(abs(v) for k, v in w.items() if k != rid))
    skins = pop.skins()
    rows = []
    mean_ref = refs.mean(axis=0)
    for i, fid in enumerate(pop.ids):
        if fid in space.reference_ids:
            continue
        x = skins[i]
        _, p = space.project(x)
        single = min(np.sqrt(np.mean(np.sum((x - r) ** 2, axis=1))) for r in refs)
        mean = np.sqrt(np.mean(np.sum((x - mean_ref) ** 2, axis=1)))
        rows.append((p.rms, single, mean))
    r = np.array(rows)
    return {"reference_self_weight_min": float(min(self_w)),
            "reference_other_weight_max": float(max(other_w)),
            "non_reference_faces": len(rows),
            "affine_rms_mm_median": float(np.median(r[:, 0])),
            "single_best_rms_mm_median": float(np.median(r[:, 1])),
            "mean_reference_rms_mm_median": float(np.median(r[:, 2])),
            "affine_better_than_single_share": float(np.mean(r[:, 0] < r[:, 1]))}


def _field_stats(d: np.ndarray) -> dict:
    n = np.linalg.norm(d, axis=1)
    return {"max_mm": float(n.max()), "rms_mm": float(np.sqrt(np.mean(n ** 2)))}


def attribute_sweep(space, lib, name: str = "age") -> dict:
    """The slider from the population's lowest to its highest label against the data's change."""
    from app.model.studio import population as popmod
    from app.model.studio.library import face_measures

    a = space.shape.attributes[name]
    lo, hi = space.label_range(name)
    c0 = np.zeros(space.n_shape)
    ends = [space.skin(space.with_attribute(c0, name, v)) for v in (lo, hi)]
    sweep = space.attribute_sweep(name)
    lab = np.asarray(space.labels[name], dtype=float)
    skins = np.stack([space.skin(c) for c in space.coefficients])
    low_third, high_third = lab <= np.quantile(lab, 1 / 3), lab >= np.quantile(lab, 2 / 3)
    gap = lab[high_third].mean() - lab[low_third].mean()
    data = (skins[high_third].mean(axis=0) - skins[low_third].mean(axis=0)) * (hi - lo) / gap
    cos = float(np.sum(sweep * data) / (np.linalg.norm(sweep) * np.linalg.norm(data)))
    out = {"label_range": [lo, hi], "old_slider_ends": [a.from_sd(-3.0), a.from_sd(3.0)],
           "slider": _field_stats(sweep), "data_thirds": _field_stats(data),
           "cosine_slider_data": cos}
    model = getattr(lib, "shape_model", None)
    weights = {"age": popmod.AGE, "gender": popmod.GENDER}.get(name)
    unit = {"age": 20.0, "gender": 0.5}.get(name)
    if weights is not None and getattr(model, "kind", "") == "anatomy":
        vec = np.array([weights.get(n, 0.0) for n in popmod.FIELD_NAMES])
        truth = np.einsum("f,fnd->nd", vec, model.basis) * (hi - lo) / unit
        out["generated"] = _field_stats(truth)
        out["cosine_slider_generated"] = float(np.sum(sweep * truth) / (
            np.linalg.norm(sweep) * np.linalg.norm(truth)))
    elif weights is not None and getattr(model, "kind", "") == "identity-modes":
        row = {"gender": 0, "age": 1}[name]
        truth = np.einsum("m,mnd->nd", model.directions[row], model.modes) * (hi - lo) / unit
        out["generated"] = _field_stats(truth)
        out["cosine_slider_generated"] = float(np.sum(sweep * truth) / (
            np.linalg.norm(sweep) * np.linalg.norm(truth)))
    t = space.template
    for end, skin in zip(("low", "high"), ends):
        m = face_measures(t, skin)
        out[f"head_height_mm_{end}"] = float(np.ptp(skin[:, 1]))
        if "lower_face_length" in m:
            out[f"lower_face_length_mm_{end}"] = m["lower_face_length"]
    return out


def responsiveness(space, render: bool = True) -> dict:
    c = np.zeros(space.n_shape)
    g = space.shape.attributes["gender"]
    times = []
    for k in range(200):
        t0 = time.perf_counter()
        moved = space.with_attribute(c, "gender", g.from_sd(-2.0 + 4.0 * (k % 20) / 19))
        blocks = space.live_blocks(moved)
        times.append(time.perf_counter() - t0)
    exact = []
    for k in range(50):
        t0 = time.perf_counter()
        moved = space.with_attribute(c, "gender", g.from_sd(-2.0 + 4.0 * (k % 20) / 19))
        space.shape_parts(moved)
        exact.append(time.perf_counter() - t0)
    out = {"model_update_ms": 1000 * float(np.median(times)),
           "model_update_min_ms": 1000 * float(np.min(times)),
           "model_update_float64_ms": 1000 * float(np.median(exact)),
           "vertices_updated": int(sum(b.shape[0] for b in blocks.values()))}
    if not render:
        return out
    import pyvista as pv

    from app.model.face_space.character import template_with_skin
    from app.render.head import HeadActor, set_view

    blocks = space.shape_parts(c)
    t = template_with_skin(space.template, blocks["skin"], texture=space.texture_image(None),
                           parts={n: blocks[n] for n, _ in space.layout[1:-1]},
                           jaw_pivots=blocks["jaw_pivots"])
    pl = pv.Plotter(off_screen=True, window_size=[800, 800])
    try:
        head = HeadActor(pl, t)
        pl.enable_lightkit()
        set_view(pl, t, "front")
        pl.show(auto_close=False)    # before the first show, Plotter.render() draws nothing
        frame = []
        for k in range(20):
            t0 = time.perf_counter()
            moved = space.with_attribute(c, "gender", g.from_sd(-2.0 + 4.0 * k / 19))
            b = space.live_blocks(moved)
            for name, mesh in head.part_meshes.items():
                mesh.points = b[name]
            head.update(b["skin"])
            pl.render_window.Render()
            frame.append(time.perf_counter() - t0)
        rebuild = []
        for _ in range(3):
            t0 = time.perf_counter()
            pl.clear()
            HeadActor(pl, t)
            pl.render_window.Render()
            rebuild.append(time.perf_counter() - t0)
    finally:
        pl.close()
    out["rendered_frame_ms"] = 1000 * float(np.median(frame))
    out["rendered_frame_min_ms"] = 1000 * float(np.min(frame))
    out["rebuild_actors_ms"] = 1000 * float(np.median(rebuild))
    return out


def viewer_timing(space, source: str) -> dict:
    """Slider value change to a rendered frame in the main window's 3D viewer, through the Face
    Space tab (live drag path), median of 20; needs a display (xvfb-run)."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from app.views.main_window import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    import tempfile

    win = MainWindow(settings=QSettings(str(Path(tempfile.mkdtemp()) / "s.ini"),
                                        QSettings.IniFormat))
    win.resize(1280, 820)
    win.show()
    app.processEvents()
    tab = win.tab_pages["Face Space"]
    tab.set_space(space, source)
    app.processEvents()
    viewer = win.viewer
    update = []
    for k in range(20):
        t0 = time.perf_counter()
        tab._on_slider("gender", False, -2.0 + 4.0 * k / 19, live=True)
        update.append(time.perf_counter() - t0)
    if hasattr(viewer, "flush"):
        viewer.flush()
    times = []
    for k in range(20):
        t0 = time.perf_counter()
        tab._on_slider("gender", False, -2.0 + 4.0 * k / 19, live=True)
        if hasattr(viewer, "flush"):
            viewer.flush()
        else:
            viewer.plotter.render()
        times.append(time.perf_counter() - t0)
    win.project.set_dirty(False)
    win.undo_stack.setClean()
    viewer.plotter.close()
    win.close()
    return {"viewer_frame_ms": 1000 * float(np.median(times)),
            "viewer_frame_min_ms": 1000 * float(np.min(times)),
            "tab_update_without_render_ms": 1000 * float(np.median(update)),
            "viewer_size": [viewer.plotter.width(), viewer.plotter.height()]}


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, r in results.items():
        k = r["loo"]["k"]
        axes[0].plot(k, r["loo"]["shape_mm"], marker=".", label=name)
        if "texture_grey" in r["loo"]:
            axes[1].plot(k, r["loo"]["texture_grey"], marker=".", label=name)
        k98 = r["summary"]["shape_components_98"]
        axes[0].axvline(k98, ls=":", color=axes[0].lines[-1].get_color(), lw=1)
    axes[0].set(xlabel="components kept", ylabel="mean vertex error (mm)",
                title="shape, leave-one-out (dotted: 98 % of the variance)")
    axes[1].set(xlabel="components kept", ylabel="RMS error (grey levels)",
                title="texture, leave-one-out")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def run(name: str, lib, render: bool, viewer: bool = False, only_speed: bool = False,
        sweep_only: bool = False) -> dict:
    print(f"== {name}: {len(lib.persons)} faces, {lib.template.n_vertices} skin vertices")
    t0 = time.perf_counter()
    pop = population_from_library(lib, texture_size=256)
    space = build_face_space(pop)
    build_s = time.perf_counter() - t0
    out = {"summary": space.summary(), "build_with_textures_s": build_s}
    print(json.dumps(out["summary"]))
    out["projection"] = projection(space, pop)
    print(json.dumps(out["projection"], indent=1))
    out["sweep"] = {n: attribute_sweep(space, lib, n) for n in ("age", "gender")}
    print(json.dumps(out["sweep"], indent=1))
    if sweep_only:
        return out
    out["responsiveness"] = responsiveness(space, render)
    if viewer:
        out["responsiveness"].update(viewer_timing(space, "ict" if "ICT" in name else "builtin"))
    print(json.dumps(out["responsiveness"], indent=1))
    if only_speed:
        return out
    out["independence"] = independence(pop)
    for m, r in out["independence"].items():
        for a, row in r.items():
            print(f"  {m:8s} +2 SD {a:9s} -> " + "  ".join(f"{b} {v:+.3f} SD"
                                                         for b, v in row.items()))
    out["loo"] = loo(pop)
    lo = out["loo"]
    ks = [k for k in (0, 1, 2, 5, 10, 20, len(lo["k"]) - 1) if k < len(lo["k"])]
    print("  LOO shape mm: " + "  ".join(f"k={k}: {lo['shape_mm'][k]:.2f}" for k in ks))
    if "texture_grey" in lo:
        print("  LOO texture : " + "  ".join(f"k={k}: {lo['texture_grey'][k]:.2f}" for k in ks))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ict", action="store_true", help="add the ICT Face Model population")
    ap.add_argument("--plot", type=Path, help="write the leave-one-out plot here (PNG)")
    ap.add_argument("--json", type=Path, help="write all figures here")
    ap.add_argument("--no-render", action="store_true", help="skip the rendered-frame timing")
    ap.add_argument("--viewer", action="store_true",
                    help="also time the main window's viewer through the tab (needs a display)")
    ap.add_argument("--speed-only", action="store_true",
                    help="only the projection and responsiveness figures")
    ap.add_argument("--sweep-only", action="store_true",
                    help="only the summary and the attribute sweep (age, gender)")
    args = ap.parse_args()
    kw = {"render": not args.no_render, "viewer": args.viewer, "only_speed": args.speed_only,
          "sweep_only": args.sweep_only}
    results = {"built-in": run("built-in library", fio.open_population_library(), **kw)}
    if args.ict:
        results["ICT"] = run("ICT Face Model population", fio.open_population_library(ict=True),
                             **kw)
    if args.plot and not (args.speed_only or args.sweep_only):
        plot(results, args.plot)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
