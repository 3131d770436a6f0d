"""The demo's last stages: personalised visemes for the new face, the sentence as text (espeak-ng
speaks it, the alignment gives its phonemes), the animation, its MP4 and GLB, and the realism
evaluation against the new face's own ground truth.

The evaluation follows ``benchmarks/bench_animate.py`` with its functions (``speech_curves``,
``bilabial_closure``, ``lip_seal_field``, ``lip_and_face_errors``): the new face reads sentences
it never read for the model (the simulator gives its true skin), synthesised by each method from
the sentence's phoneme track, on the new face's true neutral (so that the remesh error, reported
in its own stage, does not hide the motion's).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

from app.demo.capture_stages import CODE, Context, load_stage_character

CODE_SPEECH = CODE["viseme_space"] + ("app/demo/speech_stages.py", "app/model/animation",
                                      "app/model/speech", "resources/animation")


#: Phone classes of the aperture / jaw table (ARPAbet labels of the library's tracks).
PHONE_CLASSES = {"p b m (lips shut)": {"P", "B", "M"},
                 "f v": {"F", "V"},
                 "open vowels (aa ae ah ao aw ay)": {"AA", "AE", "AH", "AO", "AW", "AY"},
                 "rounded (uw ow uh w)": {"UW", "OW", "UH", "W"},
                 "front vowels (iy ih ey eh)": {"IY", "IH", "EY", "EH"}}


# ------------------------------------------------------------------------------ personalise
def nearest_person(ids, neutrals: np.ndarray, face: np.ndarray) -> str:
    """The reference person whose neutral face is closest (RMS) to ``face``."""
    rms = np.sqrt(((neutrals - face[None]) ** 2).sum(-1).mean(-1))
    return str(ids[int(np.argmin(rms))])


def viseme_errors(space, visemes: dict, truth: dict, template) -> dict:
    """Each viseme decoded from ``space`` against the new face's true mean deformation of that
    viseme (lip and face vertex means, mm), as bench_viseme_tracked's ``viseme_errors``."""
    lips, face = template.regions["lips"], template.regions["face"]
    per = {}
    for v, true_def in truth.items():
        p = visemes.get(v)
        if p is None:
            continue
        e = np.linalg.norm(space.decode(p.mean) - true_def, axis=-1)
        per[v] = {"lips_mm": float(e[lips].mean()), "face_mm": float(e[face].mean())}
    return {"lips_mm": float(np.mean([x["lips_mm"] for x in per.values()])),
            "face_mm": float(np.mean([x["face_mm"] for x in per.values()])),
            "visemes": len(per), "per_viseme": per}


def true_frames(lib, face: str, sentences):
    """The new face's true skin deformations (head frame, from the simulator) and viseme labels
    over ``sentences``, as :class:`PersonFrames` (``library_training_data`` takes reference
    persons only)."""
    from app.model.studio.library import simulate_performance
    from app.model.viseme_space.training import PersonFrames

    neutral = lib.person(face).shape
    defs, labels, takes = [], [], []
    for k, sid in enumerate(sentences):
        perf = simulate_performance(lib, face, sid)
        defs.append((perf.skin - neutral[None]).astype(np.float32))
        labels += list(perf.visemes)
        takes.append(np.full(perf.n_frames, k))
    return PersonFrames(face, neutral, np.concatenate(defs), labels, np.concatenate(takes))


def stage_personalise(ctx: Context):
    """The new face's visemes: personalised by its Face Space weights (``VisemeSet.personalise``)
    and, for comparison, copied from the most similar reference person; both against the new
    face's true visemes on the evaluation sentences."""
    from app.model.viseme_space.figures import true_visemes

    lib, cfg, face = ctx.library, ctx.cfg, ctx.face_id
    vs = ctx.data["viseme_space"]
    character = ctx.data["face_space"]["character"]
    space, vis = vs["space"], vs["visemes"]
    nearest = nearest_person(vis.person_ids, vs["neutrals"], character.template.vertices)
    personal = vis.personalise(character.weights)
    copied = vis.copy_from(nearest)
    inputs = {"viseme_space": vs["folder"].name, "face_space": ctx.data["face_space"][
        "folder"].name, "eval": list(cfg.eval_sentences)}

    def make(tmp: Path) -> dict:
        frames = true_frames(lib, face, cfg.eval_sentences)
        truth = true_visemes(frames)
        return {"nearest": nearest, "personalised": viseme_errors(space, personal, truth,
                                                                    lib.template),
                "copied": viseme_errors(space, copied, truth, lib.template),
                "visemes_personalised": sorted(personal), "eval_frames": int(frames.n_frames)}

    rec = ctx.cache.run("personalise", "the new face's weights", inputs, make, code=CODE_SPEECH)
    ctx.data["personalise"] = {"personal": personal, "copied": copied, "nearest": nearest,
                               "figures": rec.figures}
    return rec


# ------------------------------------------------------------------------------------ speech
def stage_speech(ctx: Context):
    """Text -> espeak-ng speech -> forced alignment -> phonemes -> visemes (``animate --text``)."""
    from app.io.phoneme_files import read_table, write_table
    from app.io.speech_input import text_to_track
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe

    cfg = ctx.cfg
    inputs = {"text": cfg.text}

    def make(tmp: Path) -> dict:
        res, audio = text_to_track(cfg.text, tmp / "speech.wav")
        write_table(res.track, tmp / "phonemes.tsv")
        return {"phones": len(res.track.phones), "duration_s": float(res.track.end),
                "audio_s": float(audio.duration), "warnings": list(res.warnings)}

    rec = ctx.cache.run("speech", f"the text {cfg.text!r}", inputs, make,
                        code=("app/io/speech_input.py", "app/model/speech", "app/io/audio.py"))
    track = read_table(rec.folder / "phonemes.tsv")
    tr = transcribe(track, min_pause=animation_defaults()["min_pause"])
    ctx.data["speech"] = {"track": track, "transcription": tr, "wav": rec.folder / "speech.wav",
                          "figures": rec.figures}
    return rec


# ----------------------------------------------------------------------------------- animate
def stage_animate(ctx: Context, out_dir: Path, progress=None):
    """The performance (``animate``'s one path, :func:`animate_performance`) with personalised
    and with copied visemes; the personalised one exported as MP4 with its sound and as GLB."""
    from app.export import export_clip
    from app.model.animation.animate import animate_performance
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults

    cfg = ctx.cfg
    character = ctx.data["face_space"]["character"]
    vs, sp, pe = ctx.data["viseme_space"], ctx.data["speech"], ctx.data["personalise"]
    d = animation_defaults()

    def doc(name):
        return PerformanceDoc(name=name, source={"kind": "text", "text": cfg.text},
                              transcription=sp["transcription"], character=character.name,
                              fps=25.0, variant=d["variant"], audio=str(sp["wav"]))

    inputs = {"viseme_space": vs["folder"].name, "speech": str(sp["wav"].parent.name),
              "character": ctx.data["face_space"]["folder"].name,
              "video": list(cfg.video_size)}

    def make(tmp: Path) -> dict:
        t0 = time.perf_counter()
        clip = animate_performance(doc("demo"), character.template, vs["space"], pe["personal"])
        copied = animate_performance(doc("copied"), character.template, vs["space"], pe["copied"])
        synth_s = time.perf_counter() - t0
        np.savez_compressed(tmp / "skins.npz", personal=clip.skins(dtype=np.float32),
                            copied=copied.skins(dtype=np.float32), times=clip.times)
        t0 = time.perf_counter()
        export_clip(clip, tmp / "demo.mp4", size=tuple(cfg.video_size), progress=progress)
        mp4_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        export_clip(clip, tmp / "demo.glb")
        glb_s = time.perf_counter() - t0
        return {"frames": int(clip.n_frames), "duration_s": float(clip.duration),
                "visemes": len(sp["transcription"].visemes), "synthesis_s": synth_s,
                "mp4_s": mp4_s, "glb_s": glb_s,
                "mp4_bytes": (tmp / "demo.mp4").stat().st_size,
                "glb_bytes": (tmp / "demo.glb").stat().st_size, "variant": d["variant"]}

    rec = ctx.cache.run("animate", "the aligned sentence on the new face", inputs, make,
                        code=CODE_SPEECH + ("app/export", "app/render/clip_video.py"))
    for name in ("demo.mp4", "demo.glb"):
        shutil.copyfile(rec.folder / name, out_dir / f".{name}.part")
        (out_dir / f".{name}.part").replace(out_dir / name)
    with np.load(rec.folder / "skins.npz") as z:
        skins = {k: z[k] for k in z.files}
    ctx.data["animate"] = {"skins": skins, "figures": rec.figures, "folder": rec.folder,
                           "doc": doc("demo")}
    return rec


# -------------------------------------------------------------------------------- evaluation
def mouth_measures(skin: np.ndarray, template, neutral: np.ndarray) -> dict[str, np.ndarray]:
    """Per frame: inner lip aperture (FP 2.2 to 2.3, mm) and jaw drop (chin FP 2.1 below its
    neutral height, mm)."""
    fp = template.feature_points
    ap = np.linalg.norm(skin[:, fp["2.2"]] - skin[:, fp["2.3"]], axis=-1)
    jaw = neutral[fp["2.1"], 1] - skin[:, fp["2.1"], 1]
    return {"aperture_mm": ap, "jaw_mm": jaw}


def _class_means(track, times, m: dict) -> dict:
    out = {}
    for cls, labels in PHONE_CLASSES.items():
        idx = [int(np.argmin(np.abs(times - 0.5 * (p.start + p.end)))) for p in track.phones
               if p.label in labels]
        if idx:
            out[cls] = {k: float(np.mean(v[idx])) for k, v in m.items()} | {"phones": len(idx)}
    return out


def stage_evaluate(ctx: Context):
    """The realism table: the new face reading the evaluation sentences, each method against
    its ground truth (lip vertex error, mean face vertex error), and the lip aperture and jaw
    drop per phone class against the truth's."""
    from app.model.animation.animate import bilabial_closure, lip_seal_field, speech_curves
    from app.model.animation.evaluation import lip_and_face_errors
    from app.model.animation.openfacefx_baseline import ofx_curves
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.transcription import transcribe
    from app.model.studio.library import simulate_performance

    lib, cfg, face = ctx.library, ctx.cfg, ctx.face_id
    vs, pe = ctx.data["viseme_space"], ctx.data["personalise"]
    space = vs["space"]
    t = lib.template
    inputs = {"viseme_space": vs["folder"].name, "personalise": pe["figures"],
              "eval": list(cfg.eval_sentences)}
    d = animation_defaults()
    lam = d["lam"]
    methods = {
        "(a) spline with attraction (default)": dict(variant=d["variant"], lam=lam[d["variant"]]),
        "(a') spline, the other attraction": dict(
            variant="radius" if d["variant"] == "full" else "full",
            lam=lam["radius" if d["variant"] == "full" else "full"]),
        "(b) linear interpolation": dict(method="linear"),
        "(c) spline, equal weights": dict(variant="equal", lam=lam["equal"]),
        "(d) default, copied visemes": dict(variant=d["variant"], lam=lam[d["variant"]],
                                            copied=True),
        "(e) OpenFaceFX curves": dict(ofx=True)}
    try:
        import openfacefx  # noqa: F401
    except ImportError:
        methods.pop("(e) OpenFaceFX curves")

    def make(tmp: Path) -> dict:
        neutral = lib.person(face).shape
        lips, region = np.asarray(t.regions["lips"]), np.asarray(t.regions["face"])
        seal = lip_seal_field(t)
        fp = t.feature_points
        rows = {m: {"lip": [], "face": [], "classes": []} for m in methods}
        truth_classes, curves_plot, skipped = [], {}, {}
        for sid in cfg.eval_sentences:
            perf = simulate_performance(lib, face, sid)
            times, truth = perf.times, perf.skin.astype(np.float64)
            track = lib.sentence(sid).phoneme_track()
            trn = transcribe(track, min_pause=d["min_pause"])
            truth_classes.append(_class_means(track, times, mouth_measures(truth, t, neutral)))
            for name, m in methods.items():
                vis = pe["copied"] if m.get("copied") else pe["personal"]
                if name in skipped:
                    continue
                if m.get("ofx"):
                    try:
                        c = ofx_curves(track, trn, vis, times)
                    except KeyError as err:     # its curves need a viseme this space lacks
                        skipped[name] = f"needs viseme {err.args[0]}, which the takes lack"
                        continue
                else:
                    c = speech_curves(trn.visemes, vis, times, method=m.get("method", "spline"),
                                      variant=m.get("variant", "full"), lam=m.get("lam"),
                                      hold=d["hold"])
                skin = neutral[None] + space.mean[None] + np.einsum("tk,knd->tnd", c,
                                                                    space.components)
                gap = np.clip(skin[:, fp["2.2"], 1] - skin[:, fp["2.3"], 1], 0.0, None)
                skin = skin + (bilabial_closure(trn.visemes, times) * gap)[:, None, None] * \
                    seal[None]
                le, fe = lip_and_face_errors(skin, truth, lips, region)
                rows[name]["lip"].append(le)
                rows[name]["face"].append(fe)
                rows[name]["classes"].append(_class_means(track, times,
                                                          mouth_measures(skin, t, neutral)))
                if sid == cfg.eval_sentences[0] and name.startswith(("(a)", "(b)", "(d)")):
                    curves_plot[name] = c
            if sid == cfg.eval_sentences[0]:
                np.savez_compressed(tmp / "curves.npz", times=times,
                                    truth=space.encode(truth - neutral[None]),
                                    **{f"m{k}": v for k, v in enumerate(curves_plot.values())})
                (tmp / "curves.json").write_text(json.dumps(list(curves_plot)))
        table = {}
        for name, r in rows.items():
            if name in skipped:
                continue
            table[name] = {"lip_mm": float(np.mean(r["lip"])), "face_mm": float(np.mean(r["face"])),
                           "classes": _merge_classes(r["classes"])}
        default = next(iter(methods))
        a = table[default]["lip_mm"]
        ratios = {k: a / v["lip_mm"] for k, v in table.items() if k != default}
        return {"methods": table, "truth_classes": _merge_classes(truth_classes),
                "ratios_default_over": ratios, "default": default, "skipped": skipped,
                "sentences": list(cfg.eval_sentences)}

    rec = ctx.cache.run("evaluate", f"the new face reading {', '.join(cfg.eval_sentences)}",
                        inputs, make, code=CODE_SPEECH)
    ctx.data["evaluate"] = {"figures": rec.figures, "folder": rec.folder}
    return rec


def _merge_classes(per_sentence: list[dict]) -> dict:
    """Phone-weighted means over sentences of the per-class measures."""
    out: dict = {}
    for cls in PHONE_CLASSES:
        items = [s[cls] for s in per_sentence if cls in s]
        if not items:
            continue
        n = np.array([x["phones"] for x in items], dtype=float)
        out[cls] = {k: float(np.average([x[k] for x in items], weights=n))
                    for k in ("aperture_mm", "jaw_mm")} | {"phones": int(n.sum())}
    return out


def character_for_project(ctx: Context):
    return load_stage_character(ctx.data["face_space"]["folder"], "new face",
                                ctx.library.template)
