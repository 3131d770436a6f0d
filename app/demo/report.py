"""The demo's report: what each stage did, its measured figures and its pictures, as
``report.html`` (self-contained) and ``report.md`` (pictures in ``report-files/``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.demo.document import Report


def _pct(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def _mm(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.2f} mm"


def write_report(ctx, out: Path, summary: dict) -> list[Path]:
    r = Report("Viseme Studio demo: a new face, scanned once, speaking with its own visemes")
    cfg, d = ctx.cfg, ctx.data
    _intro(r, ctx, summary)
    sections = [("scan", _scan), ("remesh", _remesh), ("face_space", _face_space),
                ("takes", _takes), ("viseme_space", _viseme_space),
                ("personalise", _personalise), ("speech", _speech), ("animate", _animate),
                ("evaluate", _evaluate)]
    for name, fn in sections:
        if name in d:
            fn(r, ctx, summary)
        else:
            r.h2(_TITLES[name], name)
            r.p("This stage did not run (an earlier stage failed; see the table of stages).",
                note=True)
    r.h2("Files", "files")
    r.p("`demo.vsproj` opens in the app (`viseme-studio --project demo.vsproj`): Remesh shows "
        "the scan, Track a take with its tracks, Face Space the new face as the character "
        "`new face`, Viseme Space the space built here, Animate the performance `demo` on its "
        "timeline. `demo.mp4` (the face speaking, with its sound), `demo.glb` (glTF with morph "
        "targets for Blender or an engine), `stages/` (the cache: one folder per stage, named "
        "by a hash of its inputs; delete it to run everything again), `run.json` (this run's "
        "stages and times).")
    html = out / "report.html"
    tmp = out / ".report.html.part"
    tmp.write_text(r.html(), encoding="utf-8")
    tmp.replace(html)
    md = out / "report.md"
    tmp = out / ".report.md.part"
    tmp.write_text(r.markdown(out / "report-files", "report-files"), encoding="utf-8")
    tmp.replace(md)
    del cfg
    return [html, md]


QUICK_NOTE = ("A quick run (--quick): fewer takes and frames, a coarser scan, a smaller video; "
              "its figures are rougher than the full run's.")
_TITLES = {"scan": "1. The scan of a new face", "remesh": "2. Remesh: the template fitted to "
           "the scan", "face_space": "3. Face Space: the new face as a mix of the reference "
           "persons", "takes": "4. Capture: the reference persons' takes, tracked",
           "viseme_space": "5. Viseme Space from the tracked dots",
           "personalise": "6. Personalised visemes for the new face",
           "speech": "7. Speech: text to phonemes", "animate": "8. Animation and export",
           "evaluate": "9. Realism: the new face against its own ground truth"}


def _intro(r: Report, ctx, s: dict) -> None:
    cfg = ctx.cfg
    r.p("Speech animation after Müller, Kalberer, Proesmans and Van Gool, \"Realistic Speech "
        "Animation Based on Observed 3D Face Dynamics\" (their Fig. 1): a few reference persons "
        "are filmed speaking with painted dots on their faces; the dots' motion, mapped onto "
        "a generic head, gives a small space of mouth motions (Viseme Space), in which each "
        "speech sound (viseme) of each person is a point with a spread. A new face, scanned "
        "once and never filmed speaking, gets its own visemes by mixing the reference persons' "
        "in the proportions its face shape mixes theirs (Face Space weights); a spline through "
        "its visemes, timed by the phonemes of a sentence, makes it speak.")
    r.p(f"Here everything runs on the built-in simulated capture studio, so every stage can be "
        f"measured against a ground truth: the new face is `{ctx.face_id}` of the reference "
        f"library, a face it holds apart (not one of the {len(ctx.library.references)} "
        f"reference persons). Takes: {len(cfg.persons)} reference persons x "
        f"{len(cfg.sentences)} sentence(s) ({', '.join(cfg.sentences)}) at "
        f"{cfg.size[0]}x{cfg.size[1]}. " + (QUICK_NOTE if cfg.quick else "The full run."))
    _glance(r, ctx, s)
    total = s["total_s"]
    when_run = sum(x.get("seconds_when_run", x["seconds"]) for x in s["stages"])
    r.p(f"Run {s['started']} - {s.get('finished', '')}, {total:.0f} s in all (the stages' times "
        f"when they ran, reused ones included: {when_run:.0f} s) on {s['cores']} "
        f"cores, load average {', '.join(map(str, s['load_start']))} at the start and "
        f"{', '.join(map(str, s.get('load_end') or []))} at the end (the machine is shared: "
        "times are pessimistic). A stage reused from an earlier run shows the time it took "
        "when it ran.")
    rows = []
    ran_total = sum(x.get("seconds_when_run", x["seconds"]) for x in s["stages"]) or 1.0
    for x in s["stages"]:
        secs = x.get("seconds_when_run", x["seconds"])
        state = x["state"]
        if state == "failed":
            state = f"FAILED: {x.get('error', '')}"
        elif x.get("parts", 1) > 1:
            state += f" ({x['parts']} parts, {x['reused_parts']} reused)"
        rows.append([x["name"], x["what"], state, f"{secs:.1f} s", f"{100 * secs / ran_total:.0f} %"])
    r.table(["stage", "what it does", "this run", "time", "share"], rows)
    if s.get("failed"):
        r.p(f"The run stopped: {s['failed']['error']}", note=True)


def _glance(r: Report, ctx, s: dict) -> None:
    """The key picture and figures, before the details."""
    d = ctx.data
    r.image(_pic(ctx, "film_personal.png"), "the new face speaking \"" + ctx.cfg.text + "\" "
            "with its personalised visemes (frames spread over the sentence)")
    rows = []
    if "remesh" in d:
        e = d["remesh"]["figures"]["errors"]
        rows.append(["remesh: mean vertex error against the true head",
                     f"{e['mean_mm']:.2f} mm ({e['mean_pct']:.2f} % of the head width)"])
    if "tracking" in s:
        t = s["tracking"]
        rows.append(["tracking: 2D error median / identity swaps",
                     f"{t['median_px']:.2f} px / {t['swaps']} in {t['takes']} takes"])
    if "viseme_space" in d:
        a = d["viseme_space"]["figures"]["tracked"]
        rows.append(["Viseme Space from tracked dots: variance explained by 16 components",
                     _pct(a["variance_explained"])])
    if "personalise" in d:
        f = d["personalise"]["figures"]
        rows.append(["visemes, lips error: personalised / copied from the nearest person",
                     f"{f['personalised']['lips_mm']:.2f} / {f['copied']['lips_mm']:.2f} mm"])
    if "evaluate" in d:
        m = d["evaluate"]["figures"]["methods"]
        rows.append(["speaking, lip vertex error: " + " / ".join(k.split(" ", 1)[0] for k in m),
                     " / ".join(f"{v['lip_mm']:.2f}" for v in m.values()) + " mm"])
    if rows:
        r.table(["at a glance", "measured in this run"], rows)


def _scan(r: Report, ctx, s: dict) -> None:
    f = ctx.data["scan"]["figures"]
    r.h2(_TITLES["scan"], "scan")
    r.p(f"A cylindrical scanner (as the paper's) samples the head's radius on a grid of angles "
        f"and heights, with its colour: {f['angles']} angles x {f['heights']} heights, "
        f"{_pct(f['coverage'])} of the samples with range data (the rest: dropouts in the "
        "nostrils, the ears, dark hair, grazing angles). The head sits with a small random "
        "pose, as a person would.")
    r.image(_pic(ctx, "scan.png"), "the scan: its colour (top) and its range image, shaded "
            "(bottom; purple = no data)")


def _remesh(r: Report, ctx, s: dict) -> None:
    f = ctx.data["remesh"]["figures"]
    e, eo = f["errors"], f["errors_true_landmarks"]
    r.h2(_TITLES["remesh"], "remesh")
    r.p("The generic head template (one mesh topology for every face) is fitted to the scan: "
        "landmarks (eye corners, nose tip, mouth corners, chin ...) are found automatically on "
        "the scan with a confidence each, the template is aligned to them, bent by radial basis "
        "functions and its skin projected onto the scan's surface. Errors against the true "
        "head (the simulator knows it), as `benchmarks/bench_remesh.py` computes them:")
    r.table(["figure", "automatic landmarks", "true landmarks (the best corrections could give)"],
            [["mean vertex error (skin)", _mm(e["mean_mm"]), _mm(eo["mean_mm"])],
             ["95th percentile", _mm(e["p95_mm"]), _mm(eo["p95_mm"])],
             ["mean on the face region", _mm(e["face_mean_mm"]), _mm(eo["face_mean_mm"])],
             ["mean at the feature points", _mm(e["fp_mean_mm"]), _mm(eo["fp_mean_mm"])],
             ["mean, % of the head width", f"{e['mean_pct']:.2f} %", f"{eo['mean_pct']:.2f} %"]])
    det = f["detection_error_mm"]
    r.p(f"Skin on the scan surface: {_pct(f['projected_share'])}; fit time "
        f"{f['fit_s']:.1f} s. Landmark detection error (mm): "
        + ", ".join(f"{k} {v:.1f}" for k, v in sorted(det.items(), key=lambda kv: [
            int(x) for x in kv[0].split(".")])) + ". Target of the stage: a mean under 1 % of "
        "the head width" + (" (met)." if e["mean_pct"] < 1 else " (not met here)."))
    r.image(_pic(ctx, "fit_textured.png"), "the fitted head with the texture resampled from "
            "the scan")
    r.image(_pic(ctx, "fit_error.png"), "per-vertex error of the fit against the true head")


def _face_space(r: Report, ctx, s: dict) -> None:
    f = ctx.data["face_space"]["figures"]
    r.h2(_TITLES["face_space"], "face_space")
    r.p("The fitted face is written as an affine combination of the reference persons' faces "
        "(weights summing to one, negative ones allowed): its Face Space weights. The fit puts "
        "the head in its own head frame, a few mm from the reference persons'; the projection "
        "cannot absorb a rigid offset, so the face is first moved rigidly onto the mean "
        "reference face (the face region).")
    ids = list(f["weights"])
    r.table(["person"] + ids,
            [["weights of the fitted face"] + [f"{f['weights'][k]:+.2f}" for k in ids],
             ["... without the rigid alignment"]
             + [f"{f['weights_without_alignment'][k]:+.2f}" for k in ids],
             ["weights of the true face"] + [f"{f['true_face_weights'][k]:+.2f}" for k in ids]])
    r.p(f"Residual of the projection (RMS over the skin): {_mm(f['residual_rms_mm'])} "
        f"(without the alignment {_mm(f['residual_rms_mm_without_alignment'])}; the true face "
        f"{_mm(f['true_face_residual_rms_mm'])}; the closest single reference person "
        f"{_mm(f['best_single_person_rms_mm'])}). The fitted face differs from the true one by "
        f"{_mm(f['fitted_vs_true_face_rms_mm'])} RMS on the face region: the weights inherit "
        "the remesh error.")


def _takes(r: Report, ctx, s: dict) -> None:
    t = s["tracking"]
    pf = ctx.data["pictures"]["figures"]["tracked_frame"] if "pictures" in ctx.data else None
    r.h2(_TITLES["takes"], "takes")
    r.p(f"Each reference person reads with 116 painted dots on the face; the capture simulator "
        f"renders the RGB-D video (25 frames/s, motion blur, noise, a light change, dots hidden "
        f"by the lips). The tracker finds the dots in the first frame, gives each its identity, "
        f"follows them (pyramidal Lucas-Kanade with checks; a lost dot is predicted from its "
        f"neighbours and re-acquired), lifts them to 3D through the depth and fills short gaps. "
        f"{t['takes']} takes, {t['frames']} frames; rendering {t['render_s']:.0f} s, tracking "
        f"{t['track_s']:.0f} s. Against the simulator's truth (as `benchmarks/bench_track.py`):")
    r.table(["figure", "value"],
            [["dots assigned in the first frame (fewest of a take, of 116)",
              f"{t['assigned_min']} ({t['assigned_wrong']} wrong in all)"],
             ["2D error of tracked visible dots, median / 95th pct",
              f"{t['median_px']:.2f} / {t['p95_px']:.2f} px"],
             ["visible samples tracked", _pct(t["visible_tracked_share"])],
             ["samples tracked / predicted / filled / missing",
              " / ".join(_pct(t[f"share_{k}"]) for k in ("tracked", "predicted", "filled",
                                                          "missing"))],
             ["hidden-then-reappearing dots tracked again within 2 frames",
              f"{_pct(t['reacquired_share'])} of {t['reappear_events']}"],
             ["identity swaps (onsets; target 0)", str(t["swaps"])],
             ["3D error of visible dots, median / 95th pct",
              f"{t['3d_median_mm']:.2f} / {t['3d_p95_mm']:.2f} mm"]])
    if pf:
        st = pf["states"]
        r.image(_pic(ctx, "tracked_frame.png"), f"frame {pf['frame']} of {pf['take']} (the "
                f"frame with the most dots not tracked): green tracked ({st.get('tracked', 0)})"
                f", orange predicted ({st.get('predicted', 0)}), blue gap-filled "
                f"({st.get('filled', 0)}), red missing ({st.get('missing', 0)})")


def _viseme_space(r: Report, ctx, s: dict) -> None:
    f = ctx.data["viseme_space"]["figures"]
    a, b = f["tracked"], f["ground-truth dots"]
    r.h2(_TITLES["viseme_space"], "viseme_space")
    r.p("The tracked dots of each frame, with the head's motion removed, bend the person's "
        "neutral face by radial basis functions (a dense deformation of the whole face); PCA "
        "keeps 16 components of all persons' deformations and ICA turns them into 16 "
        "independent, more local modes (jaw opening, lip rounding ...). Each viseme of each "
        "person is the mean and covariance of its frames' coordinates. Built from the tracked "
        "dots and, for comparison, from the same takes' true dots through the same code (as "
        "`benchmarks/bench_viseme_tracked.py`; locality and held-out figures as "
        "`bench_viseme_space.py`):")
    rows = [["dot warp vs the true skin: face mean", _mm(a["warp"]["face_mean_mm"]),
             _mm(b["warp"]["face_mean_mm"])],
            ["... lips mean", _mm(a["warp"]["lips_mean_mm"]), _mm(b["warp"]["lips_mean_mm"])],
            ["... lip vertex error (largest lip vertex error per frame, mean)",
             _mm(a["warp"]["lip_vertex_error_mm"]), _mm(b["warp"]["lip_vertex_error_mm"])],
            ["frames kept / slips left out", f"{a['frames_kept']} / {a['slips']}",
             f"{b['frames_kept']} / {b['slips']}"],
            ["variance explained by 16 components", _pct(a["variance_explained"]),
             _pct(b["variance_explained"])],
            ["locality: ICA / PCA (share of a mode's energy in its main region)",
             f"{a['locality_ica']:.2f} / {a['locality_pca']:.2f}",
             f"{b['locality_ica']:.2f} / {b['locality_pca']:.2f}"],
            ["visemes", str(len(a["visemes"])), str(len(b["visemes"]))]]
    if "heldout_reconstruction" in a:
        rows.append(["held-out sentences' true dots through the space and back: lip vertex "
                     "error", _mm(a["heldout_reconstruction"]["lip_vertex_error_mm"]),
                     _mm(b["heldout_reconstruction"]["lip_vertex_error_mm"])])
    r.table(["figure", "tracked dots", "true dots (same takes)"], rows)
    ratio = f["ratios_tracked_over_gt"]
    r.p(f"Tracked / true: warp lip vertex error {ratio['warp_lip_vertex_error']:.2f}x, "
        f"variance explained {ratio['variance_explained']:.2f}x.")
    r.svg(_svg(ctx, "variance"), "variance", "cumulative variance explained (tracked build)")
    r.image(_pic(ctx, "modes.png"), "the 16 ICA modes at +3 SD on the generic head; colour: "
            "displacement (blue none, red most)")
    r.table(["mode", "name", "main region", "ICA share", "PCA share (same rank)"],
            [[str(m["k"] + 1), m["name"], m["ica_region"], f"{m['ica_share']:.2f}",
              f"{m['pca_share']:.2f}"] for m in a["modes"]])


def _personalise(r: Report, ctx, s: dict) -> None:
    f = ctx.data["personalise"]["figures"]
    p, c = f["personalised"], f["copied"]
    r.h2(_TITLES["personalise"], "personalise")
    r.p(f"The new face's visemes: each viseme point is the reference persons' points mixed "
        f"with the new face's Face Space weights (personalised); for comparison, the visemes "
        f"of the most similar reference person, {f['nearest']}, copied. Each decoded viseme "
        f"against the new face's true viseme (its mean true skin deformation over that "
        f"viseme's frames in {', '.join(ctx.cfg.eval_sentences)}, {f['eval_frames']} frames "
        f"the model never saw):")
    r.table(["visemes", "lips mean error", "face mean error", "visemes compared"],
            [["personalised", _mm(p["lips_mm"]), _mm(p["face_mm"]), str(p["visemes"])],
             [f"copied from {f['nearest']}", _mm(c["lips_mm"]), _mm(c["face_mm"]),
              str(c["visemes"])]])
    r.p(f"Personalised / copied on the lips: {p['lips_mm'] / c['lips_mm']:.2f}x.")
    r.svg(_svg(ctx, "ellipses"), "ellipses", "viseme points and their spread (1 SD ellipses) "
          "in the two Viseme Space coordinates that separate the visemes most")


def _speech(r: Report, ctx, s: dict) -> None:
    f = ctx.data["speech"]["figures"]
    tr = ctx.data["speech"]["transcription"]
    r.h2(_TITLES["speech"], "speech")
    r.p(f"The sentence \"{ctx.cfg.text}\" is spoken by espeak-ng and aligned to its own "
        f"speech (pocketsphinx forced alignment): {f['phones']} phones over "
        f"{f['duration_s']:.2f} s, then {len(tr.visemes)} viseme instances: "
        + " ".join(v.viseme for v in tr.visemes[:24]) + (" ..." if len(tr.visemes) > 24 else ""))
    for w in f.get("warnings") or []:
        r.p(f"alignment note: {w}", note=True)


def _animate(r: Report, ctx, s: dict) -> None:
    f = ctx.data["animate"]["figures"]
    nearest = ctx.data["personalise"]["nearest"]
    r.h2(_TITLES["animate"], "animate")
    r.p(f"A smoothing spline through the personalised viseme points (each pulls the curve with "
        f"the inverse of its covariance: variant {f['variant']}), the jaw and tongue following, "
        f"the lips sealed during p b m: {f['frames']} frames ({f['duration_s']:.2f} s) in "
        f"{1000 * f['synthesis_s']:.0f} ms for both clips; MP4 with the sound "
        f"({f['mp4_bytes'] / 2**20:.2f} MiB, {f['mp4_s']:.1f} s), GLB with morph targets "
        f"({f['glb_bytes'] / 2**20:.2f} MiB, {f['glb_s']:.1f} s).")
    if "pictures" in ctx.data:
        r.image(_pic(ctx, "film_personal.png"), "the new face speaking with its personalised "
                "visemes")
        r.image(_pic(ctx, "film_copied.png"), f"the same with the visemes copied from {nearest}")
    r.video(ctx.data["animate"]["folder"] / "demo.mp4", "demo.mp4: the new face speaking "
            "(personalised visemes, with the synthesised sound)")


def _evaluate(r: Report, ctx, s: dict) -> None:
    f = ctx.data["evaluate"]["figures"]
    m = f["methods"]
    r.h2(_TITLES["evaluate"], "evaluate")
    r.p(f"The new face reads {', '.join(f['sentences'])} (sentences it never read for the model"
        + ("; in the quick run the one sentence the takes read, by other persons"
           if ctx.cfg.quick else "") +
        "); the simulator gives its true skin. Each method synthesises the same phoneme "
        "track on the new face's true neutral face (so the remesh error does not hide the "
        "motion's), as `benchmarks/bench_animate.py`: the lip vertex error (per frame the "
        "largest lip-vertex distance, averaged) and the mean face vertex error. The "
        "baselines: straight interpolation between the same viseme points, the spline "
        "without attraction, copied visemes, and OpenFaceFX's coarticulation curves driving "
        "the same points.")
    default = f["default"]
    r.table(["method", "lip vertex error", "face vertex error", "default / method (lips)"],
            [[k, _mm(v["lip_mm"]), _mm(v["face_mm"]),
              "1" if k == default else f"{f['ratios_default_over'][k]:.2f}"]
             for k, v in m.items()])
    for k, why in (f.get("skipped") or {}).items():
        r.p(f"{k}: not run ({why}).", note=True)
    r.svg(_svg(ctx, "realism"), "realism", "the realism table as bars")
    tc = f["truth_classes"]
    classes = list(tc)
    shown = [k for k in m if k.startswith(("(a)", "(b)", "(d)", "(e)"))]
    rows = []
    for cls in classes:
        row = [f"{cls} ({tc[cls]['phones']} phones)",
               f"{tc[cls]['aperture_mm']:.1f} / {tc[cls]['jaw_mm']:.1f}"]
        for k in shown:
            c = m[k]["classes"].get(cls)
            row.append("-" if c is None else f"{c['aperture_mm']:.1f} / {c['jaw_mm']:.1f}")
        rows.append(row)
    r.p("Mouth opening per phone class at the middle of each phone: inner lip aperture "
        "(upper to lower inner lip midpoint) / jaw drop (chin below its rest height), mm; "
        "truth against the methods:")
    r.table(["phone class", "truth"] + [k.split(" ", 1)[0] + " " + k.split(" ", 1)[1][:22]
                                         for k in shown], rows)
    if "pictures" in ctx.data:
        r.svg(_svg(ctx, "component"), "component", "the Viseme Space coordinate that moves "
              "most, ground truth (thick) against the default method, straight interpolation "
              "and copied visemes; phonemes along the top")


def _pic(ctx, name: str) -> Path | None:
    """A picture of the pictures stage (None when that stage did not run)."""
    return ctx.data["pictures"]["folder"] / name if "pictures" in ctx.data else None


def _svg(ctx, name: str) -> str | None:
    p = _pic(ctx, f"{name}.svg")
    return p.read_text(encoding="utf-8") if p is not None else None
