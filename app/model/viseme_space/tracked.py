"""Viseme Space training frames from tracked takes: the painted dots as the Track stage measured
them (SPEC steps 4-5 on real captures).

A :class:`TakeDots` is one take of one person: the 3D dots of every frame in any rigid frame
(the camera frame the Track stage writes, or its head frame), each sample's state
(:mod:`app.capture.track`: tracked, predicted, filled, missing) and the viseme under every frame
(from the take's phoneme timing, :func:`frame_visemes`). :func:`tracked_person_frames` turns a
person's takes into the :class:`app.model.viseme_space.training.PersonFrames` that
:func:`app.model.viseme_space.space.fit_viseme_space` learns from, on the same path as the library's
ground-truth dots: head motion removed from the dots
(:func:`app.model.viseme_space.warp.remove_head_motion`), then the person's RBF warp
(:func:`app.model.viseme_space.warp.make_dot_warp`, fixed on the neutral face fitted to the actor and
its dot layout).

Lost samples, the rule (all thresholds are arguments):

1. A sample counts when its state is *tracked*. *Filled* samples (a gap bridged from the dot's
   own trajectory and its neighbours'), *predicted* ones (a hidden dot guessed from its
   neighbours' motion, 11-14 px off on the simulated takes) and *missing* ones are lost
   (``use_filled=True`` / ``use_predicted=True`` count them too): on the lips, where the gaps
   are, a filled sample is often several mm off (median 5.5 mm on the take the rule was chosen
   on), and leaving them out kept more frames *and* gave a smaller warp error there (5.67 vs
   6.23 mm lip vertex error, 263 vs 250 of 274 frames).
2. The rigid head motion of a frame is fitted on its counted dots only.
3. Slips: a dot that moved unlike its neighbours -- its leave-one-out residual (its displacement
   minus the warp of all the other dots at its place, :meth:`DotWarp.loo_residuals`) larger
   than ``outlier_mm`` -- is lost in that frame; the worst one first, then again, at most
   ``max_outliers`` per frame. This catches identity swaps and bad depth samples, which a
   tracker cannot flag itself.
4. A frame is **dropped** when more than ``max_lost`` of all its dots or more than
   ``max_lost_lips`` of its lip dots are lost; otherwise it is warped **without its lost dots**
   (the same RBF system with their rows removed, :meth:`DotWarp.without`), so a lost dot costs
   accuracy near it, not a frame.
5. A take with fewer than ``min_frames`` frames left is an error naming the take.

Units: mm, seconds.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from app.errors import InputFileError, UserError
from app.model.common.progress import ProgressFn, report

MISSING, TRACKED, PREDICTED, FILLED, DOUBTFUL = 0, 1, 2, 3, 4     # as app.capture.track

MAX_LOST = 0.4           # share of all dots lost above which a frame is dropped
MAX_LOST_LIPS = 0.8      # share of the lip dots lost above which a frame is dropped
OUTLIER_MM = 4.0         # leave-one-out residual above which a dot is a slip in that frame
MAX_OUTLIERS = 12        # slips left out per frame at most
MIN_TAKE_FRAMES = 5      # frames a take must keep


@dataclass(eq=False)
class TakeDots:
    """One tracked take of one person.

    ``name``: the take's file or folder (named in messages); ``labels`` (K,) dot names;
    ``points`` (T, K, 3) mm in any rigid frame (NaN where there is no sample); ``flags`` (T, K)
    uint8 sample states; ``visemes`` (T,) viseme label per frame; ``fps`` frames per second;
    ``person_id``; ``truth_skin`` (T, n, 3) mm head-frame skin of a simulated take (only for
    measuring the warp), else None.
    """

    name: str
    labels: list[str]
    points: np.ndarray
    flags: np.ndarray
    visemes: list[str]
    fps: float = 25.0
    person_id: str = ""
    truth_skin: np.ndarray | None = None
    sentence: str = ""

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        self.flags = np.asarray(self.flags, dtype=np.uint8)
        self.labels = [str(x) for x in self.labels]
        T = self.points.shape[0] if self.points.ndim == 3 else -1
        if self.points.ndim != 3 or self.points.shape[1:] != (len(self.labels), 3):
            raise InputFileError(self.name, f"dots of shape {self.points.shape}, expected "
                                 f"(frames, {len(self.labels)}, 3)")
        if self.flags.shape != self.points.shape[:2]:
            raise InputFileError(self.name, "sample states and dots disagree in shape")
        if len(self.visemes) != T:
            raise InputFileError(self.name, f"{T} frames but {len(self.visemes)} viseme labels "
                                 "(the phoneme timing does not cover the take)")

    @property
    def n_frames(self) -> int:
        return int(self.points.shape[0])

    def in_layout_order(self, names) -> TakeDots:
        """The take with its dots in the order of the layout ``names`` (K,); a take whose
        labels are not exactly the layout's dots is refused, naming the file and the labels."""
        names = [str(n) for n in names]
        have = {lab: k for k, lab in enumerate(self.labels)}
        if len(have) != len(self.labels):
            dup = sorted({lab for lab in self.labels if self.labels.count(lab) > 1})
            raise InputFileError(self.name, f"marker labels repeated: {', '.join(dup[:5])}")
        lost = [n for n in names if n not in have]
        extra = [lab for lab in self.labels if lab not in set(names)]
        if lost or extra:
            what = []
            if lost:
                what.append(f"{len(lost)} of the layout's {len(names)} dots have no marker "
                            f"({', '.join(lost[:4])}{' ...' if len(lost) > 4 else ''})")
            if extra:
                what.append(f"{len(extra)} markers are not in the dot layout "
                            f"({', '.join(extra[:4])}{' ...' if len(extra) > 4 else ''})")
            raise InputFileError(self.name, "the marker labels do not match the dot layout: "
                                 + "; ".join(what))
        idx = np.array([have[n] for n in names])
        if np.array_equal(idx, np.arange(len(names))):
            return self
        return TakeDots(self.name, names, self.points[:, idx], self.flags[:, idx],
                        self.visemes, self.fps, self.person_id, self.truth_skin, self.sentence)


def frame_visemes(track, n_frames: int, fps: float, *, start_frame: int = 0) -> list[str]:
    """(T,) viseme label of every frame ``i`` at ``(start_frame + i) / fps`` s, from a
    :class:`app.model.speech.phonemes.PhonemeTrack` through :func:`app.model.speech.transcription.transcribe`
    (as the reference library labels its frames); ``"neutral"`` outside every viseme."""
    from app.model.speech.transcription import NEUTRAL, transcribe

    tr = transcribe(track)
    starts = np.array([v.start for v in tr.visemes])
    ends = np.array([v.end for v in tr.visemes])
    times = (start_frame + np.arange(int(n_frames))) / float(fps)
    j = np.searchsorted(starts, times, side="right") - 1
    out = []
    for t, k in zip(times, j):
        ok = 0 <= k < len(starts) and t < ends[k] + 1e-9
        out.append(tr.visemes[k].viseme if ok else NEUTRAL)
    return out


@dataclass
class TakeReport:
    """What :func:`tracked_person_frames` did with one take."""

    name: str
    frames: int
    kept: int
    lost_share: float          # share of the samples of kept frames left out of the warp
    slips: int                 # dots left out as slips (rule 3), over all frames
    dropped: list[int] = field(default_factory=list)      # frame indices dropped (rule 4)

    def to_info(self) -> dict:
        """JSON-able figures (stored in the space's ``info["takes"]``)."""
        return {"take": self.name, "frames": self.frames, "kept": self.kept,
                "lost_share": round(self.lost_share, 4), "slips": self.slips}

    def summary(self) -> str:
        return (f"{self.name}: {self.kept} of {self.frames} frames kept, "
                f"{100 * self.lost_share:.1f} % of their dots left out, {self.slips} slips")


class _Reduced:
    """The warp's RBF system without some dots: inverses by block downdate of the stored
    inverse (LRU cache by the kept set), and warping with them (the same as
    :meth:`DotWarp.without`, without forming its (n, k) matrix)."""

    def __init__(self, warp, size: int = 64):
        self.warp = warp
        self.inv = warp.system_inverse
        self.K = warp.n_dots
        self.cache: OrderedDict = OrderedDict()
        self.size = size

    def _inverse(self, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows kept, inverse of the reduced system over them)."""
        key = keep.tobytes()
        hit = self.cache.get(key)
        if hit is not None:
            self.cache.move_to_end(key)
            return hit
        rows = np.concatenate([keep, np.ones(len(self.inv) - self.K, bool)])
        a, s = np.flatnonzero(rows), np.flatnonzero(~rows)
        if len(s):
            red = self.inv[np.ix_(a, a)] - self.inv[np.ix_(a, s)] @ np.linalg.solve(
                self.inv[np.ix_(s, s)], self.inv[np.ix_(s, a)])
        else:
            red = self.inv
        self.cache[key] = (a, red)
        if len(self.cache) > self.size:
            self.cache.popitem(last=False)
        return a, red

    def dots_inverse(self, keep: np.ndarray) -> np.ndarray:
        """(k, k) block of the reduced system's inverse over the kept dots."""
        k = int(keep.sum())
        return self._inverse(keep)[1][:k, :k]

    def deformation(self, keep: np.ndarray, dots: np.ndarray) -> np.ndarray:
        """(F, k, 3) kept dots of F frames (head frame) -> (F, n, 3) mm vertex displacements."""
        a, red = self._inverse(keep)
        k = int(keep.sum())
        disp = np.asarray(dots, dtype=np.float64) - self.warp.neutral_dots[keep]   # (F, k, 3)
        F = disp.shape[0]
        coef = np.zeros((len(self.inv), F * 3))
        coef[a] = red[:, :k] @ np.moveaxis(disp, 0, 1).reshape(k, F * 3)
        out = self.warp.evaluation @ coef                                        # (n, F * 3)
        out = np.moveaxis(out.reshape(-1, F, 3), 1, 0)
        return out if self.warp.lips is None else self.warp.lips.apply(out)


def _slips(dots: np.ndarray, nd: np.ndarray, keep: np.ndarray, reduced: _Reduced,
           outlier_mm: float, max_outliers: int) -> np.ndarray:
    """``keep`` (K,) with the slips of one frame (rule 3) removed."""
    keep = keep.copy()
    for _ in range(max_outliers):
        if keep.sum() < 6:
            break
        inv = reduced.dots_inverse(keep)
        d = dots[keep] - nd[keep]
        r = np.linalg.norm((inv @ d) / np.diag(inv)[:, None], axis=1)
        worst = int(np.argmax(r))
        if r[worst] <= outlier_mm:
            break
        keep[np.flatnonzero(keep)[worst]] = False
    return keep


def tracked_person_frames(person_id: str, template, neutral: np.ndarray, layout, takes: list, *,
                          use_predicted: bool = False, use_filled: bool = False,
                          max_lost: float = MAX_LOST,
                          max_lost_lips: float = MAX_LOST_LIPS, outlier_mm: float | None =
                          OUTLIER_MM, max_outliers: int = MAX_OUTLIERS,
                          min_frames: int = MIN_TAKE_FRAMES, warp_options: dict | None = None,
                          warp_errors=None, reports: list | None = None,
                          progress: ProgressFn | None = None, lip_correction=None):
    """:class:`app.model.viseme_space.training.PersonFrames` of one person from tracked takes.

    Args:
        template: the template (topology, regions, jaw weights of the lip side field).
        neutral: (n, 3) mm the neutral template mesh fitted to the person (where the dots sit).
        layout: the person's :class:`app.model.head.dot_layout.DotLayout` (names, triangles).
        takes: :class:`TakeDots` of this person (any dot order; matched to the layout by name).
        warp_errors: a :class:`app.model.viseme_space.training.WarpErrors`; takes with a
            ``truth_skin`` add the warp's errors of their kept frames to it.
        reports: a list that gets one :class:`TakeReport` per take.
        lip_correction: the inner-lip correction added to the warp
            (:class:`app.model.viseme_space.lip_model.LipCorrection`, e.g.
            :func:`app.model.viseme_space.lip_model.library_lip_correction` of the reference
            library without this person); None: the plain RBF warp.
    The rule for lost samples is in the module docstring. Raises :class:`UserError` naming the
    take when one is unusable.
    """
    from app.model.viseme_space.training import PersonFrames
    from app.model.viseme_space.warp import dot_side, make_dot_warp, remove_head_motion

    if not takes:
        raise UserError(f"person {person_id} has no takes")
    neutral = np.asarray(neutral, dtype=np.float64)
    if neutral.shape != (template.n_vertices, 3):
        raise UserError(f"person {person_id}: neutral face of shape {neutral.shape}, the "
                        f"template has {template.n_vertices} vertices")
    tris = template.triangles()
    nd = layout.positions(neutral, tris)
    warp = make_dot_warp(template, neutral, nd, dot_side(template, layout),
                         **(warp_options or {})).with_lips(lip_correction)
    reduced = _Reduced(warp)
    lips_t = np.asarray(template.regions.get("lips", np.arange(template.n_vertices)))
    face_t = np.asarray(template.regions.get("face", np.arange(template.n_vertices)))
    mouth = template.vertices[lips_t].mean(axis=0)
    lip_dot = np.asarray(layout.groups) == "lips"
    ok_states = (TRACKED,) + ((FILLED,) if use_filled else ()) + \
        ((PREDICTED,) if use_predicted else ())
    defs, labels, take_idx, take_ids = [], [], [], []
    for ti, take in enumerate(takes):
        take = take.in_layout_order(layout.names)
        if take.n_frames < min_frames:
            raise InputFileError(take.name, f"{take.n_frames} frames: a take needs at least "
                                 f"{min_frames}")
        valid = np.isin(take.flags, ok_states) & np.isfinite(take.points).all(-1)
        aligned, _ = remove_head_motion(take.points, nd, mouth_centre=mouth, valid=valid)
        keep = valid.copy()
        slips = 0
        if outlier_mm is not None:
            for t in range(take.n_frames):
                if keep[t].sum() >= 6:
                    k2 = _slips(aligned[t], nd, keep[t], reduced, outlier_mm, max_outliers)
                    slips += int(keep[t].sum() - k2.sum())
                    keep[t] = k2
        lost = 1.0 - keep.mean(axis=1)
        lost_lips = 1.0 - keep[:, lip_dot].mean(axis=1) if lip_dot.any() else np.zeros(len(lost))
        use = (lost <= max_lost) & (lost_lips <= max_lost_lips) & (keep.sum(1) >= 5)
        kept = np.flatnonzero(use)
        if len(kept) < min_frames:
            raise InputFileError(take.name, f"only {len(kept)} of {take.n_frames} frames have "
                                 f"enough dots (at most {100 * max_lost:.0f} % of the dots and "
                                 f"{100 * max_lost_lips:.0f} % of the lip dots lost); a take "
                                 f"needs at least {min_frames}")
        d = np.zeros((len(kept), template.n_vertices, 3))
        patterns: dict[bytes, list[int]] = {}
        for j, t in enumerate(kept):
            patterns.setdefault(keep[t].tobytes(), []).append(j)
        for key, js in patterns.items():
            mask = np.frombuffer(key, dtype=bool)
            if mask.all():
                d[js] = warp.deformation(aligned[kept[js]])
            else:
                d[js] = reduced.deformation(mask, aligned[kept[js]][:, mask])
        if warp_errors is not None and take.truth_skin is not None:
            warp_errors.add(neutral + d, np.asarray(take.truth_skin)[kept], face_t, lips_t)
        defs.append(d.astype(np.float32))
        labels.extend(take.visemes[t] for t in kept)
        take_idx.append(np.full(len(kept), ti))
        take_ids.append(take.sentence or take.name)
        rep = TakeReport(take.name, take.n_frames, len(kept),
                         float(1.0 - keep[kept].mean()), slips,
                         [int(t) for t in np.flatnonzero(~use)])
        if reports is not None:
            reports.append(rep)
        report(progress, (ti + 1) / len(takes), f"{person_id}: {rep.summary()}")
    return PersonFrames(person_id, neutral, np.concatenate(defs), labels,
                        np.concatenate(take_idx), take_ids)
