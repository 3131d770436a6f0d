"""The Animation tool (SPEC step 8): visemes on a time line -> a baked performance on a character.

:func:`speech_curves` turns viseme instances and personalised viseme points into Viseme Space
coordinates per frame (the spline of :mod:`app.model.animation.trajectory`, or a baseline);
:func:`build_clip` decodes them on a character into an :class:`~app.model.animation.clip.AnimationClip`:

* the skin: ``neutral + mean + sum_j c_j(t) mode_j`` -- the 16 Viseme Space modes are morph
  targets whose weights are the coordinates, and the Viseme Space mean is one more target at
  weight 1;
* emotions: one morph target per expression (:mod:`app.model.animation.emotions`), weighted by its
  intensity curve, added on top of the speech;
* the lip seal: during p b m the lips close whatever the emotions and the spline did -- a morph
  target that closes the gap between the inner lip contours (upper lip 35 %, lower 65 %, as the
  simulator's closure), weighted per frame by the remaining gap at the lip midpoints (FP 2.2 /
  2.3) times the bilabial closure curve; the same target pushes lips that would cross back to
  contact (:func:`seal_weights`);
* the jaw angle that carries the lower teeth, gums and tongue, from the motion of the chin FP
  (2.10) of the final skin (the least-squares angle of :meth:`JawModel.angle_from_chin`,
  vectorised: a coarse table, then Newton steps on the roll-and-glide motion);
* the tongue: the tip rises over the transcription's tongue intervals (l n d t), the back over
  k g ng.

Units: mm, s, rad.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.errors import UserError
from app.model.animation.clip import AnimationClip
from app.model.animation.trajectory import fit_trajectory, keys_from_instances, linear_trajectory

MEAN_TARGET = "viseme_mean"
SEAL_TARGET = "lip_seal"
BILABIAL_VISEMES = ("bilabial_rounded", "bilabial_widened")
TONGUE_RAMP = 0.04     # s, rise and fall of the tongue tip around an l n d t interval
SEAL_RAMP = 0.03       # s, how far outside a p b m viseme the lip seal fades
VELARS = frozenset({"K", "G", "NG"})
UPPER_SHARE = 0.35     # share of the lip gap the upper lip travels (as the simulator)
ARTICULATION_RANGE = (0.5, 1.5)   # the articulation strength an animator may set (1: natural)
AXIS_MIN_MM = 1e-4     # mm per unit coordinate: less than this along an axis is no such axis


def check_articulation(value, what: str = "articulation strength") -> float:
    """``value`` as a float in :data:`ARTICULATION_RANGE`, else :class:`UserError`."""
    lo, hi = ARTICULATION_RANGE
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be a number from {lo} to {hi}, not {str(value)[:20]!r}") \
            from None
    if not (np.isfinite(v) and lo - 1e-9 <= v <= hi + 1e-9):
        raise UserError(f"{what} must be from {lo} to {hi} (1 = natural), not {v:g}")
    return v


def natural_gains() -> tuple[float, float, float]:
    """(lips, jaw, opening): the natural articulation gains that strength 1 stands for,
    measured on the train sentences of the reference library (``articulation_gain``,
    ``jaw_gain`` and ``opening_gain`` of ``resources/animation/defaults.json``, chosen by
    ``benchmarks/bench_animate.py --choose`` so that the synthesis moves over the same range
    of jaw drop, lip opening and protrusion as the speakers: a mean target per phoneme moves
    less than the tokens it averages, and the dot warp loses more of the inner lips' opening
    than of the rest). The jaw gain scales the part of the motion along the jaw axis, the
    opening gain the part along the lips' own opening axis, the lips' gain the rest
    (:func:`articulation_axes`). A missing gain is the lips' gain."""
    from app.model.animation.trajectory import animation_defaults

    d = animation_defaults()
    lips = float(d.get("articulation_gain", 1.0))
    return lips, float(d.get("jaw_gain", lips)), float(d.get("opening_gain", lips))


def chin_index(template) -> int:
    """Vertex index of the chin feature point (FP 2.10, else 2.1) of ``template``."""
    fps = template.feature_points
    return int(fps["2.10"] if "2.10" in fps else fps["2.1"])


def articulation_axes(space, template) -> np.ndarray:
    """(2, d) orthonormal Viseme Space directions: the jaw axis, along which the chin
    (FP 2.10) drops (``-components[:, chin, 1]``, normalised), and the lips' own opening axis,
    along which the inner lips (FP 2.2 above 2.3) part with the chin still (the gradient of
    the inner-lip gap, orthogonal to the jaw axis). A zero row where no direction moves them
    by more than :data:`AXIS_MIN_MM` per unit coordinate.

    The coordinates are whitened (unit variance, uncorrelated over the training frames), so
    the jaw axis is also the regression of the coordinates on the jaw drop: the part of a
    motion along it is what goes with the jaw (the chin, and the lower lip riding on it). The
    part orthogonal to both axes moves neither the chin nor the inner-lip gap: rounding,
    protrusion, spreading, the lips' shape."""
    comp = np.asarray(space.components, dtype=np.float64)
    fps = template.feature_points
    jaw = -comp[:, chin_index(template), 1]
    gap = comp[:, fps["2.2"], 1] - comp[:, fps["2.3"], 1] if "2.2" in fps and "2.3" in fps \
        else np.zeros(comp.shape[0])
    out = np.zeros((2, comp.shape[0]))
    for k, v in enumerate((jaw, gap)):
        v = v - out[:k].T @ (out[:k] @ v)
        n = float(np.linalg.norm(v))
        if n > AXIS_MIN_MM:
            out[k] = v / n
    return out


def rest_coordinates(space) -> np.ndarray:
    """(d,) the Viseme Space coordinates of the face at rest (no deformation): the least-squares
    solution of ``mean + components^T c = 0``."""
    if hasattr(space, "encode"):
        return np.asarray(space.encode(np.zeros(np.asarray(space.mean).shape)), dtype=np.float64)
    comp = np.asarray(space.components, dtype=np.float64)
    a = comp.reshape(comp.shape[0], -1).T
    return np.linalg.lstsq(a, -np.asarray(space.mean, dtype=np.float64).reshape(-1),
                           rcond=None)[0]


def apply_articulation(curves: np.ndarray, rest: np.ndarray, strength: float,
                       axes: np.ndarray | None = None,
                       axis_strengths: Sequence[float] | None = None) -> np.ndarray:
    """Curves (T, d) with every deformation scaled by ``strength`` about the rest face:
    ``rest + strength * (curves - rest)`` (decoding is linear, so the skin's motion away from
    the neutral face -- jaw drop, lip opening, rounding -- scales by exactly that factor).
    With orthonormal ``axes`` (k, d) (:func:`articulation_axes`) and ``axis_strengths`` (k,),
    the part of the motion along each axis scales by its own strength instead (the jaw drop by
    exactly the jaw axis's)."""
    c = np.asarray(curves, dtype=np.float64)
    if axes is None or axis_strengths is None:
        axes, axis_strengths = np.zeros((0, c.shape[-1])), ()
    u = np.asarray(axes, dtype=np.float64).reshape(-1, c.shape[-1])
    gains = np.asarray(axis_strengths, dtype=np.float64).reshape(-1)
    s = float(strength)
    if s == 1.0 and np.all(gains == 1.0):
        return c
    r = np.asarray(rest, dtype=np.float64)
    out = r + s * (c - r)
    if u.size:
        out = out + (((c - r) @ u.T) * (gains - s)) @ u
    return out


def articulate(curves: np.ndarray, space, template, strength: float = 1.0) -> np.ndarray:
    """Curves (T, d) at the natural amplitude (:func:`natural_gains`: the jaw gain along the
    jaw axis, the opening gain along the lips' opening axis, the lips' gain elsewhere;
    :func:`articulation_axes` of ``template``) times the animator's ``strength`` (the
    character's times the performance's; 1 = natural), about the rest face."""
    lips, jaw, opening = (float(strength) * g for g in natural_gains())
    if lips == 1.0 and jaw == 1.0 and opening == 1.0:
        return np.asarray(curves, dtype=np.float64)
    return apply_articulation(curves, rest_coordinates(space), lips,
                              articulation_axes(space, template), (jaw, opening))


def speech_curves(instances: Sequence, visemes: Mapping[str, object], times: np.ndarray, *,
                  method: str = "spline", variant: str | None = None, lam: float | None = None,
                  hold: float | None = None, ridge: float | None = None,
                  offsets: Mapping[int, np.ndarray] | None = None,
                  weights: Mapping[int, float] | None = None) -> np.ndarray:
    """(T, d) Viseme Space coordinates at ``times`` (T,) s for viseme ``instances``.

    ``method``: "spline" (the smoothing spline with attraction; ``variant`` "full", "radius" or
    "equal", ``lam`` its smoothing weight; ``None``: the evaluated defaults) or "linear"
    (straight lines between the viseme points, a baseline). ``hold``: see
    :func:`app.model.animation.trajectory.keys_from_instances`; ``offsets`` the animator's per-instance
    point offsets, ``weights`` their attraction factors.
    """
    from app.model.animation.trajectory import animation_defaults

    keys = keys_from_instances(instances, visemes, hold=hold, offsets=offsets, weights=weights)
    if method == "linear":
        return linear_trajectory(keys)(times)
    if method != "spline":
        raise ValueError(f"unknown method {method!r}")
    variant = variant or animation_defaults()["variant"]
    return fit_trajectory(keys, variant=variant, lam=lam, ridge=ridge)(times)


def _window(times: np.ndarray, intervals: Sequence[tuple[float, float]], ramp: float) -> np.ndarray:
    """(T,) 1 inside the intervals, smoothstep ramps of ``ramp`` s outside them, max-combined
    (``times`` sorted)."""
    t = np.asarray(times, dtype=np.float64)
    out = np.zeros(t.size)
    for s, e in intervals:
        lo, hi = np.searchsorted(t, [s - ramp, e + ramp], side="left")
        hi = min(int(hi) + 1, t.size)
        seg = t[lo:hi]
        if ramp > 0:
            x = np.minimum((seg - (s - ramp)) / ramp, ((e + ramp) - seg) / ramp)
        else:
            x = np.where((seg >= s) & (seg <= e), 1.0, 0.0)
        x = np.clip(x, 0.0, 1.0)
        out[lo:hi] = np.maximum(out[lo:hi], x * x * (3.0 - 2.0 * x))
    return out


def seal_weights(gap: np.ndarray, closure: np.ndarray) -> np.ndarray:
    """(T,) weights of the lip seal target (1 closes the lips by 1 mm at their midpoints) from
    the remaining inner-lip ``gap`` (T,) mm and the bilabial ``closure`` curve (T,): during
    p b m the gap is closed; wherever the lips would cross (a negative gap: the dot warp and
    the decoded modes do not know that the lips are solid) they are pushed back to contact."""
    g = np.asarray(gap, dtype=np.float64).reshape(-1)
    return np.asarray(closure, dtype=np.float64).reshape(-1) * np.clip(g, 0.0, None) + \
        np.clip(g, None, 0.0)


def tongue_curves(transcription, times: np.ndarray) -> np.ndarray:
    """(T, 2) tongue tip and back raise in [0, 1]: the tip over the transcription's tongue track
    (l n d t), the back over the velars k g ng of its phoneme track."""
    tip = _window(times, transcription.tongue, TONGUE_RAMP)
    velar = [(p.start, p.end) for p in transcription.phonemes.phones if p.label in VELARS]
    back = _window(times, velar, TONGUE_RAMP)
    return np.stack([tip, back], axis=1)


def bilabial_closure(instances: Sequence, times: np.ndarray) -> np.ndarray:
    """(T,) 1 while a p b m viseme holds, fading over ``SEAL_RAMP`` s outside it."""
    spans = [(v.start, v.end) for v in instances if v.viseme in BILABIAL_VISEMES]
    return _window(times, spans, SEAL_RAMP)


# ------------------------------------------------------------------------------------ geometry
@lru_cache(maxsize=8)
def lip_seal_field(template) -> np.ndarray | None:
    """(n, 3) mm: the skin motion that closes the lips by 1 mm at their midpoints (FP 2.2 / 2.3),
    the upper lip travelling ``UPPER_SHARE`` of it; smooth fall-off away from the inner lip
    contours (the simulator's closure weights) and towards the mouth corners. None when the
    template has no inner lip contours or lip FPs. Cached per template object (templates are
    not changed in place); the array is read-only."""
    from app.model.studio.actions import MouthFrame, _closure_weights

    fps = template.feature_points
    if "2.2" not in fps or "2.3" not in fps:
        return None
    try:
        mouth = MouthFrame.of(template)
    except ValueError:
        return None
    w_u, w_l = _closure_weights(template, mouth)
    v = np.asarray(template.vertices, dtype=np.float64)
    dx = (v[:, 0] - mouth.centre[0]) / max(mouth.half_width, 1e-6)
    profile = np.sqrt(np.clip(1.0 - dx * dx, 0.0, 1.0))         # 1 at the middle, 0 at corners
    field = np.zeros_like(v)
    field[:, 1] = (-UPPER_SHARE * w_u + (1.0 - UPPER_SHARE) * w_l) * profile
    per_mm = field[fps["2.2"], 1] - field[fps["2.3"], 1]          # change of the gap, -1 mm
    if per_mm > -1e-6:
        return None
    field = field / -per_mm
    field.flags.writeable = False
    return field


def jaw_angles(template, chin: np.ndarray) -> np.ndarray:
    """(T,) rad: the jaw opening that best explains the chin FP (2.10, else 2.1) track ``chin``
    (T, 3) mm: least squares over the angle, as :meth:`JawModel.angle_from_chin`, in
    [-0.5, 1.2] rad; vectorised: the nearest of a 0.02 rad table, then Newton steps on the
    roll-and-glide motion of the chin."""
    jaw = template.jaw
    name = "2.10" if "2.10" in template.feature_points else "2.1"
    rest = np.asarray(template.vertices[template.feature_points[name]], dtype=np.float64)
    c = np.asarray(chin, dtype=np.float64).reshape(-1, 3)
    k = np.asarray(jaw.axis, dtype=np.float64)
    centre = np.asarray(jaw.centre, dtype=np.float64)
    glide = np.array([0.0, 0.0, float(jaw.glide_per_rad)])
    r0 = rest - centre
    kxr = np.cross(k, r0)
    kkr = k * (k @ r0)

    def pos(a):                       # Rodrigues: R(a) r0 = r0 cos + (k x r0) sin + k(k.r0)(1-cos)
        ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
        rot = r0 * ca + kxr * sa + kkr * (1 - ca)
        return centre + rot + a[:, None] * glide, rot

    lo, hi = -0.5, 1.2
    grid = np.linspace(lo, hi, 86)
    table, _ = pos(grid)
    d2 = ((c[:, None, :] - table[None]) ** 2).sum(-1)              # (T, 86)
    a = grid[np.argmin(d2, axis=1)]
    for _ in range(4):
        p, rot = pos(a)
        dp = np.cross(k, rot) + glide                                # d p / d a
        ddp = np.cross(k, np.cross(k, rot))
        e = p - c
        g = (e * dp).sum(1)
        h = (dp * dp).sum(1) + (e * ddp).sum(1)
        a = np.clip(a - g / np.where(h > 1e-9, h, 1e-9), lo, hi)
    return a


def decode(space, curves: np.ndarray) -> np.ndarray:
    """(T, n, 3) mm deformation of Viseme Space coordinates ``curves`` (T, d):
    ``mean + curves @ components``."""
    comp = np.asarray(space.components, dtype=np.float32)
    d = comp.shape[0]
    c = np.asarray(curves, dtype=np.float32).reshape(-1, d)
    return np.asarray(space.mean, dtype=np.float32)[None] + (c @ comp.reshape(d, -1)).reshape(
        c.shape[0], *comp.shape[1:])


def build_clip(character, space, curves: np.ndarray, times: np.ndarray, fps: float, *,
               tongue: np.ndarray | None = None, closure: np.ndarray | None = None,
               emotions: Sequence = (), emotion_fields: Mapping[str, np.ndarray] | None = None,
               audio: Path | None = None, name: str = "performance",
               meta: dict | None = None) -> AnimationClip:
    """Bake a performance on ``character`` (a Template whose ``vertices`` are the neutral face).

    ``space``: a Viseme Space (``components`` (d, n, 3), ``mean`` (n, 3), ``names``);
    ``curves`` (T, d) its coordinates at ``times`` (T,) s; ``tongue`` (T, 2) (default zeros);
    ``closure`` (T,) the bilabial closure curve that drives the lip seal (None: no seal);
    ``emotions``: :class:`~app.model.animation.emotions.EmotionTrack` s, with their fields in
    ``emotion_fields`` (name -> (n, 3) mm; default: computed on the character).
    """
    times = np.asarray(times, dtype=np.float64)
    curves = np.asarray(curves, dtype=np.float64)
    comp = np.asarray(space.components, dtype=np.float32)
    d, n = comp.shape[0], character.n_vertices
    if comp.shape[1] != n:
        raise UserError(f"the character {character.name!r} has {n} skin vertices but Viseme Space "
                        f"was learned on {comp.shape[1]}: they are not on the same template")
    if curves.shape != (times.size, d):
        raise ValueError(f"curves must have shape {(times.size, d)}, got {curves.shape}")
    names = [str(x) for x in getattr(space, "names", [f"mode_{j + 1:02d}" for j in range(d)])]
    targets = [comp, np.asarray(space.mean, dtype=np.float32)[None]]
    weights = [curves, np.ones((times.size, 1))]
    names.append(MEAN_TARGET)
    emotions = list(emotions)
    if emotions:
        from app.model.animation.emotions import expression_fields

        wanted = sorted({e.name for e in emotions})
        fields = dict(emotion_fields or {})
        missing = [w for w in wanted if w not in fields]
        if missing:
            fields.update(expression_fields(character, missing))
        for nm in wanted:
            targets.append(np.asarray(fields[nm], dtype=np.float32)[None])
            weights.append(np.sum([e(times) for e in emotions if e.name == nm], axis=0)[:, None])
            names.append(nm)
    deltas = np.concatenate(targets, axis=0)
    w = np.concatenate(weights, axis=1)
    fps_idx = character.feature_points
    seal = lip_seal_field(character) if closure is not None else None
    if seal is not None:
        iu, il = fps_idx["2.2"], fps_idx["2.3"]
        gap = (character.vertices[iu, 1] - character.vertices[il, 1]
               + w @ (deltas[:, iu, 1] - deltas[:, il, 1]).astype(np.float64))
        sw = seal_weights(gap, closure)
        deltas = np.concatenate([deltas, seal.astype(np.float32)[None]], axis=0)
        w = np.concatenate([w, sw[:, None]], axis=1)
        names.append(SEAL_TARGET)
    chin_name = "2.10" if "2.10" in fps_idx else "2.1"
    ci = fps_idx[chin_name]
    chin = character.vertices[ci][None] + w @ deltas[:, ci].astype(np.float64)
    jaw = jaw_angles(character, chin)
    meta = dict(meta or {})
    meta.setdefault("curves", curves)
    meta.setdefault("curve_names", names[:d])
    meta["emotions"] = [e.to_json() for e in emotions]
    return AnimationClip(character=character, times=times, fps=fps, target_names=tuple(names),
                         target_deltas=deltas, weights=w, jaw_angle=jaw,
                         tongue=np.zeros((times.size, 2)) if tongue is None else tongue,
                         audio=audio, name=name, meta=meta)


def animate_performance(doc, character, space, visemes: Mapping[str, object], *,
                        seal: bool = True, emotion_fields: Mapping[str, np.ndarray] | None = None,
                        audio: Path | None = None, articulation: float = 1.0) -> AnimationClip:
    """Bake a :class:`~app.model.animation.performance.PerformanceDoc` on ``character`` (a
    Template) with the personalised ``visemes``: the animator's edits applied, the curves
    regenerated (and kept in ``doc.curves``), emotions and lip seal added. ``articulation``: the
    character's articulation strength, multiplied with the performance's own
    (``doc.articulation``; 1 = the natural amplitude). The one path the GUI and the CLI
    take."""
    from app.model.animation.trajectory import animation_defaults, frame_times

    tr = doc.transcription
    instances = doc.instances()
    times = frame_times(doc.start, doc.end, doc.fps)
    curves = speech_curves(instances, visemes, times, variant=doc.variant, lam=doc.lam,
                           hold=doc.hold, offsets=doc.offsets(), weights=doc.weights())
    strength = float(articulation) * float(getattr(doc, "articulation", 1.0))
    curves = articulate(curves, space, character, strength)
    doc.curves = curves
    meta = {"visemes": [(v.viseme, v.start, v.end) for v in instances],
            "words": [(w.text, w.start, w.end) for w in tr.phonemes.words],
            "variant": doc.variant or animation_defaults()["variant"], "performance": doc.name,
            "articulation": strength}
    return build_clip(character, space, curves, times, doc.fps, tongue=tongue_curves(tr, times),
                      closure=bilabial_closure(instances, times) if seal else None,
                      emotions=doc.emotions, emotion_fields=emotion_fields,
                      audio=audio if audio is not None else (Path(doc.audio) if doc.audio
                                                              else None),
                      name=doc.name, meta=meta)
