"""The smoothing spline of SPEC step 8 against brute force, scipy, and its defining properties."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from app.errors import UserError
from app.model.animation.trajectory import (
    Key,
    _regularised,
    fit_trajectory,
    frame_times,
    keys_from_instances,
    linear_trajectory,
)


def _random_keys(n=14, d=4, seed=0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2, n))
    y = rng.normal(size=(n, d))
    a = rng.normal(size=(n, d, d))
    s = np.einsum("kij,klj->kil", a, a) + 0.05 * np.eye(d)
    return [Key(t[k], y[k], s[k]) for k in range(n)], t, y, s


def _dense_solution(t, y, w_blocks, lam):
    """argmin sum (g-y)^T W (g-y) + lam g^T K g over the knot values (dense linear algebra)."""
    n, d = y.shape
    h = np.diff(t)
    q = np.zeros((n, n - 2))
    r = np.zeros((n - 2, n - 2))
    for j in range(n - 2):
        q[j, j], q[j + 1, j], q[j + 2, j] = 1 / h[j], -1 / h[j] - 1 / h[j + 1], 1 / h[j + 1]
        r[j, j] = (h[j] + h[j + 1]) / 3
        if j + 1 < n - 2:
            r[j, j + 1] = r[j + 1, j] = h[j + 1] / 6
    k = q @ np.linalg.solve(r, q.T)
    w = np.zeros((n * d, n * d))
    for i in range(n):
        w[i * d:(i + 1) * d, i * d:(i + 1) * d] = w_blocks[i]
    g = np.linalg.solve(w + lam * np.kron(k, np.eye(d)), w @ y.reshape(-1))
    return g.reshape(n, d)


def test_full_variant_matches_dense_least_squares():
    keys, t, y, s = _random_keys()
    lam = 3e-3
    tr = fit_trajectory(keys, variant="full", lam=lam)
    g = _dense_solution(t, y, [np.linalg.inv(_regularised(c)) for c in s], lam)
    assert np.abs(tr.values - g).max() < 1e-9
    assert np.allclose(tr(t), tr.values)


def test_radius_variant_uses_the_ellipsoid_radius_towards_the_previous_point():
    keys, t, y, s = _random_keys(seed=1)
    lam = 1e-2
    tr = fit_trajectory(keys, variant="radius", lam=lam)
    w = []
    for k in range(len(keys)):
        d = y[k] - y[k - 1] if k else y[1] - y[0]
        d = d / np.linalg.norm(d)
        r = 1 / np.sqrt(d @ np.linalg.solve(_regularised(s[k]), d))
        w.append(np.eye(y.shape[1]) / r)
    assert np.abs(tr.values - _dense_solution(t, y, w, lam)).max() < 1e-9


def test_equal_weights_is_scipys_smoothing_spline():
    keys, t, y, _ = _random_keys(seed=2)
    lam = 2e-3
    tr = fit_trajectory(keys, variant="equal", lam=lam)
    tt = np.linspace(t[0], t[-1], 200)
    for j in range(y.shape[1]):
        ref = make_smoothing_spline(t, y[:, j], lam=lam)
        assert np.abs(ref(tt) - tr(tt)[:, j]).max() < 1e-8


def test_tight_ellipsoid_pulls_harder_along_its_short_axis():
    # three keys; the middle one is tight along coordinate 0 and loose along coordinate 1
    t = np.array([0.0, 0.1, 0.2])
    y = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    cov = np.diag([1e-3, 1.0])
    keys = [Key(t[0], y[0], np.eye(2)), Key(t[1], y[1], cov), Key(t[2], y[2], np.eye(2))]
    c = fit_trajectory(keys, variant="full", lam=1e-3)(np.array([0.1]))[0]
    assert abs(c[0] - 1.0) < 0.05 < abs(c[1] - 1.0)
    # no attraction model: both coordinates miss alike
    e = fit_trajectory(keys, variant="equal", lam=1e-3)(np.array([0.1]))[0]
    assert abs(e[0] - e[1]) < 1e-12


def test_lambda_limits_and_determinism():
    keys, t, y, _ = _random_keys(seed=3)
    exact = fit_trajectory(keys, variant="full", lam=0.0)
    assert np.abs(exact.values - y).max() < 1e-9            # lambda 0 interpolates
    stiff = fit_trajectory(keys, variant="equal", lam=1e6)
    line = np.polyfit(t, y, 1)                                # huge lambda: least-squares line
    assert np.abs(stiff(t) - (np.outer(t, line[0]) + line[1])).max() < 1e-3
    a = fit_trajectory(keys, variant="full", lam=1e-3)(np.linspace(0, 2, 50))
    b = fit_trajectory(keys, variant="full", lam=1e-3)(np.linspace(0, 2, 50))
    assert np.array_equal(a, b)


def test_spline_is_c2_and_holds_outside():
    keys, t, *_ = _random_keys(seed=4)
    tr = fit_trajectory(keys, variant="full", lam=1e-3)
    eps = 1e-6
    for knot in t[1:-1]:                                      # continuous first derivative
        left = (tr(np.array([knot])) - tr(np.array([knot - eps]))) / eps
        right = (tr(np.array([knot + eps])) - tr(np.array([knot]))) / eps
        assert np.abs(left - right).max() < 1e-3
    assert np.allclose(tr(np.array([t[0] - 1.0])), tr(np.array([t[0]])))
    assert np.allclose(tr(np.array([t[-1] + 1.0])), tr(np.array([t[-1]])))


def test_coincident_keys_merge_and_linear_baseline():
    d = 3
    keys = [Key(0.0, np.zeros(d), np.eye(d)), Key(0.5, np.ones(d), np.eye(d)),
            Key(0.5, 3 * np.ones(d), np.eye(d)), Key(1.0, np.zeros(d), np.eye(d))]
    tr = fit_trajectory(keys, variant="full", lam=0.0)
    assert np.allclose(tr(np.array([0.5])), 2.0)              # equal weights: the mean
    lin = linear_trajectory(keys)
    assert np.allclose(lin(np.array([0.25])), 1.0)


class _Inst:
    def __init__(self, viseme, start, end):
        self.viseme, self.start, self.end = viseme, start, end


class _Pt:
    def __init__(self, mean):
        self.mean, self.cov = np.asarray(mean, float), np.eye(len(mean))


def test_keys_from_instances_and_bad_input():
    vis = {"a": _Pt([0, 0]), "b": _Pt([1, 1])}
    keys = keys_from_instances([_Inst("a", 0, 0.1), _Inst("b", 0.1, 0.7)], vis, hold=0.1)
    assert [k.time for k in keys] == pytest.approx([0.05, 0.2, 0.6])
    keys = keys_from_instances([_Inst("a", 0, 0.1)], vis, hold=0.0, offsets={0: np.ones(2)})
    assert np.allclose(keys[0].point, 1.0)
    with pytest.raises(UserError, match="no data in Viseme Space"):
        keys_from_instances([_Inst("zz", 0, 0.1)], vis)
    with pytest.raises(UserError, match="overlap"):
        keys_from_instances([_Inst("a", 0, 0.2), _Inst("b", 0.1, 0.3)], vis)
    with pytest.raises(UserError, match="non-positive length"):
        keys_from_instances([_Inst("a", 0.2, 0.2)], vis)
    with pytest.raises(UserError, match="empty"):
        fit_trajectory([], variant="full", lam=1.0)
    with pytest.raises(UserError, match="lambda"):
        fit_trajectory(keys, variant="full", lam=-1.0)
    with pytest.raises(UserError, match="variant"):
        fit_trajectory(keys, variant="nope", lam=1.0)


@pytest.mark.parametrize("fps", [24, 25, 30, 50, 60, 120])
def test_frame_times_at_any_rate(fps):
    t = frame_times(0.0, 2.0, fps)
    assert t.size == 2 * fps + 1 and np.allclose(np.diff(t), 1 / fps)
    with pytest.raises(UserError):
        frame_times(0.0, 1.0, 0.0)


def test_realism_metrics():
    from app.model.animation.evaluation import (
        lip_and_face_errors,
        lip_vertex_error,
        mean_vertex_error,
    )

    truth = np.zeros((2, 4, 3))
    synth = truth.copy()
    synth[0, 1, 0] = 3.0                       # frame 0: one lip vertex 3 mm off
    synth[1, 2, 1] = 1.0                       # frame 1: another 1 mm off
    lips = np.array([1, 2])
    assert lip_vertex_error(synth, truth, lips) == pytest.approx(2.0)      # (3 + 1) / 2
    assert mean_vertex_error(synth, truth) == pytest.approx(4.0 / 8)
    assert lip_and_face_errors(synth, truth, lips, np.arange(4)) == pytest.approx((2.0, 0.5))
    with pytest.raises(ValueError):
        lip_vertex_error(synth, truth[:1], lips)
