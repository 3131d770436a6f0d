"""The demo's first stages: the new face's scan, its remesh, its Face Space weights, the
reference persons' takes (rendered by the capture simulator, tracked) and Viseme Space built
from the tracked dots.

Each stage calls the code the stage's command calls (``library export-scan``, ``remesh``,
``face-space project``, ``library render`` + ``track``, ``viseme-space build --takes``) and
computes its figures with the functions the stage benchmarks use (``bench_remesh``,
``bench_track``, ``bench_viseme_tracked``, ``bench_viseme_space``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.demo.cache import StageCache
from app.demo.config import DemoConfig

#: Source files whose change makes a stage run again (besides its inputs).
STUDIO = ("app/model/studio", "app/model/head", "app/io/library_io.py")
HERE = ("app/demo/capture_stages.py",)
CODE = {
    "scan": STUDIO + ("app/model/remesh/scan.py", "app/io/scans/cylindrical.py"),
    "remesh": STUDIO + HERE + ("app/model/remesh", "app/io/scans", "app/model/face_space/character.py"),
    "face_space": STUDIO + HERE + ("app/model/face_space",),
    "take": STUDIO + ("app/render/capture_sim.py", "app/capture", "app/io/markers.py"),
    "viseme_space": STUDIO + HERE + ("app/model/viseme_space", "app/io/takes.py",
                              "app/io/speech_model.py"),
}


@dataclass
class Context:
    """What every stage gets: the configuration, the cache, the library, a log."""

    cfg: DemoConfig
    cache: StageCache
    library: object
    log: object = print
    data: dict = field(default_factory=dict)     # stage outputs of this run, by name

    @property
    def face_id(self) -> str:
        if self.cfg.face:
            return self.cfg.face
        others = [p.id for p in self.library.persons if not p.is_reference]
        return others[0]


def _character_project(folder: Path, character) -> Path:
    from app.io.project.characters import save_character
    from app.io.project.document import Project

    p = Project.new(character.name)
    save_character(p, character)
    return p.save(folder / "character.vsproj")


def load_stage_character(folder: Path, name: str, template=None):
    from app.io.project.characters import load_character
    from app.io.project.document import Project

    return load_character(Project.load(folder / "character.vsproj"), name, template)


# ------------------------------------------------------------------------------------ scan
def stage_scan(ctx: Context):
    """A cylindrical scan of the new face (scanner noise, dropouts, a random sitting pose)."""
    from app.io.scans.cylindrical import load_scan, save_scan
    from app.model.remesh.scan import ScanGrid, simulate_neutral_scan

    cfg, lib, face = ctx.cfg, ctx.library, ctx.face_id
    inputs = {"face": face, "library_seed": lib.seed, "seed": cfg.seed,
              "angles": cfg.scan_angles, "height_step": cfg.scan_height_step}

    def make(tmp: Path) -> dict:
        tmpl = lib.person_template(face)
        scan = simulate_neutral_scan(tmpl, seed=cfg.seed, grid=ScanGrid(
            n_angles=cfg.scan_angles, height_step=cfg.scan_height_step),
            source=f"reference library person {face}")
        scan.meta.update({"person": face, "library_seed": lib.seed})
        save_scan(scan, tmp / "scan.npz")
        return {"angles": int(scan.shape[1]), "heights": int(scan.shape[0]),
                "coverage": float(scan.coverage())}

    rec = ctx.cache.run("scan", f"face {face}", inputs, make, code=CODE["scan"])
    scan = load_scan(rec.folder / "scan.npz")
    ctx.data["scan"] = {"scan": scan, "path": rec.folder / "scan.npz", "figures": rec.figures}
    return rec


# ------------------------------------------------------------------------------------ remesh
def stage_remesh(ctx: Context):
    """The template fitted to the scan with automatic landmarks (RemeshSession, as ``remesh``
    does), its errors against the true head (``vertex_errors`` of bench_remesh)."""
    from app.model.head.template import apply_transform
    from app.model.remesh.fit import RemeshSession, anchor_positions, fit_character, vertex_errors

    lib, face = ctx.library, ctx.face_id
    scan = ctx.data["scan"]["scan"]
    inputs = {"scan": ctx.data["scan"]["path"].parent.name, "face": face}

    def make(tmp: Path) -> dict:
        tmpl = lib.template
        t0 = time.perf_counter()
        ses = RemeshSession(tmpl, scan)
        res = ses.fit(texture=True)
        fit_s = time.perf_counter() - t0
        tm = lib.person_template(face)
        to_scan = np.array(scan.meta["head_to_scanner"])
        truth = apply_transform(to_scan, tm.vertices)
        err = vertex_errors(tmpl, res.skin_scan, truth)
        names = list(ses.detection.features)
        true_lm = apply_transform(to_scan, anchor_positions(tm, names))
        det = {n: float(np.linalg.norm(ses.detection.features[n].position - true_lm[k]))
               for k, n in enumerate(names)}
        eo = vertex_errors(tmpl, ses.fit(dict(zip(names, true_lm, strict=True))).skin_scan, truth)
        character = fit_character(res, tmpl, "new face", source=f"scan of {face}")
        _character_project(tmp, character)
        per_vertex = np.linalg.norm(res.skin_scan - truth, axis=1)
        np.savez_compressed(tmp / "fit.npz", skin_scan=res.skin_scan, truth_scan=truth,
                            error_mm=per_vertex, projected=res.projected)
        summ = res.summary()
        return {"errors": err, "errors_true_landmarks": eo, "detection_error_mm": det,
                "projected_share": summ["projected_share"],
                "mean_surface_distance_mm": summ["mean_surface_distance_mm"],
                "landmarks": {k: {"cue": f.cue, "confidence": float(f.confidence),
                                  "error_mm": float(res.landmark_error.get(k, 0.0))}
                              for k, f in res.landmarks.items()},
                "warnings": list(res.warnings), "fit_s": fit_s}

    rec = ctx.cache.run("remesh", f"the scan of {face}", inputs, make, code=CODE["remesh"])
    with np.load(rec.folder / "fit.npz") as z:
        fit = {k: z[k] for k in z.files}
    ctx.data["remesh"] = {"character": load_stage_character(rec.folder, "new face", lib.template),
                          "fit": fit, "figures": rec.figures, "folder": rec.folder}
    return rec


# ------------------------------------------------------------------------------- face space
def rigid_onto(a: np.ndarray, b: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a`` (n, 3) moved by the rotation and translation (no scale: size is part of the face)
    that best maps ``a[idx]`` onto ``b[idx]`` (Kabsch)."""
    pa, pb = a[idx], b[idx]
    ca, cb = pa.mean(axis=0), pb.mean(axis=0)
    u, _s, vt = np.linalg.svd((pa - ca).T @ (pb - cb))
    d = np.sign(np.linalg.det(u @ vt))
    r = (u @ np.diag([1.0, 1.0, d]) @ vt).T
    return (a - ca) @ r.T + cb


def stage_face_space(ctx: Context):
    """Face Space weights of the fitted face: the affine projection onto the reference persons
    who read the takes (``face-space project``), beside the weights of the true face.

    The remesh fit places the head in its own head frame (where its alignment put the
    template), which is a few mm and degrees from the frame the reference persons are in; the
    affine projection cannot absorb a rigid offset, so the face is first moved rigidly onto the
    mean reference face (face region). Both projections are reported."""
    from app.model.face_space.character import template_with_skin
    from app.model.face_space.space import affine_projection

    lib, cfg, face = ctx.library, ctx.cfg, ctx.face_id
    fitted = ctx.data["remesh"]["character"]
    inputs = {"remesh": ctx.data["remesh"]["folder"].name, "persons": list(cfg.persons)}

    def make(tmp: Path) -> dict:
        refs = np.stack([lib.person(p).shape for p in cfg.persons])
        region = np.asarray(lib.template.regions["face"])
        raw = affine_projection(refs, fitted.template.vertices, vertices=region)
        skin = rigid_onto(fitted.template.vertices, refs.mean(axis=0), region)
        proj = affine_projection(refs, skin, vertices=region)
        true = affine_projection(refs, lib.person(face).shape, vertices=region)
        weights = dict(zip(cfg.persons, (float(w) for w in proj.weights), strict=True))
        t = template_with_skin(fitted.template, skin, name=fitted.template.name,
                               texture=fitted.template.texture, source=fitted.template.source)
        fitted.template, fitted.weights = t, weights
        _character_project(tmp, fitted)
        truth = lib.person(face).shape

        def rms(x):
            return float(np.sqrt(np.mean(np.sum((x - truth)[region] ** 2, axis=1))))

        single = min(float(np.sqrt(np.mean(np.sum((skin - r)[region] ** 2, 1)))) for r in refs)
        return {"weights": weights,
                "true_face_weights": dict(zip(cfg.persons, map(float, true.weights),
                                              strict=True)),
                "weights_without_alignment": dict(zip(cfg.persons, map(float, raw.weights),
                                                      strict=True)),
                "residual_rms_mm": float(proj.rms), "true_face_residual_rms_mm": float(true.rms),
                "residual_rms_mm_without_alignment": float(raw.rms),
                "fitted_vs_true_face_rms_mm": rms(skin),
                "fitted_vs_true_face_rms_mm_without_alignment": rms(fitted_vertices_raw(ctx)),
                "best_single_person_rms_mm": single, "hull_rank": int(proj.rank)}

    rec = ctx.cache.run("face_space", "the fitted face", inputs, make, code=CODE["face_space"])
    ctx.data["face_space"] = {"character": load_stage_character(rec.folder, "new face",
                                                                lib.template),
                              "figures": rec.figures, "folder": rec.folder}
    return rec


def fitted_vertices_raw(ctx: Context) -> np.ndarray:
    return load_stage_character(ctx.data["remesh"]["folder"], "new face",
                                ctx.library.template).template.vertices


# ------------------------------------------------------------------------------------ takes
def take_stage(ctx: Context, pid: str, sid: str, progress=None):
    """One take: person ``pid`` reading ``sid``, rendered (``library render``) and tracked
    (``track``: neighbour-assisted KLT, cleanup, 3D lifting, relational gap filling), with the
    tracking figures of bench_track against the simulator's ground truth."""
    from app.capture.frames import open_source
    from app.capture.pipeline import run_tracking
    from app.capture.track_eval import evaluate_2d, evaluate_3d
    from app.io.markers import MarkerSet, write_c3d
    from app.model.studio.library import simulate_performance
    from app.render.capture_sim import render_capture

    lib, cfg = ctx.library, ctx.cfg
    inputs = {"person": pid, "sentence": sid, "library_seed": lib.seed, "seed": cfg.seed,
              "size": list(cfg.size), "frames": cfg.frames}

    def make(tmp: Path) -> dict:
        from app.io.template_io import load_builtin_template

        perf = simulate_performance(lib, pid, sid, seed=0)
        tmpl = lib.person_template(pid)
        rec_dir = tmp / "take"
        t0 = time.perf_counter()
        st = render_capture(perf, tmpl, tmpl.texture, rec_dir, seed=cfg.seed, size=cfg.size,
                            n_frames=cfg.frames, meta={"library_seed": lib.seed, "take": 0},
                            progress=progress)
        render_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        src = open_source(rec_dir)
        res = run_tracking(src, template=load_builtin_template(), fill="relational")
        track_s = time.perf_counter() - t0
        ms = MarkerSet(list(res.names), res.points_cam, res.tracks.flags, src.fps)
        write_c3d(ms, tmp / "take.c3d")
        np.savez_compressed(tmp / "tracks2d.npz", positions=res.tracks.positions,
                            flags=res.tracks.flags, names=np.array(res.names),
                            start=np.array(res.tracks.start))
        gt = src.groundtruth
        e2 = evaluate_2d(res.tracks, gt.dots_2d, gt.dots_visible)
        e3 = evaluate_3d(res.points_cam, gt.dots_3d, gt.dots_visible)
        a = res.assignment
        err0 = np.linalg.norm(a.positions - gt.dots_2d[0], axis=1)
        return {"frames": int(src.n_frames), "render_s": render_s, "track_s": track_s,
                "hidden_share": float(1 - gt.dots_visible.mean()),
                "assigned": int(a.n_assigned), "assigned_wrong": int(np.sum(err0 > 3.0)),
                **e2, **{f"3d_{k}": v for k, v in e3.items()},
                "render_ms_per_frame": 1000 * st.seconds / max(st.n_frames, 1)}

    return ctx.cache.run(f"take_{pid}_{sid}", f"{pid} reading {sid}", inputs, make,
                         code=CODE["take"])


def stage_takes(ctx: Context, progress=None):
    """Every take of the configuration (each cached on its own, so an interrupted run resumes
    with the next take)."""
    cfg = ctx.cfg
    pairs = [(p, s) for p in cfg.persons for s in cfg.sentences]
    recs = []
    t0 = time.perf_counter()
    for k, (pid, sid) in enumerate(pairs):
        def sub(f, m="", k=k):
            if progress:
                progress((k + f) / len(pairs), f"take {k + 1}/{len(pairs)}: {m}")
        recs.append(take_stage(ctx, pid, sid, progress=sub))
    ctx.data["takes"] = {"records": recs, "pairs": pairs,
                         "seconds": time.perf_counter() - t0}
    return recs


def takes_summary(recs) -> dict:
    """The tracking figures over all takes: frame-weighted means, summed swaps and events."""
    frames = np.array([r.figures["frames"] for r in recs], dtype=float)

    def wmean(k):
        v = np.array([r.figures.get(k, np.nan) for r in recs], dtype=float)
        ok = np.isfinite(v)
        return float(np.average(v[ok], weights=frames[ok])) if ok.any() else float("nan")

    events = sum(int(r.figures.get("reappear_events", 0)) for r in recs)
    reacq = sum(float(r.figures.get("reacquired_share", 0) or 0) * int(
        r.figures.get("reappear_events", 0)) for r in recs if r.figures.get("reappear_events"))
    return {"takes": len(recs), "frames": int(frames.sum()),
            "median_px": wmean("median_px"), "p95_px": wmean("p95_px"),
            "3d_median_mm": wmean("3d_median_mm"), "3d_p95_mm": wmean("3d_p95_mm"),
            "visible_tracked_share": wmean("visible_tracked_share"),
            "share_tracked": wmean("share_tracked"), "share_predicted": wmean("share_predicted"),
            "share_filled": wmean("share_filled"), "share_missing": wmean("share_missing"),
            "swaps": sum(int(r.figures.get("swaps", 0)) for r in recs),
            "reappear_events": events, "reacquired_share": reacq / events if events else None,
            "assigned_min": min(int(r.figures["assigned"]) for r in recs),
            "assigned_wrong": sum(int(r.figures["assigned_wrong"]) for r in recs),
            "render_s": sum(float(r.figures["render_s"]) for r in recs),
            "track_s": sum(float(r.figures["track_s"]) for r in recs)}


# ------------------------------------------------------------------------------ viseme space
def stage_viseme_space(ctx: Context, progress=None):
    """Viseme Space from the tracked dots (``viseme-space build --takes``: head motion removed,
    RBF warp, PCA 16, ICA, visemes), and from the same takes' ground-truth dots through the same
    code for comparison (bench_viseme_tracked); locality of the modes and held-out
    reconstruction (bench_viseme_space)."""
    from app.io.takes import ground_truth_take, load_take
    from app.model.viseme_space.figures import locality_table, reconstruction_errors
    from app.model.viseme_space.space import fit_viseme_space, one_blas_thread
    from app.model.viseme_space.tracked import tracked_person_frames
    from app.model.viseme_space.training import WarpErrors, library_training_data, person_dot_layout

    lib, cfg = ctx.library, ctx.cfg
    recs = ctx.data["takes"]["records"]
    inputs = {"takes": [r.folder.name for r in recs], "seed": cfg.seed,
              "min_frames": cfg.min_frames, "use_filled": cfg.use_filled}
    t = lib.template

    from app.model.viseme_space.training import library_lip_corrections

    def build(kind: str, we, reps):
        data = []
        # the inner-lip correction of each person's dot layout, fitted on the library's other
        # reference persons (as ``viseme-space build --takes`` does)
        lips = library_lip_corrections(lib, {pid: person_dot_layout(lib, pid)
                                             for pid in cfg.persons})
        for pid in cfg.persons:
            takes = []
            for r in recs:
                if r.name.split("_")[1] != pid:
                    continue
                rec_dir = r.folder / "take"
                takes.append(load_take(r.folder / "take.c3d", phones=rec_dir, person=pid)
                             if kind == "tracked" else ground_truth_take(rec_dir))
            data.append(tracked_person_frames(pid, t, lib.person(pid).shape,
                                              person_dot_layout(lib, pid), takes,
                                              warp_errors=we, reports=reps,
                                              use_filled=cfg.use_filled and kind == "tracked",
                                              lip_correction=lips.get(pid)))
        return data

    def make(tmp: Path) -> dict:
        out: dict = {}
        for kind in ("tracked", "ground-truth dots"):
            we, reps = WarpErrors(), []
            t0 = time.perf_counter()
            with one_blas_thread():
                data = build(kind, we, reps)
            space, vis = fit_viseme_space(data, t, seed=cfg.seed, missing="skip",
                                          min_frames=cfg.min_frames,
                                          info={"source": kind, "sentences": list(cfg.sentences)})
            seconds = time.perf_counter() - t0
            rows = locality_table(space, t)
            fig = {"warp": we.summary(), "variance_explained": float(space.explained.sum()),
                   "explained": [float(e) for e in space.explained],
                   "frames": int(space.info["frames"]),
                   "frames_kept": int(sum(r.kept for r in reps)),
                   "slips": int(sum(r.slips for r in reps)),
                   "locality_ica": float(np.mean([r["ica_share"] for r in rows])),
                   "locality_pca": float(np.mean([r["pca_share"] for r in rows])),
                   "modes": rows, "visemes": vis.viseme_names(), "seconds": seconds}
            if lib.sentences_of("heldout"):
                with one_blas_thread():
                    held = library_training_data(lib, persons=list(cfg.persons),
                                                 sentences="heldout", source="dots")
                fig["heldout_reconstruction"] = reconstruction_errors(space, held, t)
            out[kind] = fig
            stem = "tracked" if kind == "tracked" else "truth"
            _space_project(tmp / f"{stem}.vsproj", space, vis,
                           np.stack([d.neutral for d in data]))
            if kind == "tracked":
                out["reports"] = [r.to_info() for r in reps]
        a, b = out["tracked"], out["ground-truth dots"]
        out["ratios_tracked_over_gt"] = {
            "warp_lip_vertex_error": a["warp"]["lip_vertex_error_mm"]
            / b["warp"]["lip_vertex_error_mm"],
            "variance_explained": a["variance_explained"] / b["variance_explained"]}
        return out

    rec = ctx.cache.run("viseme_space", f"{len(recs)} tracked takes", inputs, make,
                        code=CODE["viseme_space"])
    space, vis, neutrals = _load_space_project(rec.folder / "tracked.vsproj")
    truth_space, truth_vis, _ = _load_space_project(rec.folder / "truth.vsproj")
    ctx.data["viseme_space"] = {"space": space, "visemes": vis, "truth_space": truth_space,
                                "truth_visemes": truth_vis, "neutrals": neutrals,
                                "figures": rec.figures, "folder": rec.folder}
    return rec


def _space_project(path: Path, space, vis, neutrals) -> None:
    from app.io.project.document import Project
    from app.io.project.viseme_space import save_viseme_space

    p = Project.new(path.stem)
    save_viseme_space(p, space, vis, neutrals)
    p.save(path)


def _load_space_project(path: Path):
    from app.io.project.document import Project
    from app.io.project.viseme_space import load_viseme_space

    return load_viseme_space(Project.load(path))
