"""Trajectory synthesis (SPEC step 8): a cubic spline through Viseme Space pulled by the visemes.

Each viseme instance ``k`` of a transcription becomes a *key*: a time ``t_k`` (s), a point
``v_k`` (16,) in Viseme Space and its covariance ``S_k`` (16, 16) (the spread of that viseme's
frames). The trajectory ``c(t)`` (16 coordinates) is the penalised (smoothing) cubic spline

    minimise  sum_k (c(t_k) - v_k)^T W_k (c(t_k) - v_k)  +  lam * sum_j integral c_j''(t)^2 dt

so the spline is attracted by the keys rather than forced through them. Three weightings:

``"full"``    ``W_k = S_k^-1``: the pull along each direction is inversely proportional to the
              (squared) extent of the viseme's uncertainty ellipsoid in that direction;
``"radius"``  the paper's literal reading: one scalar ``W_k = 1 / r_k`` per instance, with
              ``r_k = (d_k^T S_k^-1 d_k)^(-1/2)`` the ellipsoid's radius along ``d_k``, the unit
              direction from the previous key's point (from the next one for the first key);
``"equal"``   ``W_k = I`` (no attraction model; a baseline).

The minimiser is a natural cubic spline with knots at the key times (Green & Silverman 1994,
section 2.3). It is solved with Reinsch's algorithm, generalised to a 16-vector spline with
matrix weights: with ``Q`` (n, n-2) and ``R`` (n-2, n-2) the banded matrices of the natural
spline, the second derivatives at the inner knots solve
``(R (x) I + lam Q^T W^-1 Q) gamma = Q^T y``, a block-pentadiagonal (bandwidth 47) symmetric
positive-definite system, and the knot values are ``g = y - lam W^-1 Q gamma``. ``W^-1`` is
the covariance itself, so no matrix is ever inverted for the full variant. Scalar weights
decouple the 16 coordinates (one pentadiagonal system with 16 right-hand sides).

Deterministic (no random numbers); the cost is linear in the number of keys. Outside
``[t_1, t_n]`` the trajectory holds its end values. Units: seconds; coordinates are Viseme Space
coordinates (unitless).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.linalg import solveh_banded
from threadpoolctl import threadpool_limits

from app.errors import UserError

VARIANTS = ("full", "radius", "equal")
DEFAULTS_PATH = Path(__file__).resolve().parents[3] / "resources" / "animation" / "defaults.json"
_MERGE_EPS = 1e-4        # keys closer than this (s) are merged into one
_RIDGE = 1e-3            # least covariance regularisation: S + ridge * (trace(S) / d) * I


@lru_cache(maxsize=1)
def animation_defaults() -> dict:
    """The defaults chosen by the evaluation (``resources/animation/defaults.json``):
    ``variant``, ``lam`` per variant, ``min_pause``, ``hold``; see ``benchmarks/bench_animate.py``."""
    data = json.loads(DEFAULTS_PATH.read_text(encoding="utf-8"))
    return data


def default_lambda(variant: str) -> float:
    return float(animation_defaults()["lam"][variant])


@dataclass(frozen=True)
class Key:
    """One attraction point: ``time`` s, ``point`` (d,), ``cov`` (d, d) symmetric positive
    semi-definite, ``viseme`` its name (for display and for the lip seal)."""

    time: float
    point: np.ndarray
    cov: np.ndarray
    viseme: str = ""


@dataclass(eq=False)
class Trajectory:
    """A natural cubic spline: ``knots`` (n,) s increasing, ``values`` (n, d), ``second`` (n, d)
    second derivatives at the knots (zero at both ends). Call it with times (T,) -> (T, d)."""

    knots: np.ndarray
    values: np.ndarray
    second: np.ndarray

    @property
    def dim(self) -> int:
        return int(self.values.shape[1])

    @property
    def start(self) -> float:
        return float(self.knots[0])

    @property
    def end(self) -> float:
        return float(self.knots[-1])

    def __call__(self, times: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(times, dtype=np.float64).reshape(-1), self.knots[0], self.knots[-1])
        n = self.knots.size
        if n == 1:
            return np.repeat(self.values, t.size, axis=0)
        i = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, n - 2)
        t0, t1 = self.knots[i], self.knots[i + 1]
        h = t1 - t0
        a = ((t - t0) / h)[:, None]                 # 0 .. 1 along the interval
        b = 1.0 - a
        g0, g1 = self.values[i], self.values[i + 1]
        c0, c1 = self.second[i], self.second[i + 1]
        hh = (h * h)[:, None] / 6.0
        return b * g0 + a * g1 - hh * a * b * ((1.0 + a) * c1 + (1.0 + b) * c0)


@dataclass(eq=False)
class LinearTrajectory:
    """Straight point-to-point interpolation between the key points (baseline; holds outside)."""

    knots: np.ndarray
    values: np.ndarray

    def __call__(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        return np.stack([np.interp(t, self.knots, self.values[:, j])
                         for j in range(self.values.shape[1])], axis=1)


def _regularised(cov: np.ndarray, ridge: float = _RIDGE) -> np.ndarray:
    """(..., d, d) symmetric part of ``cov`` plus ``ridge`` times its mean variance on the
    diagonal (an ellipsoid estimated from few frames is flat in the directions its frames did
    not explore; the ridge rounds it off so that W = S^-1 does not pin the curve there)."""
    c = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    d = c.shape[-1]
    scale = np.maximum(np.trace(c, axis1=-2, axis2=-1) / d, 1e-12)
    return c + (max(float(ridge), _RIDGE) * scale)[..., None, None] * np.eye(d)


def _check_keys(keys: Sequence[Key], ridge: float = _RIDGE
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not keys:
        raise UserError("no viseme instances to animate (the phoneme track is empty)")
    t = np.array([float(k.time) for k in keys])
    y = np.stack([np.asarray(k.point, dtype=np.float64).reshape(-1) for k in keys])
    d = y.shape[1]
    s = np.stack([np.asarray(k.cov, dtype=np.float64).reshape(d, d) for k in keys])
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y)) and np.all(np.isfinite(s))):
        raise UserError("viseme key times, points or covariances contain NaN or infinite values")
    if np.any(np.diff(t) < -1e-12):
        raise UserError("viseme instances are not in time order")
    return t, y, _regularised(s, ridge)


def _inverse_weights(variant: str, y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(n, d, d) ``W_k^-1`` for the variant (see the module docstring)."""
    n, d = y.shape
    if variant == "full":
        return s
    if variant == "equal":
        return np.broadcast_to(np.eye(d), (n, d, d)).copy()
    if variant != "radius":
        raise ValueError(f"unknown variant {variant!r}; choose from {VARIANTS}")
    step = np.zeros((n, d))
    if n > 1:
        step[1:] = y[1:] - y[:-1]
        step[0] = step[1]
        # the same point as before (a repeated viseme): the direction towards the next one
        same = np.linalg.norm(step, axis=1) < 1e-9
        nxt = np.zeros((n, d))
        nxt[:-1] = y[1:] - y[:-1]
        step[same] = nxt[same]
    norm = np.linalg.norm(step, axis=1)
    u = step / np.maximum(norm, 1e-300)[:, None]
    quad = np.einsum("ki,ki->k", u, np.linalg.solve(s, u[..., None])[..., 0])
    r = 1.0 / np.sqrt(np.maximum(quad, 1e-300))
    # no direction at all (one key, or a run of equal points): the geometric-mean radius
    flat = norm < 1e-9
    if flat.any():
        r[flat] = np.exp(0.5 * np.linalg.slogdet(s[flat])[1] / d)
    # W = (1 / r) I  ->  W^-1 = r I
    return r[:, None, None] * np.eye(d)[None]


def _merge(t: np.ndarray, y: np.ndarray, wi: np.ndarray):
    """Merge keys closer than ``_MERGE_EPS``: weights add, the point is the weighted mean."""
    groups = np.concatenate([[0], np.cumsum(np.diff(t) > _MERGE_EPS)])
    if groups[-1] == len(t) - 1:
        return t, y, wi
    tt, yy, ww = [], [], []
    for g in range(groups[-1] + 1):
        m = groups == g
        if m.sum() == 1:
            k = int(np.flatnonzero(m)[0])
            tt.append(t[k]), yy.append(y[k]), ww.append(wi[k])
            continue
        w = [np.linalg.inv(c) for c in wi[m]]
        wsum = np.sum(w, axis=0)
        cov = np.linalg.inv(wsum)
        tt.append(float(t[m].mean()))
        yy.append(cov @ np.sum([wk @ yk for wk, yk in zip(w, y[m])], axis=0))
        ww.append(0.5 * (cov + cov.T))
    return np.array(tt), np.stack(yy), np.stack(ww)


def _block_banded_solve(diag: np.ndarray, off1: np.ndarray, off2: np.ndarray,
                        rhs: np.ndarray) -> np.ndarray:
    """Solve a symmetric positive-definite block-pentadiagonal system.

    ``diag`` (m, d, d), ``off1`` (m-1, d, d) the blocks (j, j+1), ``off2`` (m-2, d, d) the
    blocks (j, j+2); ``rhs`` (m, d). Returns (m, d)."""
    m, d = rhs.shape
    u = 3 * d - 1
    ab = np.zeros((u + 1, m * d))
    blocks = ((0, diag), (1, off1), (2, off2))
    p, q = np.meshgrid(np.arange(d), np.arange(d), indexing="ij")
    for off, b in blocks:
        if len(b) == 0:
            continue
        j = np.arange(len(b))[:, None, None]
        rows = j * d + p[None]
        cols = (j + off) * d + q[None]
        keep = np.broadcast_to(rows <= cols, b.shape)
        ab[(u + rows - cols)[keep], np.broadcast_to(cols, b.shape)[keep]] = b[keep]
    # trim the zero bands that a small d leaves above the last used diagonal
    used = np.flatnonzero(np.any(ab != 0.0, axis=1))
    first = int(used[0]) if used.size else u
    # one BLAS thread: the banded Cholesky is memory-bound and threads only contend
    with threadpool_limits(1, user_api="blas"):
        x = solveh_banded(ab[first:], rhs.reshape(-1), lower=False, check_finite=False)
    return x.reshape(m, d)


def fit_trajectory(keys: Sequence[Key], *, variant: str = "full",
                   lam: float | None = None, ridge: float | None = None) -> Trajectory:
    """The smoothing spline of the keys (see the module docstring).

    ``variant``: "full", "radius" or "equal"; ``lam`` >= 0 the smoothing weight (s^3 per unit
    of the data term, whose scale depends on the variant, so each variant has its own default);
    ``None``: the evaluated default of the variant. ``lam = 0`` interpolates the key points.
    ``ridge``: covariance regularisation, a share of each ellipsoid's mean variance added in every
    direction (``None``: the evaluated default; at least 1e-3).
    """
    if variant not in VARIANTS:
        raise UserError(f"unknown trajectory variant {variant!r}; choose from {', '.join(VARIANTS)}")
    lam = default_lambda(variant) if lam is None else float(lam)
    if not (np.isfinite(lam) and lam >= 0):
        raise UserError(f"smoothing weight lambda must be >= 0, not {lam}")
    if ridge is None:
        ridge = float(animation_defaults().get("ridge", _RIDGE))
    t, y, s = _check_keys(keys, ridge)
    wi = _inverse_weights(variant, y, s)
    t, y, wi = _merge(t, y, wi)
    n, d = y.shape
    if n <= 2:       # a line (or a point) has no curvature: the spline interpolates
        return Trajectory(t, y.copy(), np.zeros_like(y))
    h = np.diff(t)                                   # (n-1,)
    a, c = 1.0 / h[:-1], 1.0 / h[1:]                 # column j of Q: rows j, j+1, j+2
    b = -a - c
    eye = np.eye(d)
    scalar = bool(np.all(np.abs(wi - wi[:, :1, :1] * eye[None]) <= 1e-12 * np.abs(wi).max()))
    qty = a[:, None] * y[:-2] + b[:, None] * y[1:-1] + c[:, None] * y[2:]       # (n-2, d)
    if scalar:
        w = wi[:, 0, 0]
        m = n - 2
        ab = np.zeros((3, m))
        ab[2] = (h[:-1] + h[1:]) / 3.0 + lam * (a * a * w[:-2] + b * b * w[1:-1] + c * c * w[2:])
        ab[1, 1:] = h[1:-1] / 6.0 + lam * (b[:-1] * a[1:] * w[1:-2] + c[:-1] * b[1:] * w[2:-1])
        ab[0, 2:] = lam * c[:-2] * a[2:] * w[2:-2]
        gamma = solveh_banded(ab, qty, lower=False, check_finite=False)
    else:
        diag = ((a * a)[:, None, None] * wi[:-2] + (b * b)[:, None, None] * wi[1:-1]
                + (c * c)[:, None, None] * wi[2:]) * lam
        diag += ((h[:-1] + h[1:]) / 3.0)[:, None, None] * eye[None]
        off1 = ((b[:-1] * a[1:])[:, None, None] * wi[1:-2]
                + (c[:-1] * b[1:])[:, None, None] * wi[2:-1]) * lam
        off1 += (h[1:-1] / 6.0)[:, None, None] * eye[None]
        off2 = (c[:-2] * a[2:])[:, None, None] * wi[2:-2] * lam
        gamma = _block_banded_solve(diag, off1, off2, qty)
    # (Q gamma)_i over the n knots
    qg = np.zeros((n, d))
    qg[:-2] += a[:, None] * gamma
    qg[1:-1] += b[:, None] * gamma
    qg[2:] += c[:, None] * gamma
    values = y - lam * np.einsum("kij,kj->ki", wi, qg)
    second = np.zeros((n, d))
    second[1:-1] = gamma
    return Trajectory(t, values, second)


def linear_trajectory(keys: Sequence[Key]) -> LinearTrajectory:
    """Straight lines between the key points at the key times (baseline (b) of the evaluation)."""
    t, y, s = _check_keys(keys)
    t, y, _ = _merge(t, y, s)
    return LinearTrajectory(t, y)


# ----------------------------------------------------------------------------------- from visemes
def keys_from_instances(instances: Sequence, visemes: Mapping[str, object], *,
                        hold: float | None = None,
                        offsets: Mapping[int, np.ndarray] | None = None,
                        weights: Mapping[int, float] | None = None) -> list[Key]:
    """Keys of viseme instances (``.viseme``, ``.start``, ``.end``; e.g. a transcription's
    ``visemes``) on the personalised viseme points ``visemes[name]`` (``.mean`` (d,), ``.cov``
    (d, d)).

    One key at the centre of each instance; an instance longer than ``2 * hold`` seconds (a
    pause, a long vowel) gets two keys instead, ``hold`` inside each end, so the face rests there
    (``None``: the evaluated default; 0 disables). A viseme missing from ``visemes`` is an error
    naming it. ``offsets``: instance index -> (d,) added to that instance's point (the
    animator's edits); ``weights``: instance index -> factor > 0 on its attraction (its
    covariance is divided by it, so 2 pulls twice as hard with the "full" variant).
    """
    hold = float(animation_defaults().get("hold", 0.0)) if hold is None else float(hold)
    keys: list[Key] = []
    for k, inst in enumerate(instances):
        v = visemes.get(inst.viseme)
        if v is None:
            raise UserError(f"viseme instance {k + 1} ({inst.viseme} at {inst.start:.3f} s) has "
                            "no data in Viseme Space")
        if not inst.end > inst.start:
            raise UserError(f"viseme instance {k + 1} ({inst.viseme}) has a non-positive length "
                            f"({inst.start:.3f}-{inst.end:.3f} s)")
        if k and inst.start < instances[k - 1].end - 1e-6:
            raise UserError(f"viseme instances {k} and {k + 1} overlap "
                            f"({instances[k - 1].end:.3f} s > {inst.start:.3f} s)")
        mean = np.asarray(v.mean, dtype=np.float64)
        if offsets and k in offsets:
            mean = mean + np.asarray(offsets[k], dtype=np.float64).reshape(mean.shape)
        cov = np.asarray(v.cov, dtype=np.float64)
        if weights and k in weights:
            if not float(weights[k]) > 0:
                raise UserError(f"viseme instance {k + 1}: attraction weight {weights[k]} must "
                                "be positive")
            cov = cov / float(weights[k])
        if hold > 0 and inst.end - inst.start > 2 * hold + 2 * _MERGE_EPS:
            keys.append(Key(inst.start + hold, mean, cov, inst.viseme))
            keys.append(Key(inst.end - hold, mean, cov, inst.viseme))
        else:
            keys.append(Key(0.5 * (inst.start + inst.end), mean, cov, inst.viseme))
    return keys


def frame_times(start: float, end: float, fps: float) -> np.ndarray:
    """(T,) s frame times ``start + i / fps`` covering ``[start, end]`` (the last frame at or
    before ``end``). ``fps`` from 1 to 240."""
    if not (np.isfinite(fps) and 1.0 <= fps <= 240.0):
        raise UserError(f"frame rate must be between 1 and 240 frames/s, not {fps}")
    n = int(np.floor((end - start) * fps + 1e-9)) + 1
    return start + np.arange(max(n, 1)) / float(fps)
