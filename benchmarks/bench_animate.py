"""Realism and speed of the Animation tool (SPEC steps 8 and 10), leaving one reference person out.

Run: ``python benchmarks/bench_animate.py [--choose] [--figures docs/img] [--json out.json]``

For every reference person P of the built-in library in turn: Viseme Space and the visemes are
built from the other nine persons' train sentences (from their painted dots, as a capture
session measures them), P's Face Space weights are the affine projection of P's neutral face onto
the other nine, and P's visemes are personalised from them. P's held-out sentences are then
synthesised from their phoneme tracks and compared with P's ground truth (the articulatory
simulator, head motion removed): lip vertex error (per frame the largest lip-vertex distance,
averaged over frames) and mean face vertex error, mm. Methods:

  (a) this method: the smoothing spline with attraction (default variant and lambda);
      both readings of the attraction are reported ("full" W = S^-1, "radius" 1/r);
  (b) straight point-to-point interpolation between the same viseme points at the same times;
  (c) the same spline with equal weights (no attraction; its own lambda chosen on train);
  (d) (a) with the visemes copied from the most similar single reference person (smallest RMS
      distance between neutral faces) instead of personalised;
  (e) OpenFaceFX (PyPI ``openfacefx``, JALI rules on): its 15 viseme-weight curves from the same
      phoneme track, each curve driving the personalised point of the matching viseme of ours
      (sil->neutral, PP->bilabial, FF->labiodental, TH->dental, DD/kk/SS/nn->lingual,
      CH->postalveolar, RR->approximant, aa->vowel_open, E->vowel_mid_front,
      I->vowel_close_front, O->vowel_mid_rounded, U->vowel_close_rounded; a consonant takes the
      rounded/widened variant our transcription gives the frame), so the two differ only in how
      the curves are made.

All methods share the decoding (and the lip seal during p b m; "(a) no seal" shows its effect).
``--choose`` picks the variant, lambda, the key hold and ``transcribe --min-pause`` on the TRAIN
sentences only (same leave-one-out folds) and writes ``resources/animation/defaults.json``;
min-pause is scored on aligner-style tracks (half the word boundaries get a 30-70 ms gap cut out
of the word's last phone, as forced aligners leave them; the person still spoke the original
timing). Then: synthesis + decode speed for one minute of speech, GLB size and MP4 time for 10 s.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from app.model.animation.animate import (  # noqa: E402
    bilabial_closure,
    lip_seal_field,
    speech_curves,
)
from app.model.animation.evaluation import lip_and_face_errors  # noqa: E402
from app.model.speech.phonemes import Phone, PhonemeTrack  # noqa: E402
from app.model.speech.transcription import phone_rules, transcribe  # noqa: E402

OFX_MAP = {"sil": "neutral", "PP": "bilabial", "FF": "labiodental", "TH": "dental",
           "DD": "lingual", "kk": "lingual", "SS": "lingual", "nn": "lingual",
           "CH": "postalveolar", "RR": "approximant", "aa": "vowel_open", "E": "vowel_mid_front",
           "I": "vowel_close_front", "O": "vowel_mid_rounded", "U": "vowel_close_rounded"}
CONSONANT_CLASSES = {"bilabial", "labiodental", "dental", "lingual", "postalveolar", "approximant"}


@dataclass
class Fold:
    person: str
    space: object
    personal: dict
    copied: dict
    nearest: str
    neutral: np.ndarray


@dataclass
class Setting:
    method: str = "spline"       # spline | linear | ofx
    variant: str = "full"
    lam: float | None = None
    hold: float = 0.0
    min_pause: float = 0.0
    visemes: str = "personal"    # personal | copied
    seal: bool = True
    aligner_style: bool = False


class Evaluator:
    """Ground truth, folds and a fast decoder restricted to the face vertices."""

    def __init__(self, lib, data, persons, progress=print):
        from app.model.face_space.space import affine_projection
        from app.model.studio.library import simulate_performance
        from app.model.viseme_space.space import fit_viseme_space

        self.lib = lib
        t = lib.template
        self.face = np.asarray(t.regions["face"])
        lips = set(np.asarray(t.regions["lips"]).tolist())
        fp = t.feature_points
        self.idx = np.array(sorted(set(self.face.tolist()) | lips | {fp["2.2"], fp["2.3"]}))
        pos = {v: k for k, v in enumerate(self.idx)}
        self.lips_local = np.array([pos[v] for v in sorted(lips)])
        self.face_local = np.array([pos[v] for v in self.face])
        self.iu, self.il = pos[fp["2.2"]], pos[fp["2.3"]]
        self.seal = lip_seal_field(t)[self.idx]
        self.folds: dict[str, Fold] = {}
        refs = [p.id for p in lib.references]
        for p in persons:
            t0 = time.perf_counter()
            others = [r for r in refs if r != p]
            space, vs = fit_viseme_space([d for d in data if d.person_id != p], t, seed=0)
            shapes = np.stack([lib.person(r).shape for r in others])
            me = lib.person(p).shape
            proj = affine_projection(shapes, me)
            rms = np.sqrt(((shapes - me[None]) ** 2).sum(-1).mean(-1))
            nearest = others[int(np.argmin(rms))]
            self.folds[p] = Fold(p, space, vs.personalise(dict(zip(others, proj.weights))),
                                 vs.copy_from(nearest), nearest, me)
            progress(f"  fold {p}: Viseme Space of {len(others)} persons in "
                     f"{time.perf_counter() - t0:.1f} s, nearest face {nearest}, weights "
                     f"{' '.join(f'{w:+.2f}' for w in proj.weights)}")
        self.truth = {}
        for p in persons:
            for s in lib.sentences:
                perf = simulate_performance(lib, p, s.id)
                self.truth[(p, s.id)] = (perf.times, perf.skin[:, self.idx].astype(np.float64))
        self._ofx: dict = {}
        self._tracks: dict = {}
        self._trn: dict = {}
        self._decoder = {id(f.space): (f.space.components[:, self.idx].reshape(f.space.n_components, -1),
                             f.neutral[self.idx] + f.space.mean[self.idx])
                         for f in self.folds.values()}

    # ------------------------------------------------------------------ inputs
    def track(self, sid: str, aligner_style: bool) -> PhonemeTrack:
        key = (sid, aligner_style)
        if key not in self._tracks:
            tr = self.lib.sentence(sid).phoneme_track()
            self._tracks[key] = aligner_gaps(tr, seed=sum(map(ord, sid))) if aligner_style else tr
        return self._tracks[key]

    def transcription(self, sid: str, st: Setting):
        key = (sid, st.aligner_style, st.min_pause)
        if key not in self._trn:
            self._trn[key] = transcribe(self.track(sid, st.aligner_style), min_pause=st.min_pause)
        return self._trn[key]

    def curves(self, fold: Fold, sid: str, times: np.ndarray, st: Setting):
        track = self.track(sid, st.aligner_style)
        trn = self.transcription(sid, st)
        vis = fold.personal if st.visemes == "personal" else fold.copied
        if st.method == "ofx":
            c = self.ofx_curves(track, trn, vis, times)
        else:
            c = speech_curves(trn.visemes, vis, times, method=st.method, variant=st.variant,
                              lam=st.lam, hold=st.hold)
        return c, trn

    def ofx_curves(self, track, trn, vis, times):
        from openfacefx import CoartParams, PhonemeSegment, build_viseme_curves
        from openfacefx.visemes import VISEMES

        key = id(track)
        if key not in self._ofx:
            segs = [PhonemeSegment("sil" if p.label == "SIL" else p.label, p.start, p.end)
                    for p in track.phones]
            t, m = build_viseme_curves(segs, fps=100.0, params=CoartParams(jali=True))
            self._ofx[key] = (t, m)
        t, m = self._ofx[key]
        w = np.stack([np.interp(times, t, m[:, j]) for j in range(m.shape[1])], axis=1)
        w /= np.maximum(w.sum(1, keepdims=True), 1e-9)
        lips = frame_lips(trn, times)
        out = np.zeros((times.size, len(next(iter(vis.values())).mean)))
        for j, name in enumerate(VISEMES):
            ours = OFX_MAP[name]
            if ours in CONSONANT_CLASSES:
                pts = np.stack([vis[f"{ours}_{lip}"].mean for lip in lips])
            else:
                pts = np.broadcast_to(vis[ours].mean, out.shape)
            out += w[:, j:j + 1] * pts
        return out

    # ------------------------------------------------------------------ scoring
    def skins(self, fold: Fold, curves: np.ndarray, trn, times, seal: bool) -> np.ndarray:
        if id(fold.space) in self._decoder:
            comp, rest = self._decoder[id(fold.space)]
        else:
            comp = fold.space.components[:, self.idx].reshape(fold.space.n_components, -1)
            rest = fold.neutral[self.idx] + fold.space.mean[self.idx]
        skin = rest[None] + (curves @ comp).reshape(times.size, -1, 3)
        if seal:
            gap = np.clip(skin[:, self.iu, 1] - skin[:, self.il, 1], 0.0, None)
            sw = bilabial_closure(trn.visemes, times) * gap
            skin = skin + sw[:, None, None] * self.seal[None]
        return skin

    def score(self, st: Setting, persons, split: str) -> dict:
        lips, face, per_person = [], [], {}
        for p in persons:
            fold = self.folds[p]
            lp = []
            for s in self.lib.sentences_of(split):
                times, truth = self.truth[(p, s.id)]
                c, trn = self.curves(fold, s.id, times, st)
                skin = self.skins(fold, c, trn, times, st.seal)
                le, fe = lip_and_face_errors(skin, truth, self.lips_local, self.face_local)
                lips.append(le)
                lp.append(le)
                face.append(fe)
            per_person[p] = float(np.mean(lp))
        return {"lip": float(np.mean(lips)), "face": float(np.mean(face)),
                "per_person": per_person}


def frame_lips(trn, times) -> list[str]:
    """The lip variant (rounded/widened) of the transcription at each frame time."""
    rules = phone_rules()
    starts = np.array([v.start for v in trn.visemes])
    out = []
    for t in times:
        k = int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1))
        name = trn.visemes[k].viseme
        if name.endswith("_rounded"):
            out.append("rounded")
        elif name.endswith("_widened"):
            out.append("widened")
        else:
            ph = trn.visemes[k].phoneme
            lip = rules[ph].lips if ph in rules else "widened"
            out.append(lip if lip in ("rounded", "widened") else "widened")
    return out


def aligner_gaps(track: PhonemeTrack, *, seed: int) -> PhonemeTrack:
    """The track as a forced aligner tends to give it: at half of the word boundaries (without a
    pause) a 30-70 ms gap cut from the end of the word's last phone (which keeps >= 30 ms)."""
    rng = np.random.default_rng(seed)
    phones = list(track.phones)
    ends = {round(w.end, 6) for w in track.words}
    for i in range(len(phones) - 1):
        p, q = phones[i], phones[i + 1]
        if p.label == "SIL" or q.label == "SIL" or round(p.end, 6) not in ends:
            continue
        if abs(q.start - p.end) > 1e-6 or rng.random() < 0.5:
            continue
        gap = float(rng.uniform(0.03, 0.07))
        if p.end - gap - p.start >= 0.03:
            phones[i] = replace(p, end=p.end - gap)
    return PhonemeTrack([Phone(p.label, p.start, p.end) for p in phones], track.words,
                        source=track.source + " (aligner-style gaps)")


# ------------------------------------------------------------------------------------ choosing
LAM_GRID = [10.0 ** e for e in np.arange(-7.0, -1.49, 0.5)]


def choose(ev: Evaluator, persons, log=print) -> dict:
    """Defaults from the TRAIN sentences only."""
    best: dict = {}
    table = {}
    for variant in ("full", "radius", "equal"):
        scores = []
        for lam in LAM_GRID:
            r = ev.score(Setting(variant=variant, lam=lam), persons, "train")
            scores.append(r["lip"])
        k = int(np.argmin(scores))
        best[variant] = LAM_GRID[k]
        table[variant] = scores
        log(f"  {variant:<7} lambda " + " ".join(f"{lam:.0e}:{s:.2f}" for lam, s in
                                              zip(LAM_GRID, scores)) + f"  -> {LAM_GRID[k]:.0e}")
    variant = min(("full", "radius"), key=lambda v: min(table[v]))
    holds = [0.0, 0.03, 0.06, 0.1]
    hs = [ev.score(Setting(variant=variant, lam=best[variant], hold=h), persons, "train")["lip"]
          for h in holds]
    hold = holds[int(np.argmin(hs))]
    log("  hold " + " ".join(f"{h:g}:{s:.3f}" for h, s in zip(holds, hs)) + f"  -> {hold:g}")
    pauses = [0.0, 0.04, 0.08, 0.12, 0.16, 0.25]
    ps = [ev.score(Setting(variant=variant, lam=best[variant], hold=hold, min_pause=m,
                           aligner_style=True), persons, "train")["lip"] for m in pauses]
    min_pause = pauses[int(np.argmin(ps))]
    log("  min-pause (aligner-style tracks) " + " ".join(f"{m:g}:{s:.3f}"
                                                        for m, s in zip(pauses, ps))
        + f"  -> {min_pause:g}")
    return {"variant": variant, "lam": best, "hold": hold, "min_pause": min_pause,
            "train_lip_mm": {"lambda_grid": LAM_GRID, **table, "hold": dict(zip(map(str, holds), hs)),
                             "min_pause": dict(zip(map(str, pauses), ps))}}


def write_defaults(chosen: dict, path: Path) -> None:
    from app.io.atomic import atomic_write_text

    doc = {"format": "viseme-studio.animation-defaults",
           "note": "chosen on the train sentences by benchmarks/bench_animate.py --choose (never on "
                   "the held-out sentences it reports)",
           "variant": chosen["variant"], "lam": chosen["lam"], "hold": chosen["hold"],
           "min_pause": chosen["min_pause"], "train_lip_mm": chosen["train_lip_mm"]}
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


# ------------------------------------------------------------------------------------ speed
def speed(lib, space, personal: dict, defaults: dict, log=print) -> dict:
    from app.export import export_clip
    from app.model.animation.animate import build_clip, tongue_curves
    from app.model.animation.trajectory import frame_times
    from app.model.face_space.character import character_from_person

    phones, t0 = [], 0.0
    held = lib.sentences_of("heldout") + lib.sentences_of("train")
    k = 0
    while t0 < 60.0:
        s = held[k % len(held)]
        for lab, a, b in s.phones:
            phones.append(Phone(lab, t0 + a, t0 + b))
        t0 += s.duration
        k += 1
    track = PhonemeTrack(phones, source="benchmark minute")
    char = character_from_person(lib, [p.id for p in lib.persons if not p.is_reference][0])
    out = {}
    best, cpu = 1e9, 1e9
    for _ in range(5):
        a = time.perf_counter()
        ca = time.process_time()
        trn = transcribe(track, min_pause=defaults["min_pause"])
        times = frame_times(track.start, track.end, 25.0)
        c = speech_curves(trn.visemes, personal, times, variant=defaults["variant"],
                          lam=defaults["lam"][defaults["variant"]], hold=defaults["hold"])
        clip = build_clip(char.template, space, c, times, 25.0,
                          tongue=tongue_curves(trn, times),
                          closure=bilabial_closure(trn.visemes, times))
        mid = time.perf_counter()
        skins = clip.skins(dtype=np.float32)
        end = time.perf_counter()
        cpu = min(cpu, time.process_time() - ca)
        if end - a < best:
            best, synth = end - a, mid - a
    dur = track.end - track.start
    out["minute_seconds"] = best
    out["minute_synthesis_seconds"] = synth
    out["minute_cpu_seconds"] = cpu
    out["minute_duration"] = dur
    out["realtime_factor"] = dur / best
    log(f"  synthesis + decode of {dur:.1f} s of speech ({skins.shape[0]} frames, all "
        f"{skins.shape[1]} skin vertices, float32): {1000 * best:.0f} ms = {dur / best:.0f}x "
        f"real time (synthesis alone: transcription, spline, jaw, tongue, seal, clip "
        f"{1000 * synth:.0f} ms = {dur / synth:.0f}x); CPU time {1000 * cpu:.0f} ms = "
        f"{dur / cpu:.0f}x")
    n10 = int(10 * 25) + 1
    clip10 = build_clip(char.template, space, c[:n10], times[:n10], 25.0,
                        tongue=clip.tongue[:n10], closure=bilabial_closure(trn.visemes, times[:n10]))
    tmp = Path(__import__("tempfile").mkdtemp(prefix="bench-animate-"))
    a = time.perf_counter()
    glb = export_clip(clip10, tmp / "ten.glb")
    out["glb_seconds"] = time.perf_counter() - a
    out["glb_bytes"] = glb.stat().st_size
    log(f"  GLB of 10 s: {out['glb_bytes'] / 2**20:.2f} MiB, written in {out['glb_seconds']:.2f} s")
    try:
        a = time.perf_counter()
        export_clip(clip10, tmp / "ten.mp4")
        out["mp4_seconds"] = time.perf_counter() - a
        log(f"  MP4 of 10 s (no audio): {out['mp4_seconds']:.1f} s")
    except Exception as err:            # the MP4 exporter may be missing on this branch
        log(f"  MP4 of 10 s: not measured ({err})")
    return out


# ------------------------------------------------------------------------------------ main
def _load() -> str:
    import os

    return " ".join(f"{x:.1f}" for x in os.getloadavg())


METHODS = {
    "(a) spline, full W=S^-1": lambda d: Setting(variant="full", lam=d["lam"]["full"],
                                                 hold=d["hold"], min_pause=d["min_pause"]),
    "(a) spline, radius 1/r": lambda d: Setting(variant="radius", lam=d["lam"]["radius"],
                                                hold=d["hold"], min_pause=d["min_pause"]),
    "(a) default, no lip seal": lambda d: Setting(variant=d["variant"],
                                                  lam=d["lam"][d["variant"]], hold=d["hold"],
                                                  min_pause=d["min_pause"], seal=False),
    "(b) linear interpolation": lambda d: Setting(method="linear", hold=d["hold"],
                                                  min_pause=d["min_pause"]),
    "(c) spline, equal weights": lambda d: Setting(variant="equal", lam=d["lam"]["equal"],
                                                   hold=d["hold"], min_pause=d["min_pause"]),
    "(d) default, copied visemes": lambda d: Setting(variant=d["variant"],
                                                     lam=d["lam"][d["variant"]], hold=d["hold"],
                                                     min_pause=d["min_pause"], visemes="copied"),
    "(e) OpenFaceFX curves": lambda d: Setting(method="ofx", min_pause=d["min_pause"]),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--choose", action="store_true",
                    help="choose the defaults on the train sentences and write them")
    ap.add_argument("--persons", type=int, default=10, help="leave out only the first N persons")
    ap.add_argument("--figures", type=Path, help="write the component plot and filmstrip here")
    ap.add_argument("--json", type=Path, help="write all figures as JSON")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--speed-only", action="store_true",
                    help="only the speed figures, with the default (cached) speech model")
    ap.add_argument("--source", choices=("dots", "skin"), default="dots",
                    help="build Viseme Space from the painted dots (default, as captured) or "
                         "from the ground-truth skin (an upper bound)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the many small products here only contend on the shared 2-core machine
    threadpool_limits(1, user_api="blas")
    from app.io.library_io import build_default_library
    from app.model.animation.trajectory import DEFAULTS_PATH, animation_defaults
    from app.model.viseme_space.training import library_training_data

    t_start = time.perf_counter()
    lib = build_default_library()
    if args.speed_only:
        from app.io.speech_model import default_character, default_speech_model

        space, vis = default_speech_model(lib)
        print(f"speed (load {_load()}):", flush=True)
        speed(lib, space, vis.personalise(default_character(lib).weights), animation_defaults())
        return 0
    refs = [p.id for p in lib.references]
    persons = refs[:args.persons]
    print(f"library: {len(refs)} reference persons, {len(lib.sentences_of('train'))} train / "
          f"{len(lib.sentences_of('heldout'))} held-out sentences", flush=True)
    a = time.perf_counter()
    data = library_training_data(lib, persons=refs, sentences="train", source=args.source)
    print(f"training data ({args.source}) of {len(refs)} persons: "
          f"{time.perf_counter() - a:.1f} s", flush=True)
    ev = Evaluator(lib, data, persons, progress=lambda m: print(m, flush=True))
    results: dict = {"persons": persons}
    if args.choose:
        print("choosing on the train sentences:", flush=True)
        chosen = choose(ev, persons, log=lambda m: print(m, flush=True))
        write_defaults(chosen, DEFAULTS_PATH)
        animation_defaults.cache_clear()
        results["chosen"] = chosen
        print(f"  wrote {DEFAULTS_PATH}", flush=True)
    d = animation_defaults()
    print(f"defaults: variant {d['variant']}, lambda {d['lam']}, hold {d['hold']} s, "
          f"min-pause {d['min_pause']} s", flush=True)
    print(f"\nheld-out sentences, leave one person out ({len(persons)} folds):", flush=True)
    print(f"  {'method':<30} {'lip vertex error':>17} {'face vertex error':>18}")
    table = {}
    for name, make in METHODS.items():
        r = ev.score(make(d), persons, "heldout")
        table[name] = r
        print(f"  {name:<30} {r['lip']:14.3f} mm {r['face']:15.3f} mm", flush=True)
    default = "(a) spline, full W=S^-1" if d["variant"] == "full" else "(a) spline, radius 1/r"
    a_lip = table[default]["lip"]
    ratios = {"(a)/(b)": a_lip / table["(b) linear interpolation"]["lip"],
              "(a)/(e)": a_lip / table["(e) OpenFaceFX curves"]["lip"],
              "personalised/copied (a)/(d)": a_lip / table["(d) default, copied visemes"]["lip"]}
    targets = {"(a)/(b)": 0.75, "(a)/(e)": 0.85, "personalised/copied (a)/(d)": 0.8}
    print("  ratios on the lips (target):")
    for k, v in ratios.items():
        print(f"    {k:<30} {v:.3f} (<= {targets[k]}) {'met' if v <= targets[k] else 'MISSED'}")
    results.update({"heldout": table, "ratios": ratios, "default": default})
    if not args.no_speed:
        print(f"\nspeed (load {_load()}):", flush=True)
        fold = next(iter(ev.folds.values()))
        results["speed"] = speed(lib, fold.space, fold.personal, d,
                                 log=lambda m: print(m, flush=True))
    if args.figures:
        from benchmarks.animate_figures import component_plot, filmstrip

        args.figures.mkdir(parents=True, exist_ok=True)
        p = persons[0]
        sid = lib.sentences_of("heldout")[0].id
        print(f"\nfigures ({p}, {sid}):", flush=True)
        print("  " + str(component_plot(ev, p, sid, d, args.figures / "animate_components.png",
                                        METHODS, default)), flush=True)
        print("  " + str(filmstrip(ev, p, sid, d, args.figures / "animate_filmstrip.png",
                                   METHODS[default](d))), flush=True)
    results["seconds"] = time.perf_counter() - t_start
    print(f"\ntotal {results['seconds']:.0f} s (load {_load()})", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
