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

try:
    from app.model.animation.animate import seal_weights  # noqa: E402
except ImportError:                      # the code before issue 20 (for the "before" figures)
    def seal_weights(gap, closure):
        return closure * np.clip(gap, 0.0, None)
from app.model.animation.evaluation import lip_and_face_errors  # noqa: E402
from app.model.animation.openfacefx_baseline import ofx_curves, ofx_weights  # noqa: E402
from app.model.speech.phonemes import Phone, PhonemeTrack  # noqa: E402
from app.model.speech.transcription import transcribe  # noqa: E402


@dataclass
class Fold:
    person: str
    space: object
    personal: dict
    copied: dict
    nearest: str
    neutral: np.ndarray
    visemes: object = None            # the VisemeSet of the other nine
    weights: dict | None = None       # the affine Face Space weights on them
    farthest: str = ""                # the least similar face of the nine (Fig. 16)


@dataclass
class Setting:
    method: str = "spline"       # spline | linear | ofx
    variant: str = "full"
    lam: float | None = None
    hold: float = 0.0
    min_pause: float = 0.0
    visemes: str = "personal"    # personal | copied | farthest | visemes-only (no targets)
    seal: bool = True
    aligner_style: bool = False
    shrink: float | str | None = "default"   # personalisation towards uniform weights
    articulation: float = 1.0                # the lips' gain (and the jaw's, without jaw_gain)
    jaw_gain: float | None = None            # the gain along the jaw axis (None: articulation)
    opening_gain: float | None = None        # along the lips' opening axis (None: articulation)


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
        from app.model.animation.measures import mouth_indices

        mouth = mouth_indices(t)
        self.idx = np.array(sorted(set(self.face.tolist()) | lips | set(mouth.values())))
        pos = {v: k for k, v in enumerate(self.idx)}
        self.mouth = {k: pos[v] for k, v in mouth.items()}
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
            weights = dict(zip(others, proj.weights))
            self.folds[p] = Fold(p, space, vs.personalise(weights), vs.copy_from(nearest),
                                 nearest, me, vs, weights, others[int(np.argmax(rms))])
            progress(f"  fold {p}: Viseme Space of {len(others)} persons in "
                     f"{time.perf_counter() - t0:.1f} s, nearest face {nearest}, weights "
                     f"{' '.join(f'{w:+.2f}' for w in proj.weights)}")
        self.truth = {}
        for p in persons:
            for s in lib.sentences:
                perf = simulate_performance(lib, p, s.id)
                self.truth[(p, s.id)] = (perf.times, perf.skin[:, self.idx].astype(np.float64))
        self._ofx: dict = {}
        self._personal: dict = {}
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
        vis = self.visemes_of(fold, st)
        if st.method == "ofx":
            c = self.ofx_curves(track, trn, vis, times)
        else:
            c = speech_curves(trn.visemes, vis, times, method=st.method, variant=st.variant,
                              lam=st.lam, hold=st.hold)
        gains = [st.articulation if g is None else g for g in (st.jaw_gain, st.opening_gain)]
        if st.articulation != 1.0 or gains != [1.0, 1.0]:
            from app.model.animation.animate import apply_articulation, rest_coordinates

            try:
                from app.model.animation.animate import articulation_axes
                axes = articulation_axes(fold.space, self.lib.template)
            except ImportError:                   # the code before the separate gains
                axes = None
            c = apply_articulation(c, rest_coordinates(fold.space), st.articulation,
                                   *((axes, gains) if axes is not None else ()))
        return c, trn

    def visemes_of(self, fold: Fold, st: Setting):
        if st.visemes == "copied":
            return fold.copied
        if st.visemes == "farthest":
            return fold.visemes.copy_from(fold.farthest)
        key = (fold.person, st.shrink, st.visemes)
        if key not in self._personal:
            import inspect

            if "shrink" in inspect.signature(fold.visemes.personalise).parameters:
                v = fold.visemes.personalise(fold.weights, shrink=st.shrink)
            else:                                 # the code before issue 20
                v = fold.visemes.personalise(fold.weights)
            if st.visemes == "visemes-only":
                v = dict(v)                       # the paper's 20 points, no phoneme targets
            self._personal[key] = v
        return self._personal[key]

    def ofx_curves(self, track, trn, vis, times):
        if id(track) not in self._ofx:
            self._ofx[id(track)] = ofx_weights(track)
        return ofx_curves(track, trn, vis, times, weights=self._ofx[id(track)])

    # ------------------------------------------------------------------ scoring
    def skins(self, fold: Fold, curves: np.ndarray, trn, times, seal: bool) -> np.ndarray:
        if id(fold.space) in self._decoder:
            comp, rest = self._decoder[id(fold.space)]
        else:
            comp = fold.space.components[:, self.idx].reshape(fold.space.n_components, -1)
            rest = fold.neutral[self.idx] + fold.space.mean[self.idx]
        skin = rest[None] + (curves @ comp).reshape(times.size, -1, 3)
        if seal:
            gap = skin[:, self.iu, 1] - skin[:, self.il, 1]
            sw = seal_weights(gap, bilabial_closure(trn.visemes, times))
            skin = skin + sw[:, None, None] * self.seal[None]
        return skin

    def score(self, st: Setting, persons, split: str, amplitude: bool = True) -> dict:
        from app.model.animation import measures as sm

        lips, face, per_person = [], [], {}
        ratios = {m: [] for m in sm.MEASURES}
        spreads = {m: [] for m in sm.MEASURES}
        r_ap = []
        classes = {c: {m: [] for m in sm.MEASURES} for c in sm.CLASSES}
        truth_classes = {c: {m: [] for m in sm.MEASURES} for c in sm.CLASSES}
        for p in persons:
            fold = self.folds[p]
            lp = []
            rest = fold.neutral[self.idx]
            for s in self.lib.sentences_of(split):
                times, truth = self.truth[(p, s.id)]
                c, trn = self.curves(fold, s.id, times, st)
                skin = self.skins(fold, c, trn, times, st.seal)
                le, fe = lip_and_face_errors(skin, truth, self.lips_local, self.face_local)
                lips.append(le)
                lp.append(le)
                face.append(fe)
                if not amplitude:
                    continue
                ms = sm.mouth_measures(skin, rest, self.mouth)
                mt = self.truth_measures(p, s.id, rest)
                for m in sm.MEASURES:
                    ratios[m].append(sm.range_ratio(ms[m], mt[m]))
                    spreads[m].append(sm.spread_ratio(times, ms[m], mt[m], s.phones))
                r_ap.append(sm.correlation(ms["aperture"], mt["aperture"]))
                for c_, d in sm.class_means(times, ms, s.phones).items():
                    for m in sm.MEASURES:
                        classes[c_][m].extend(d[m])
                for c_, d in sm.class_means(times, mt, s.phones).items():
                    for m in sm.MEASURES:
                        truth_classes[c_][m].extend(d[m])
            per_person[p] = float(np.mean(lp))
        out = {"lip": float(np.mean(lips)), "face": float(np.mean(face)),
               "per_person": per_person}
        if amplitude:
            def avg(tab):
                return {c: {m: float(np.mean(v)) if v else float("nan") for m, v in d.items()}
                        for c, d in tab.items()}

            out.update({"ratio": {m: float(np.median(v)) for m, v in ratios.items()},
                        "ratio_p10_p90": {m: [float(np.percentile(v, 10)),
                                              float(np.percentile(v, 90))]
                                          for m, v in ratios.items()},
                        "spread": {m: float(np.median(v)) for m, v in spreads.items()},
                        "r_aperture": float(np.median(r_ap)), "classes": avg(classes),
                        "truth_classes": avg(truth_classes)})
        return out

    def truth_measures(self, p: str, sid: str, rest: np.ndarray) -> dict:
        from app.model.animation.measures import mouth_measures

        key = ("measures", p, sid)
        if key not in self._trn:
            self._trn[key] = mouth_measures(self.truth[(p, sid)][1], rest, self.mouth)
        return self._trn[key]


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
LAM_GRID = [1e-6, 1e-5, 3e-5, 1e-4, 3e-4]
HOLDS = [0.0, 0.1]
SHRINKS = [0.0, 0.25, 0.5, 1.0]
RATIO_BAND = (0.9, 1.1)


def _feasible(r: dict) -> bool:
    """All three range ratios (median over the sentences) inside RATIO_BAND, and no phone
    spread ratio below it (where measured): the phones told apart at least as well as the
    band allows (the smoothest settings keep the sentence's span but blur neighbouring phones,
    which the lip vertex error rewards)."""
    return all(RATIO_BAND[0] <= v <= RATIO_BAND[1] for v in r["ratio"].values()) and \
        all(v >= RATIO_BAND[0] for v in r.get("spread", {}).values())


def _ratio_miss(r: dict) -> float:
    """How far the worst range ratio (or phone spread ratio below 1) is from 1 (in log
    terms)."""
    low = [min(v, 1.0) for v in r.get("spread", {}).values()]
    return max(abs(np.log(max(v, 1e-6))) for v in list(r["ratio"].values()) + low)


LIP_TIE = 0.01     # lip vertex errors within 1 % of the least are not told apart


def pick(results: list[tuple[tuple, dict]], shrink_at: int | None = None) -> tuple:
    """The rule that combines the lip vertex error with the range ratio (issue 20): among the
    settings whose aperture, jaw and protrusion range ratios (median over the train sentences)
    all lie in RATIO_BAND, those within LIP_TIE of the least lip vertex error; of those the one
    whose personalisation is nearest to uniform weights (the least shrink, key element
    ``shrink_at``: keep the population's articulation amplitude unless the face predicts
    otherwise), then the least error. When none is in the band, the one whose worst ratio is
    nearest to 1. The error alone rewards a mouth that barely moves."""
    ok = [(k, r) for k, r in results if _feasible(r)]
    if not ok:
        return min(results, key=lambda kr: _ratio_miss(kr[1]))[0]
    least = min(r["lip"] for _, r in ok)
    near = [(k, r) for k, r in ok if r["lip"] <= least * (1.0 + LIP_TIE)]
    if shrink_at is None:
        return min(near, key=lambda kr: kr[1]["lip"])[0]
    return min(near, key=lambda kr: (kr[0][shrink_at], kr[1]["lip"]))[0]


GAIN_LIMITS = (0.7, 2.0)
#: each natural gain and the range ratio it sets: the jaw gain (jaw axis) the jaw drop, the
#: opening gain (the lips' own opening axis) the inner-lip aperture, the lips' gain (the rest
#: of the motion) the protrusion
GAIN_MEASURES = (("articulation", "protrusion"), ("jaw_gain", "jaw"),
                 ("opening_gain", "aperture"))


def next_gains(history: list[tuple[tuple[float, float, float], dict]]
               ) -> tuple[float, float, float]:
    """The (lips, jaw, opening) gains that should put every range ratio at 1, the middle of
    the band, from the ratios measured so far at the gains tried (``history``, oldest first):
    per gain, the secant through its last two trials (the aperture also rides on the jaw, so it
    is not proportional to its own gain), else proportional (exact for the jaw); within
    GAIN_LIMITS."""
    out = []
    for k, (_, measure) in enumerate(GAIN_MEASURES):
        g1, r1 = history[-1][0][k], history[-1][1]["ratio"][measure]
        g = g1 / max(r1, 1e-9)
        if len(history) > 1:
            g0, r0 = history[-2][0][k], history[-2][1]["ratio"][measure]
            if abs(g1 - g0) > 1e-6 and (r1 - r0) / (g1 - g0) > 1e-3:
                g = g1 + (1.0 - r1) * (g1 - g0) / (r1 - r0)
        out.append(float(np.clip(g, *GAIN_LIMITS)))
    return tuple(out)


def _centred(r: dict) -> bool:
    """All ratios within a quarter of the band of 1 (no further correction needed)."""
    quarter = 0.25 * (RATIO_BAND[1] - RATIO_BAND[0])
    return all(abs(v - 1.0) <= quarter for v in r["ratio"].values())


def _gained(st: Setting, g: tuple[float, float, float]) -> Setting:
    return replace(st, articulation=g[0], jaw_gain=g[1], opening_gain=g[2])


def choose(ev: Evaluator, persons, log=print) -> dict:
    """Defaults from the TRAIN sentences only.

    1. Every (lambda, hold, personalisation shrink) of the grid at all gains 1.
    2. Each setting's three natural gains (issue 20: one gain on every deformation left the jaw
       at the band's top edge before the lips reached its bottom): the jaw gain on the part of
       the motion along the jaw axis of Viseme Space, the opening gain along the lips' own
       opening axis, the lips' gain on the rest (``app.model.animation.animate.
       articulation_axes``); chosen to put the jaw, aperture and protrusion ratios (median
       over the sentences) at 1, the middle of RATIO_BAND (:func:`next_gains`, corrected by
       the measured ratios).
       Every setting is scored at the gains its ratios at gain 1 predict (ranking the settings
       at gain 1 would favour the smoothest again, whose small motion the lip vertex error
       rewards); the five with the least lip vertex error there among those whose phone spread
       ratios are at least 0.9 of their range ratios are corrected further.
    3. Of those in the band (range ratios in it, phone spread ratios not below it), the ones
       within 1 % of the least lip vertex error; among them the
       one nearest to uniform personalisation weights (the least shrink), then the least
       error (:func:`pick`); when none is in the band, the one whose worst ratio is nearest
       to 1.
    """
    grid = []
    for shrink in SHRINKS:
        for hold in HOLDS:
            for lam in LAM_GRID:
                r = ev.score(Setting(variant="full", lam=lam, hold=hold, shrink=shrink),
                             persons, "train")
                grid.append(((lam, hold, shrink, 1.0, 1.0, 1.0), r))
                log(f"  full lambda {lam:.0e} hold {hold:g} shrink {shrink:g}: lip "
                    f"{r['lip']:.3f} mm, ratios " + " ".join(f"{m} {v:.2f}" for m, v in
                                                             r["ratio"].items()))
    # every setting at the gains its ratios at gain 1 predict (ranking them at gain 1 would
    # favour the smoothest ones again, whose small motion the lip vertex error rewards)
    first = []
    for (lam, hold, shrink, *_), r in grid:
        base = Setting(variant="full", lam=lam, hold=hold, shrink=shrink)
        g = next_gains([((1.0, 1.0, 1.0), r)])
        r1 = ev.score(_gained(base, g), persons, "train")
        first.append(((lam, hold, shrink), base, [((1.0, 1.0, 1.0), r), (g, r1)]))
        log(f"  at gains lips {g[0]:.3f} jaw {g[1]:.3f} opening {g[2]:.3f}: lambda {lam:.0e} "
            f"hold {hold:g} shrink {shrink:g}: lip {r1['lip']:.3f} mm, ratios "
            + " ".join(f"{m} {v:.2f}" for m, v in r1["ratio"].items())
            + ", spread " + " ".join(f"{v:.2f}" for v in r1["spread"].values()))
    rescored = []
    def promising(r):      # phones told apart well enough once the spans are at 1
        return all(r["spread"][m] >= RATIO_BAND[0] * r["ratio"][m] for m in r["ratio"])

    ranked = sorted(first, key=lambda x: (not promising(x[2][-1][1]), x[2][-1][1]["lip"]))
    for key, base, history in ranked[:5]:
        for _ in range(3):                 # the spans are nearly, not exactly, linear in them
            if _centred(history[-1][1]):
                break
            g = next_gains(history)
            r2 = ev.score(_gained(base, g), persons, "train")
            history.append((g, r2))
            log(f"  again at gains lips {g[0]:.3f} jaw {g[1]:.3f} opening {g[2]:.3f}: lambda "
                f"{key[0]:.0e} hold {key[1]:g} shrink {key[2]:g}: lip {r2['lip']:.3f} mm, "
                "ratios " + " ".join(f"{m} {v:.2f}" for m, v in r2["ratio"].items())
                + ", spread " + " ".join(f"{v:.2f}" for v in r2["spread"].values()))
        g, r2 = history[-1]
        rescored.append(((*key, *g), r2))
    lam_f, hold, shrink, *gains = pick(rescored or grid, shrink_at=2)
    gains = tuple(gains)
    best = {"full": lam_f}
    table = {"full": [[k[0], k[1], k[2], r["lip"], r["ratio"]] for k, r in grid],
             "rescored": [[*k, r["lip"], r["ratio"]] for k, r in rescored]}
    for variant in ("radius", "equal"):
        rs = [((lam,), ev.score(_gained(Setting(variant=variant, lam=lam, hold=hold,
                                                shrink=shrink), gains), persons, "train"))
              for lam in LAM_GRID]
        best[variant] = pick(rs)[0]
        table[variant] = [[k[0], r["lip"], r["ratio"]] for k, r in rs]
        log(f"  {variant:<7} lambda " + " ".join(f"{k[0]:.0e}:{r['lip']:.2f}/"
                                              f"{r['ratio']['aperture']:.2f}" for k, r in rs)
            + f"  -> {best[variant]:.0e}")
    variant = "full"
    pauses = [0.0, 0.04, 0.08, 0.12, 0.16, 0.25]
    ps = [ev.score(_gained(Setting(variant=variant, lam=best[variant], hold=hold, shrink=shrink,
                                   min_pause=m, aligner_style=True), gains), persons,
                   "train", amplitude=False)["lip"]
          for m in pauses]
    min_pause = pauses[int(np.argmin(ps))]
    log("  min-pause (aligner-style tracks) " + " ".join(f"{m:g}:{s:.3f}"
                                                        for m, s in zip(pauses, ps))
        + f"  -> {min_pause:g}")
    log(f"  chosen: lambda {lam_f:.0e}, hold {hold:g} s, shrink {shrink:g}, gains lips "
        f"{gains[0]:.3f} jaw {gains[1]:.3f} opening {gains[2]:.3f}, min-pause {min_pause:g} s")
    return {"variant": variant, "lam": best, "hold": hold, "min_pause": min_pause,
            "personal_shrink": shrink, "articulation_gain": gains[0], "jaw_gain": gains[1],
            "opening_gain": gains[2],
            "train_lip_mm": {"rule": f"all range ratios in {RATIO_BAND}, each setting at the "
                                     "gains (lips, jaw, opening) that put the protrusion, jaw "
                                     "and aperture ratios at 1; within 1 % of the least lip "
                                     "vertex error, the least personalisation shrink",
                             **table, "min_pause": dict(zip(map(str, pauses), ps))}}


def write_defaults(chosen: dict, path: Path) -> None:
    from app.io.atomic import atomic_write_text

    doc = {"format": "viseme-studio.animation-defaults",
           "note": "chosen on the train sentences by benchmarks/bench_animate.py --choose (never on "
                   "the held-out sentences it reports)",
           "variant": chosen["variant"], "lam": chosen["lam"], "hold": chosen["hold"],
           "min_pause": chosen["min_pause"], "personal_shrink": chosen["personal_shrink"],
           "articulation_gain": chosen["articulation_gain"], "jaw_gain": chosen["jaw_gain"],
           "opening_gain": chosen["opening_gain"],
           "train_lip_mm": chosen["train_lip_mm"]}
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


# ------------------------------------------------------------------------------------ amplitude
def print_classes(table: dict, log=print) -> None:
    """Per phone class: inner-lip aperture / jaw drop / protrusion (mm), middle third of each
    phone, ground truth and every method."""
    from app.model.animation.measures import CLASSES

    first = next(iter(table.values()))
    log("  per phone class, middle third of each phone: aperture / jaw drop / protrusion (mm)")
    log("  " + f"{'':<44}" + "".join(f"{c:>20}" for c in CLASSES))
    rows = [("ground truth", first["truth_classes"])] + [(k, r["classes"]) for k, r in
                                                         table.items()]
    for name, cl in rows:
        log("  " + f"{name:<44}" + "".join(
            f"{cl[c]['aperture']:6.1f} /{cl[c]['jaw']:5.1f} /{cl[c]['protrusion']:5.1f}"
            for c in CLASSES))


def default_face_ranges(lib, ev, log=print) -> dict:
    """The built-in default face speaking the held-out sentences with the full speech model:
    its 5-95 % spans of aperture, jaw and protrusion (median over the sentences) against the
    library's median reference speaker (the median over the persons of their own medians)."""
    from app.io.speech_model import default_character, default_speech_model
    from app.model.animation import measures as sm
    from app.model.animation.animate import animate_performance
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults

    space, vis = default_speech_model(lib)
    ch = default_character(lib)
    visemes = vis.personalise(ch.weights)
    idx = sm.mouth_indices(ch.template)
    mine = {m: [] for m in sm.MEASURES}
    for s in lib.sentences_of("heldout"):
        trn = transcribe(s.phoneme_track(), min_pause=animation_defaults()["min_pause"])
        doc = PerformanceDoc(name="x", source={"kind": "library"}, transcription=trn)
        clip = animate_performance(doc, ch.template, space, visemes)
        ms = sm.mouth_measures(clip.skins(), ch.template.vertices, idx)
        for m in sm.MEASURES:
            mine[m].append(sm.span(ms[m]))
    persons = {m: [] for m in sm.MEASURES}
    for p in ev.folds:
        rest = ev.folds[p].neutral[ev.idx]
        spans = {m: [] for m in sm.MEASURES}
        for s in lib.sentences_of("heldout"):
            mt = ev.truth_measures(p, s.id, rest)
            for m in sm.MEASURES:
                spans[m].append(sm.span(mt[m]))
        for m in sm.MEASURES:
            persons[m].append(float(np.median(spans[m])))
    out = {}
    for m in sm.MEASURES:
        face, med = float(np.median(mine[m])), float(np.median(persons[m]))
        out[m] = {"default_face_mm": face, "median_speaker_mm": med, "ratio": face / med,
                  "speakers_mm": [float(np.min(persons[m])), float(np.max(persons[m]))]}
        log(f"  {m:<11} default face span {face:5.2f} mm, median speaker {med:5.2f} mm "
            f"(speakers {np.min(persons[m]):.2f}-{np.max(persons[m]):.2f}): ratio "
            f"{face / med:.2f}")
    return out


# ------------------------------------------------------------------------------------ main
def _load() -> str:
    import os

    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _st(d: dict, **kw) -> Setting:
    """A method's setting with the defaults' key hold, min-pause and natural gains."""
    base = {"hold": d["hold"], "min_pause": d["min_pause"],
            "articulation": float(d.get("articulation_gain", 1.0)),
            "jaw_gain": float(d["jaw_gain"]) if "jaw_gain" in d else None,
            "opening_gain": float(d["opening_gain"]) if "opening_gain" in d else None}
    return Setting(**{**base, **kw})


def _default(d: dict, **kw) -> Setting:
    return _st(d, variant=d["variant"], lam=d["lam"][d["variant"]], **kw)


METHODS = {
    "(a) spline, full W=S^-1": lambda d: _st(d, variant="full", lam=d["lam"]["full"]),
    "(a) spline, radius 1/r": lambda d: _st(d, variant="radius", lam=d["lam"]["radius"]),
    "(a) default, no lip seal": lambda d: _default(d, seal=False),
    "(b) linear interpolation": lambda d: _st(d, method="linear"),
    "(c) spline, equal weights": lambda d: _st(d, variant="equal", lam=d["lam"]["equal"]),
    "(d) default, copied visemes": lambda d: _default(d, visemes="copied"),
    "(e) OpenFaceFX curves": lambda d: _st(d, method="ofx", hold=0.0),
    "(f) default, copied from the least similar": lambda d: _default(d, visemes="farthest"),
    "(g) default, the 20 viseme points only": lambda d: _default(d, visemes="visemes-only"),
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
          f"min-pause {d['min_pause']} s, personal shrink {d.get('personal_shrink', '-')}, gains "
          f"lips {d.get('articulation_gain', 1.0):.3f} jaw {d.get('jaw_gain', '-')} opening "
          f"{d.get('opening_gain', '-')}",
          flush=True)
    print(f"\nheld-out sentences, leave one person out ({len(persons)} folds):", flush=True)
    print(f"  {'method':<30} {'lip vertex error':>17} {'face vertex error':>18}")
    table = {}
    for name, make in METHODS.items():
        r = ev.score(make(d), persons, "heldout")
        table[name] = r
        print(f"  {name:<44} {r['lip']:7.3f} mm {r['face']:7.3f} mm   range ratio "
              + " ".join(f"{m} {v:.2f}" for m, v in r["ratio"].items())
              + "   phone spread " + " ".join(f"{v:.2f}" for v in r["spread"].values())
              + f"   r(aperture) {r['r_aperture']:.2f}", flush=True)
    print_classes(table)
    default = "(a) spline, full W=S^-1" if d["variant"] == "full" else "(a) spline, radius 1/r"
    a_lip = table[default]["lip"]
    ratios = {"(a)/(b)": a_lip / table["(b) linear interpolation"]["lip"],
              "(a)/(e)": a_lip / table["(e) OpenFaceFX curves"]["lip"],
              "personalised/copied (a)/(d)": a_lip / table["(d) default, copied visemes"]["lip"],
              "personalised/least-similar (a)/(f)":
                  a_lip / table["(f) default, copied from the least similar"]["lip"]}
    targets = {"(a)/(b)": 0.75, "(a)/(e)": 0.85, "personalised/copied (a)/(d)": 0.8,
               "personalised/least-similar (a)/(f)": 1.0}
    print("  ratios on the lips (target):")
    for k, v in ratios.items():
        print(f"    {k:<36} {v:.3f} (<= {targets[k]}) {'met' if v <= targets[k] else 'MISSED'}")
    results.update({"heldout": table, "ratios": ratios, "default": default})
    print("\nthe default face (no ground truth) against the library's median speaker, held-out "
          "sentences:", flush=True)
    results["default_face"] = default_face_ranges(lib, ev)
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
