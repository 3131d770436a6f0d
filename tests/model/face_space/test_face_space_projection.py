"""Affine projection of a face onto the reference persons (weights sum to one)."""

import numpy as np
import pytest

from app.model.face_space.space import affine_projection


def _refs(seed=0, n_ref=6, n=50):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_ref, n, 3)) * 5.0


def test_reference_projects_onto_itself():
    refs = _refs()
    for j in range(refs.shape[0]):
        p = affine_projection(refs, refs[j])
        assert p.weights.sum() == pytest.approx(1.0)
        assert p.weights[j] == pytest.approx(1.0, abs=1e-9)
        assert np.abs(np.delete(p.weights, j)).max() < 1e-9
        assert p.residual.max() < 1e-9
        assert p.rank == refs.shape[0] - 1


def test_residual_is_orthogonal_to_the_hull():
    refs = _refs(1)
    x = np.random.default_rng(5).normal(size=refs.shape[1:]) * 5.0
    p = affine_projection(refs, x)
    r = (x - p.approximation).reshape(-1)
    d = (refs - refs.mean(axis=0)).reshape(refs.shape[0], -1)
    assert np.abs(d @ r).max() < 1e-8 * np.abs(d).max() * np.abs(r).max() * r.size
    assert p.weights.sum() == pytest.approx(1.0)
    # a known affine combination comes back exactly
    w = np.array([0.5, 0.3, -0.1, 0.2, 0.0, 0.1])
    q = affine_projection(refs, np.tensordot(w, refs, axes=1))
    assert np.allclose(q.weights, w, atol=1e-9)


def test_degenerate_hull_gives_minimum_norm_weights():
    refs = _refs(2, n_ref=4)
    refs = np.concatenate([refs, refs[:1]])            # ref 4 duplicates ref 0
    p = affine_projection(refs, refs[0])
    assert p.rank == 3
    assert p.weights[0] == pytest.approx(0.5) and p.weights[4] == pytest.approx(0.5)
    assert p.residual.max() < 1e-9


def test_bad_input_is_named():
    refs = _refs()
    with pytest.raises(ValueError, match="same topology"):
        affine_projection(refs, np.zeros((10, 3)))
    bad = refs[0].copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        affine_projection(refs, bad)
