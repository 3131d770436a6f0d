"""AnimationClip: linear morph targets on the skin, jaw parts rigid with the jaw angle."""

import numpy as np
import pytest

from app.model.animation.clip import AnimationClip


def _clip(template, t=5):
    n = template.n_vertices
    rng = np.random.default_rng(0)
    deltas = rng.normal(size=(2, n, 3)) * 0.5
    w = np.linspace(0, 1, t)[:, None] * np.array([1.0, -0.5])
    return AnimationClip(character=template, times=np.arange(t) / 25.0, fps=25.0,
                         target_names=("a", "b"), target_deltas=deltas, weights=w,
                         jaw_angle=np.linspace(0, 0.2, t), tongue=np.zeros((t, 2)))


def test_skin_is_neutral_plus_weighted_targets(template):
    c = _clip(template)
    assert np.allclose(c.skin(0), template.vertices)
    expect = template.vertices + c.weights[3, 0] * c.target_deltas[0] + c.weights[3, 1] * c.target_deltas[1]
    assert np.allclose(c.skin(3), expect, atol=1e-4)
    assert np.allclose(c.skins()[3], c.skin(3), atol=1e-4)
    tracks = c.feature_point_tracks()
    i = template.feature_points["2.10"]
    assert np.allclose(tracks["2.10"][3], c.skin(3)[i], atol=1e-4)
    assert c.duration == pytest.approx(5 / 25.0)


def test_jaw_parts_follow_the_jaw_angle(template):
    c = _clip(template)
    f = c.frame(4)
    for name, part in template.parts.items():
        moved = np.abs(f[name] - part.vertices).max()
        if part.follows == "jaw" and name != "tongue":
            assert np.allclose(f[name], template.jaw.apply(0.2, part.vertices))
        elif part.follows == "skull":
            assert moved == 0.0


def test_bad_shapes_are_refused(template):
    c = _clip(template)
    with pytest.raises(ValueError, match="weights"):
        AnimationClip(character=template, times=c.times, fps=25.0, target_names=("a", "b"),
                      target_deltas=c.target_deltas, weights=c.weights[:, :1],
                      jaw_angle=c.jaw_angle, tongue=c.tongue)
    with pytest.raises(ValueError, match="increasing"):
        AnimationClip(character=template, times=c.times[::-1], fps=25.0, target_names=("a", "b"),
                      target_deltas=c.target_deltas, weights=c.weights,
                      jaw_angle=c.jaw_angle, tongue=c.tongue)
