"""The OpenFaceFX baseline shared by bench_animate (method (e)) and the demo's evaluation: its
curves drive our viseme points, a frame's weights sum to one, a consonant takes the frame's lip
variant."""

from types import SimpleNamespace

import numpy as np
import pytest

from app.model.animation.openfacefx_baseline import CONSONANT_CLASSES, OFX_MAP, ofx_curves
from app.model.speech.phonemes import Phone, PhonemeTrack
from app.model.speech.transcription import transcribe

pytest.importorskip("openfacefx")


def _points() -> dict:
    names = sorted({f"{c}_{lip}" for c in CONSONANT_CLASSES for lip in ("rounded", "widened")}
                   | {v for v in OFX_MAP.values() if v not in CONSONANT_CLASSES})
    return {n: SimpleNamespace(mean=np.eye(len(names))[i]) for i, n in enumerate(names)}


def test_curves_are_convex_combinations_of_our_points():
    track = PhonemeTrack([Phone("SIL", 0.0, 0.2), Phone("P", 0.2, 0.3), Phone("AA", 0.3, 0.7),
                          Phone("M", 0.7, 0.8), Phone("SIL", 0.8, 1.1)])
    vis = _points()
    names = list(vis)
    times = np.arange(0.0, 1.1, 0.01)
    c = ofx_curves(track, transcribe(track), vis, times)
    assert c.shape == (times.size, len(vis))
    assert np.all(c >= -1e-12)
    np.testing.assert_allclose(c.sum(axis=1), 1.0, atol=1e-9)
    mid_vowel = c[np.searchsorted(times, 0.5)]
    assert names[int(np.argmax(mid_vowel))] == "vowel_open"
    at_p = c[np.searchsorted(times, 0.25)]
    lip_shut = sum(at_p[names.index(f"bilabial_{lip}")] for lip in ("rounded", "widened"))
    assert lip_shut > at_p[names.index("vowel_open")]
    assert c[0, names.index("neutral")] > 0.5                       # silence: the rest face
