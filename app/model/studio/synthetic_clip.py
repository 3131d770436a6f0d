"""A deterministic synthetic :class:`~app.model.animation.clip.AnimationClip` for exporter tests, demos and
export benchmarks: not speech, only smooth mouth motion with the right shapes and units.

Morph targets on the character: ``jaw_open`` (the skin moved by the jaw model for
:data:`JAW_REF` rad) and the lip action fields of :mod:`app.model.studio.actions` (press, protrude,
round, spread, tuck, upper raise). Weights are smooth sums of sinusoids (seeded), the jaw angle
follows the ``jaw_open`` weight, the tongue tip and back rise and fall. ``meta`` carries what the
animation engine provides: ``curves`` (T, 16) and ``curve_names``, ``visemes`` and ``words``
lists of (name, start_s, end_s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.model.animation.clip import AnimationClip
from app.model.studio.actions import lip_action_fields

JAW_REF = 0.25  # rad of jaw opening that the jaw_open target holds


def _smooth_curves(rng: np.random.Generator, times: np.ndarray, k: int, base_hz: float,
                   terms: int = 3) -> np.ndarray:
    """(T, k) smooth curves in [0, 1] from a few sinusoids with seeded frequencies/phases."""
    out = np.zeros((times.size, k))
    for j in range(k):
        for _ in range(terms):
            f = base_hz * rng.uniform(0.5, 2.0)
            out[:, j] += rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * f * times
                                                        + rng.uniform(0, 2 * np.pi))
    lo, hi = out.min(axis=0), out.max(axis=0)
    return (out - lo) / np.maximum(hi - lo, 1e-9)


def synthetic_clip(template, *, seconds: float = 2.0, fps: float = 25.0, seed: int = 0,
                   audio: str | Path | None = None, name: str = "synthetic") -> AnimationClip:
    """A clip of ``seconds`` (frames at ``i / fps``) on ``template`` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    n_frames = max(1, int(round(seconds * fps)))
    times = np.arange(n_frames) / float(fps)
    rest = np.asarray(template.vertices, dtype=np.float64)
    names = ["jaw_open"]
    deltas = [template.posed(JAW_REF)["skin"] - rest]
    try:
        fields = lip_action_fields(template)
    except ValueError:  # a template without lip regions: only the jaw
        fields = {}
    for k, f in fields.items():
        names.append(k)
        deltas.append(np.asarray(f, dtype=np.float64))
    weights = _smooth_curves(rng, times, len(names), base_hz=1.6)
    weights[:, 0] = np.clip(1.6 * weights[:, 0] - 0.35, 0.0, 1.2)   # closed now and then
    weights[:, 1:] *= 0.6
    jaw_angle = JAW_REF * weights[:, 0]
    tongue = np.clip(_smooth_curves(rng, times, 2, base_hz=2.2) * 1.3 - 0.3, 0.0, 1.0)
    curves = 2.0 * _smooth_curves(rng, times, 16, base_hz=1.2) - 1.0
    visemes, words = [], []
    labels = ("sil", "p_b_m", "a", "f_v", "o", "t_d_n", "i", "s_z")
    edge = 0.0
    i = 0
    duration = n_frames / float(fps)
    while edge < duration:
        length = float(rng.uniform(0.08, 0.22))
        visemes.append((labels[i % len(labels)], edge, min(duration, edge + length)))
        edge += length
        i += 1
    for j, w in enumerate(("hello", "synthetic", "world")):
        words.append((w, duration * j / 3.0, duration * (j + 1) / 3.0))
    return AnimationClip(
        character=template, times=times, fps=fps, target_names=tuple(names),
        target_deltas=np.stack(deltas).astype(np.float32), weights=weights,
        jaw_angle=jaw_angle, tongue=tongue, audio=Path(audio) if audio else None, name=name,
        meta={"curves": curves, "curve_names": [f"c{k + 1:02d}" for k in range(16)],
              "visemes": visemes, "words": words})
