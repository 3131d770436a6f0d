"""``viseme-studio demo``: the paper's pipeline (its Fig. 1) on a new face, end to end.

A face the library holds apart (never captured speaking) is scanned once; the template is fitted
to the scan; its Face Space weights come from the projection onto the reference persons; the
reference persons' takes are rendered by the capture simulator and tracked; Viseme Space is
built from the tracked dots; the new face's visemes are personalised; a sentence given as text
is spoken by espeak-ng and aligned; the face speaks it (MP4 with sound, GLB). Everything lands
in ``DIR``: ``report.html`` (self-contained) and ``report.md``, ``demo.vsproj`` (opens in the
app with every tab populated), ``demo.mp4``, ``demo.glb`` and ``stages/`` (the cache: each stage
by a hash of its inputs, so a rerun reuses what is done).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from app.demo.cache import StageCache, StageFailed
from app.demo.capture_stages import (
    Context,
    stage_face_space,
    stage_remesh,
    stage_scan,
    stage_takes,
    stage_viseme_space,
    takes_summary,
)
from app.demo.config import DemoConfig, full_config, quick_config
from app.demo.speech_stages import (
    stage_animate,
    stage_evaluate,
    stage_personalise,
    stage_speech,
)

#: The stages in order, with what each does (for the progress line and the report).
STAGES = [
    ("scan", "scan the new face (cylindrical scanner, noise, dropouts, a random pose)"),
    ("remesh", "fit the head template to the scan, landmarks found automatically"),
    ("face_space", "Face Space weights: project the fitted face onto the reference persons"),
    ("takes", "render the reference persons' takes and track their painted dots"),
    ("viseme_space", "Viseme Space (PCA 16 + ICA) from the tracked dots"),
    ("personalise", "personalise the visemes to the new face (and copy them for comparison)"),
    ("speech", "text -> espeak-ng speech -> forced alignment -> phonemes"),
    ("animate", "animate the new face and export MP4 with sound and GLB"),
    ("evaluate", "realism: the new face against its own ground truth, with baselines"),
    ("pictures", "render the report's pictures off screen"),
    ("project", "write demo.vsproj"),
    ("report", "write report.html and report.md"),
]


def load_now() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else []


def run_demo(out: str | Path, *, quick: bool = False, face: str | None = None,
             log=print, progress_factory=None, config: DemoConfig | None = None) -> dict:
    """Run (or resume) the demo into ``out``; returns the run summary (also ``run.json``).

    ``progress_factory(stage) -> ProgressFn`` gives a progress bar for long stages."""
    from app.io.library_io import build_default_library

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config or (quick_config(face) if quick else full_config(face))
    cache = StageCache(out / "stages", log=lambda m: None)
    lib = build_default_library()
    if cfg.face is not None:
        try:
            if lib.person(cfg.face).is_reference:
                from app.errors import UserError

                raise UserError(f"--face {cfg.face}: a reference person; the demo needs a face "
                                "the library holds apart (face10..)")
        except KeyError as err:
            from app.errors import UserError

            raise UserError(f"--face: {err.args[0]}") from None
    ctx = Context(cfg, cache, lib, log=log)
    summary = {"config": cfg.to_json(), "face": ctx.face_id, "load_start": load_now(),
               "cores": os.cpu_count(), "stages": [], "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    t_all = time.perf_counter()

    def prog(name):
        return progress_factory(name) if progress_factory else None

    runners = {
        "scan": lambda: [stage_scan(ctx)],
        "remesh": lambda: [stage_remesh(ctx)],
        "face_space": lambda: [stage_face_space(ctx)],
        "takes": lambda: stage_takes(ctx, progress=prog("takes")),
        "viseme_space": lambda: [stage_viseme_space(ctx)],
        "personalise": lambda: [stage_personalise(ctx)],
        "speech": lambda: [stage_speech(ctx)],
        "animate": lambda: [stage_animate(ctx, out, progress=prog("animate"))],
        "evaluate": lambda: [stage_evaluate(ctx)],
        "pictures": lambda: [stage_pictures(ctx, out)],
        "project": lambda: [_named("project", "the stages' results", stage_project, ctx, out)],
    }
    failed = None
    for k, (name, what) in enumerate(STAGES):
        if name == "report":
            break
        t0 = time.perf_counter()
        try:
            recs = runners[name]()
        except StageFailed as err:
            failed = {"stage": err.stage, "what": err.what, "error": str(err)}
            failure = err
            summary["stages"].append({"name": name, "what": what, "state": "failed",
                                      "seconds": time.perf_counter() - t0, "error": str(err)})
            log(f"[{k + 1}/{len(STAGES)}] {name}: FAILED: {err}")
            break
        dt = time.perf_counter() - t0
        reused = all(r.reused for r in recs)
        ran_s = sum(r.seconds for r in recs)
        summary["stages"].append({"name": name, "what": what,
                                  "state": "reused" if reused else "ran", "seconds": dt,
                                  "seconds_when_run": ran_s,
                                  "parts": len(recs), "reused_parts": sum(r.reused for r in recs)})
        state = (f"reused ({ran_s:.1f} s when it ran)" if reused else f"{dt:.1f} s"
                 + (f", {sum(r.reused for r in recs)} of {len(recs)} parts reused"
                    if len(recs) > 1 and any(r.reused for r in recs) else ""))
        log(f"[{k + 1}/{len(STAGES)}] {name}: {state} - {what}")
    summary["failed"] = failed
    summary["total_s"] = time.perf_counter() - t_all
    summary["load_end"] = load_now()
    summary["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    if "takes" in ctx.data:
        summary["tracking"] = takes_summary(ctx.data["takes"]["records"])
    from app.demo.report import write_report

    t0 = time.perf_counter()
    paths = write_report(ctx, out, summary)
    summary["stages"].append({"name": "report", "what": STAGES[-1][1], "state": "ran",
                              "seconds": time.perf_counter() - t0})
    log(f"[{len(STAGES)}/{len(STAGES)}] report: {time.perf_counter() - t0:.1f} s -> "
        + ", ".join(str(p) for p in paths))
    summary["total_s"] = time.perf_counter() - t_all
    tmp = out / ".run.json.part"
    tmp.write_text(json.dumps(summary, indent=1, default=str) + "\n", encoding="utf-8")
    tmp.replace(out / "run.json")
    if failed:
        raise failure
    return summary


def _named(name: str, what: str, fn, *args):
    """Run an uncached stage so that its failure names it, as the cached ones do."""
    from app.errors import Cancelled

    try:
        return fn(*args)
    except (KeyboardInterrupt, Cancelled, StageFailed):
        raise
    except Exception as err:
        raise StageFailed(name, what, err) from err


# ------------------------------------------------------------------------------ pictures
def stage_pictures(ctx: Context, out: Path):
    """The report's pictures (PNG files in the stage folder; the report inlines them)."""
    import numpy as np

    from app.demo import pictures as pic

    cfg, lib = ctx.cfg, ctx.library
    recs = ctx.data["takes"]["records"]
    inputs = {k: str(ctx.data[k]["folder"].name) for k in ("remesh", "viseme_space", "animate",
                                                           "evaluate")}
    inputs.update(scan=ctx.data["scan"]["path"].parent.name, take=recs[0].folder.name,
                  px=cfg.picture_px)

    def make(tmp: Path) -> dict:
        px = cfg.picture_px
        pic.scan_picture(ctx.data["scan"]["scan"], tmp / "scan.png")
        pic.fit_pictures(lib.template, ctx.data["remesh"]["fit"],
                         ctx.data["face_space"]["character"], tmp, px)
        worst = max(recs, key=lambda r: r.figures.get("share_predicted", 0)
                    + r.figures.get("share_filled", 0) + r.figures.get("share_missing", 0))
        _, frame, counts = pic.tracked_frame_picture(worst.folder, tmp / "tracked_frame.png")
        pic.modes_picture(ctx.data["viseme_space"]["space"], lib.template, tmp / "modes.png",
                          max(160, int(px * 0.75)))
        sk = ctx.data["animate"]["skins"]
        vis = ctx.data["speech"]["transcription"].visemes
        character = ctx.data["face_space"]["character"]
        for kind in ("personal", "copied"):
            pic.filmstrip(character, sk[kind], sk["times"], vis, tmp / f"film_{kind}.png",
                          int(px * 0.7))
        with np.load(ctx.data["evaluate"]["folder"] / "curves.npz") as z:
            names = json.loads((ctx.data["evaluate"]["folder"] / "curves.json").read_text())
            curves = {"times": z["times"], "truth": z["truth"],
                      "methods": {n: z[f"m{k}"] for k, n in enumerate(names)}}
        sid = cfg.eval_sentences[0]
        svgs = {"ellipses": pic.viseme_ellipses_svg(ctx.data["viseme_space"]["visemes"],
                                                    ctx.data["personalise"]["personal"],
                                                    ctx.data["viseme_space"]["space"]),
                "component": pic.component_curve_svg(
                    curves, ctx.data["viseme_space"]["space"],
                    lib.sentence(sid).phoneme_track().phones,
                    f'{sid} "{lib.sentence(sid).text}"'),
                "realism": pic.realism_svg(ctx.data["evaluate"]["figures"]["methods"]),
                "variance": pic.variance_svg(
                    ctx.data["viseme_space"]["figures"]["tracked"]["explained"])}
        for k, v in svgs.items():
            (tmp / f"{k}.svg").write_text(v, encoding="utf-8")
        return {"tracked_frame": {"take": worst.name, "frame": frame, "states": counts}}

    rec = ctx.cache.run("pictures", "the stages' results", inputs, make,
                        code=("app/demo/pictures.py", "app/demo/svgplot.py",
                              "app/render/viseme_render.py"))
    ctx.data["pictures"] = {"folder": rec.folder, "figures": rec.figures}
    return rec


# ------------------------------------------------------------------------------- project
def stage_project(ctx: Context, out: Path):
    """``DIR/demo.vsproj``: the library, the new face as a character, Viseme Space, the
    performance (with its sound beside it), and the scan and a take for the Remesh and Track
    tabs. Written by :meth:`Project.save` (atomic); not cached (it is quick)."""
    from app.demo.cache import StageRecord
    from app.io import library_io
    from app.io.project.characters import save_character
    from app.io.project.document import Project
    from app.io.project.performances import save_performance
    from app.io.project.viseme_space import save_viseme_space

    t0 = time.perf_counter()
    vs = ctx.data["viseme_space"]
    assets = out / "demo-files"
    assets.mkdir(exist_ok=True)
    for src, name in ((ctx.data["speech"]["wav"], "speech.wav"),
                      (ctx.data["scan"]["path"], "new-face.scan.npz")):
        shutil.copyfile(src, assets / f".{name}.part")
        (assets / f".{name}.part").replace(assets / name)
    take = ctx.data["takes"]["records"][0].folder
    p = Project.new("demo")
    library_io.save_library_to_project(ctx.library, p)
    save_character(p, ctx.data["face_space"]["character"])
    save_viseme_space(p, vs["space"], vs["visemes"], vs["neutrals"])
    doc = ctx.data["animate"]["doc"]
    doc.audio = str((assets / "speech.wav").resolve())
    save_performance(p, doc)
    from app.demo.project_hooks import add_tab_sessions

    add_tab_sessions(p, out / "demo.vsproj", scan=assets / "new-face.scan.npz", take=take)
    where = p.save(out / "demo.vsproj")
    rec = StageRecord("project", where, time.perf_counter() - t0, False, "the stages' results")
    ctx.cache.records.append(rec)
    ctx.data["project"] = {"path": where}
    return rec
