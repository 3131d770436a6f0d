"""Training data for Viseme Space from the reference library (SPEC steps 4-5).

For every reference person and every chosen sentence, the library's ground truth gives the skin
of every frame (:func:`app.model.studio.library.simulate_performance`). With ``source="dots"`` (the
default, what a capture session measures) only the 116 painted dots are used: the dot layout the
capture studio paints on that person (:func:`app.model.head.dot_layout.make_dot_layout` on the person's
face and texture, as :func:`app.render.capture_sim.render_capture` does), the dots' 3D positions
in the studio frame (head motion included), the head motion removed again from the dots alone
(:func:`app.model.viseme_space.warp.remove_head_motion`), then the RBF warp of the template
(:func:`app.model.viseme_space.warp.make_dot_warp`) fixed on the person's neutral face. With
``source="skin"`` the ground-truth skin itself is used (an upper bound for comparison).

:class:`PersonFrames` is the input of :func:`app.model.viseme_space.space.fit_viseme_space`; tracked
recordings (the Track stage) can build it the same way from tracked dots.

Units: mm, seconds.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from app.errors import UserError
from app.model.common.progress import ProgressFn, report

SOURCES = ("dots", "skin")


@dataclass(eq=False)
class PersonFrames:
    """The frames of one reference person.

    ``neutral`` (n, 3) mm; ``deformations`` (T, n, 3) float32 mm, each frame's skin minus the
    neutral; ``visemes`` (T,) viseme label per frame; ``takes`` (T,) int, which recording each
    frame belongs to (viseme runs never cross takes); ``take_ids`` the sentence of each take.
    """

    person_id: str
    neutral: np.ndarray
    deformations: np.ndarray
    visemes: list[str]
    takes: np.ndarray
    take_ids: list[str] = field(default_factory=list)
    #: (T,) ARPAbet phone label per frame ("SIL" in pauses), or None when the takes came
    #: without phones (then the synthesis backs off to the visemes alone)
    phones: list[str] | None = None
    #: frame rate of the takes (frames/s), for the phone durations of the targets
    fps: float = 25.0

    @property
    def n_frames(self) -> int:
        return int(self.deformations.shape[0])

    def check(self, n_vertices: int) -> None:
        """Raise :class:`UserError` naming the person when the data are inconsistent."""
        if self.neutral is None or np.asarray(self.neutral).size == 0:
            raise UserError(f"person {self.person_id} has no neutral face")
        if np.asarray(self.neutral).shape != (n_vertices, 3):
            raise UserError(f"person {self.person_id}: neutral face of shape "
                            f"{np.asarray(self.neutral).shape}, expected ({n_vertices}, 3)")
        d = self.deformations
        if d.ndim != 3 or d.shape[1:] != (n_vertices, 3):
            raise UserError(f"person {self.person_id}: frames of shape {d.shape}, expected "
                            f"(T, {n_vertices}, 3)")
        if self.phones is not None and len(self.phones) != d.shape[0]:
            raise UserError(f"person {self.person_id}: {d.shape[0]} frames but "
                            f"{len(self.phones)} phone labels")
        if len(self.visemes) != d.shape[0] or len(self.takes) != d.shape[0]:
            raise UserError(f"person {self.person_id}: {d.shape[0]} frames but "
                            f"{len(self.visemes)} viseme labels")
        if d.shape[0] == 0:
            raise UserError(f"person {self.person_id} has no frames")
        if not np.all(np.isfinite(d)):
            raise UserError(f"person {self.person_id}: frames contain NaN or infinite values")


@dataclass(eq=False)
class WarpErrors:
    """Errors of the dot warp against the ground-truth skin, accumulated over frames.

    ``face`` / ``lips``: lists of (T, k) float32 per-vertex errors (mm), one entry per take.
    With ``mouth`` (the vertex indices of the upper and lower inner lip midpoints, FP 2.2 and
    2.3) also ``heights``: per take (4, T) mm the height (y) of the warped upper and lower point
    and of the true ones (:meth:`apertures`).
    """

    face: list[np.ndarray] = field(default_factory=list)
    lips: list[np.ndarray] = field(default_factory=list)
    mouth: tuple[int, int] | None = None
    heights: list[np.ndarray] = field(default_factory=list)

    def apertures(self) -> tuple[np.ndarray, np.ndarray]:
        """(warped, true) inner-lip aperture of every frame (mm; the upper inner lip midpoint's
        height above the lower one's), in the order the frames were added."""
        h = np.concatenate(self.heights, axis=1) if self.heights else np.zeros((4, 0))
        return h[0] - h[1], h[2] - h[3]

    def add(self, est: np.ndarray, truth: np.ndarray, face: np.ndarray, lips: np.ndarray) -> None:
        e = np.linalg.norm(est - truth, axis=-1).astype(np.float32)
        self.face.append(e[:, face])
        self.lips.append(e[:, lips])
        if self.mouth is not None:
            u, lo = self.mouth
            self.heights.append(np.stack([est[:, u, 1], est[:, lo, 1], truth[:, u, 1],
                                          truth[:, lo, 1]]).astype(np.float32))

    def summary(self) -> dict[str, float]:
        """Mean and 95th percentile (mm) on the face and the lips, and the lip vertex error."""
        if not self.face:
            return {}
        f = np.concatenate(self.face)
        lp = np.concatenate(self.lips)
        return {"frames": int(f.shape[0]),
                "face_mean_mm": float(f.mean()), "face_p95_mm": float(np.percentile(f, 95)),
                "lips_mean_mm": float(lp.mean()), "lips_p95_mm": float(np.percentile(lp, 95)),
                "lip_vertex_error_mm": float(lp.max(axis=1).mean())}


def open_aperture_ratio(data: list[PersonFrames], warp_errors: WarpErrors) -> float | None:
    """Mean warped over mean true inner-lip aperture on the open vowel AA (the frames of
    ``vowel_open`` when the frames have no phones), from ``warp_errors`` recorded with
    ``mouth`` while ``data`` was made (the same frames in the same order); None without them."""
    if warp_errors.mouth is None or not warp_errors.heights:
        return None
    warped, true = warp_errors.apertures()
    if len(warped) != sum(d.n_frames for d in data):
        return None
    sel = np.concatenate([np.asarray(d.phones) == "AA" if d.phones is not None else
                          np.asarray(d.visemes) == "vowel_open" for d in data])
    if not sel.any() or true[sel].mean() <= 0:
        return None
    return float(warped[sel].mean() / true[sel].mean())


_LAYOUTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_FRAMES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def person_dot_layout(library, person_id: str):
    """The dots the capture studio paints on this person (on bare skin of their texture), as
    :func:`app.render.capture_sim.render_capture` places them; kept per library object."""
    from app.model.head.dot_layout import make_dot_layout

    cache = _LAYOUTS.setdefault(library, {})
    if person_id not in cache:
        cache[person_id] = make_dot_layout(library.person_template(person_id),
                                           texture=library.person(person_id).texture)
    return cache[person_id]


def resolve_sentences(library, sentences) -> list:
    """``"train"`` / ``"heldout"`` / a list of sentence ids -> the library's sentences."""
    if isinstance(sentences, str):
        if sentences not in ("train", "heldout"):
            return [library.sentence(sentences)]
        chosen = library.sentences_of(sentences)
    else:
        chosen = [library.sentence(s) for s in sentences]
    if not chosen:
        raise UserError(f"the library has no {sentences!r} sentences")
    return chosen


def resolve_persons(library, persons) -> list[str]:
    """None (all reference persons) or a list of ids -> reference person ids (checked)."""
    if persons is None:
        ids = [p.id for p in library.references]
    else:
        ids = [str(p) for p in persons]
        for pid in ids:
            try:
                person = library.person(pid)
            except KeyError as err:
                raise UserError(str(err.args[0])) from None
            if not person.is_reference:
                raise UserError(f"{pid} is not a reference person (it has no speech captures)")
    if len(ids) < 2:
        raise UserError(f"Viseme Space needs at least 2 reference persons, got {len(ids)}")
    if len(set(ids)) != len(ids):
        raise UserError("a reference person is listed twice")
    return ids


def library_fps(library) -> float:
    """The frame rate the library's performances are simulated at (frames/s)."""
    return 25.0


def library_training_data(library, *, persons=None, sentences="train", source: str = "dots",
                          progress: ProgressFn | None = None, warp_errors: WarpErrors | None = None,
                          warp_options: dict | None = None, layouts: dict | None = None,
                          cache: bool = False, inner_lips: bool = True) -> list[PersonFrames]:
    """:class:`PersonFrames` of the chosen reference persons reading the chosen sentences.

    ``sentences``: ``"train"`` (default; held-out sentences are never used to build anything),
    ``"heldout"`` (for evaluation) or a list of ids. ``warp_errors``: when given (and
    ``source="dots"``), the warp's errors against the ground-truth skin are added to it.
    ``layouts``: person id -> dot layout to use (default: :func:`person_dot_layout`).
    ``cache=True`` keeps each person's frames with the library object and reuses them on the
    next call with the same sentences and source (a leave-one-out evaluation builds ten spaces
    from the same persons; about 26 MiB per person on the built-in library).
    ``inner_lips`` (with ``source="dots"``): each person's warp gets the inner-lip correction
    (:mod:`app.model.viseme_space.lip_model`) for its dot layout, fitted on the library's
    *other* reference persons' train sentences (False: the plain RBF warp, as before issue 20).
    Its statistics are gathered on the way when the call covers every reference person's train
    sentences, else in a pass of their own (once per library object and layouts).
    """
    from app.model.studio.library import simulate_performance
    from app.model.viseme_space.lip_model import LipTrainer, cached_lip_corrections
    from app.model.viseme_space.warp import dot_side, make_dot_warp, remove_head_motion

    if source not in SOURCES:
        raise UserError(f"unknown source {source!r}; choose one of {', '.join(SOURCES)}")
    ids = resolve_persons(library, persons)
    chosen = resolve_sentences(library, sentences)
    t = library.template
    tris = t.triangles()
    face = np.asarray(t.regions.get("face", np.arange(t.n_vertices)))
    lips = np.asarray(t.regions.get("lips", face))
    mouth = t.vertices[lips].mean(axis=0)
    out = []
    steps = len(ids) * (len(chosen) + (1 if source == "dots" else 0))
    done = 0
    store = _FRAMES.setdefault(library, {}) if cache else {}
    lips_on = source == "dots" and inner_lips
    corrections = collect = None
    if lips_on:
        lays = {pid: (layouts or {}).get(pid) or person_dot_layout(library, pid) for pid in ids}
        corrections = cached_lip_corrections(library, lays, warp_options=warp_options)
        train = library.sentences_of("train")
        if corrections is None and [s.id for s in chosen] == [s.id for s in train] \
                and set(ids) == {p.id for p in library.references}:
            # every reference person's train frames are simulated below anyway: the
            # statistics are gathered on the way and the frames corrected at the end
            collect = LipTrainer(t, lays, warp_options=warp_options)
        elif corrections is None:
            report(progress, 0.0, "inner-lip model from the library's train sentences")
            corrections = library_lip_corrections(library, lays, warp_options=warp_options)
    pending = []                 # collect: (frames, cache key, truth at the targets, errors)
    for pid in ids:
        key = (pid, tuple(s.id for s in chosen), source,
               repr(sorted((warp_options or {}).items())), lips_on)
        if key in store and warp_errors is None:
            out.append(store[key])
            done += len(chosen) + (1 if source == "dots" else 0)
            report(progress, done / steps, f"{pid}: frames kept from before")
            continue
        person = library.person(pid)
        neutral = np.asarray(person.shape, dtype=np.float64)
        if neutral.shape != (t.n_vertices, 3):
            raise UserError(f"person {pid} has no neutral face on the library's template")
        if source == "dots":
            layout = (layouts or {}).get(pid) or person_dot_layout(library, pid)
            nd = layout.positions(neutral, tris)
            warp = make_dot_warp(t, neutral, nd, dot_side(t, layout), **(warp_options or {}))
            if corrections is not None:
                warp = warp.with_lips(corrections[pid])
            done += 1
            report(progress, done / steps, f"{pid}: dots and warp")
        defs, labels, takes, take_ids, phones = [], [], [], [], []
        truths, errs = [], []
        for k, s in enumerate(chosen):
            perf = simulate_performance(library, pid, s.id)
            if source == "dots":
                pose = perf.head_pose
                world = np.matmul(perf.skin, np.swapaxes(pose[:, :3, :3], 1, 2)) + \
                    pose[:, None, :3, 3]
                dots, _ = remove_head_motion(layout.positions(world, tris), nd,
                                             mouth_centre=mouth)
                d = warp.deformation(dots)
                if collect is not None and collect.ok:
                    collect.add(pid, neutral, perf.skin)
                    truths.append(perf.skin[:, collect.targets].astype(np.float32))
                if warp_errors is not None:
                    warp_errors.add(neutral + d, perf.skin, face, lips)
                    errs.append(len(warp_errors.face) - 1)
            else:
                d = perf.skin - neutral
            defs.append(d.astype(np.float32))
            labels.extend(perf.visemes)
            phones.extend(perf.phones)
            takes.append(np.full(perf.n_frames, k))
            take_ids.append(s.id)
            done += 1
            report(progress, done / steps, f"{pid}: {s.id}")
        out.append(PersonFrames(pid, neutral, np.concatenate(defs), labels,
                                np.concatenate(takes), take_ids, phones,
                                float(library_fps(library))))
        if collect is not None:
            pending.append((out[-1], key, truths, errs))
        elif cache:
            store[key] = out[-1]
    if collect is not None:
        _correct_collected(library, collect, pending, warp_options, warp_errors, face, lips,
                           store if cache else None)
    return out


def _correct_collected(library, trainer, pending, warp_options, warp_errors, face, lips,
                       store) -> None:
    """The inner-lip correction of frames warped while its statistics were gathered: keeps the
    corrections with the library, corrects each person's frames with its own (fitted on the
    other persons; in place) and their warp errors at the corrected vertices."""
    from app.model.viseme_space.lip_model import keep_lip_corrections

    corrections = trainer.corrections()
    keep_lip_corrections(library, trainer.layouts, corrections, warp_options=warp_options)
    tg = trainer.targets if trainer.ok else np.zeros(0, dtype=np.int64)
    in_face = np.flatnonzero(np.isin(face, tg))
    in_lips = np.flatnonzero(np.isin(lips, tg))
    at_face = np.searchsorted(tg, face[in_face])
    at_lips = np.searchsorted(tg, lips[in_lips])
    for pf, key, truths, errs in pending:
        corr = corrections.get(pf.person_id)
        if corr is not None:
            start = 0
            for k, truth in enumerate(truths):
                sl = slice(start, start + len(truth))
                start += len(truth)
                pf.deformations[sl] = corr.apply(pf.deformations[sl])
                if warp_errors is not None and errs:
                    e = np.linalg.norm(pf.neutral[tg] + pf.deformations[sl][:, tg] - truth,
                                       axis=-1).astype(np.float32)
                    warp_errors.face[errs[k]][:, in_face] = e[:, at_face]
                    warp_errors.lips[errs[k]][:, in_lips] = e[:, at_lips]
                    if warp_errors.mouth is not None and warp_errors.heights:
                        ul = list(warp_errors.mouth)
                        warp_errors.heights[errs[k]][:2] = \
                            (pf.neutral[ul, 1] + pf.deformations[sl][:, ul, 1]).T
        if store is not None:
            store[key] = pf


def library_lip_corrections(library, layouts: dict, *, warp_options: dict | None = None,
                            progress: ProgressFn | None = None) -> dict:
    """key -> :class:`LipCorrection` (or None) for each of ``layouts`` (key: the person the
    layout belongs to), fitted on the library's reference persons' train sentences (every
    reference person but the key's own). Kept with the library object: asking again for the
    same layouts costs nothing."""
    from app.model.studio.library import simulate_performance
    from app.model.viseme_space.lip_model import (
        LipTrainer,
        cached_lip_corrections,
        keep_lip_corrections,
    )

    have = cached_lip_corrections(library, layouts, warp_options=warp_options)
    if have is not None:
        return have
    trainer = LipTrainer(library.template, layouts, warp_options=warp_options)
    refs = [p.id for p in library.references]
    sentences = library.sentences_of("train")
    if trainer.ok and sentences:
        for i, pid in enumerate(refs):
            neutral = np.asarray(library.person(pid).shape, dtype=np.float64)
            for s in sentences:
                trainer.add(pid, neutral, simulate_performance(library, pid, s.id).skin)
            report(progress, (i + 1) / len(refs), f"inner-lip model: {pid}")
    out = trainer.corrections()
    keep_lip_corrections(library, layouts, out, warp_options=warp_options)
    return out
