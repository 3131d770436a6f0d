"""The amplitude measures of issue 20 (app/model/animation/measures.py) on curves with known
answers."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.animation import measures as sm

PHONES = [("SIL", 0.0, 0.2), ("B", 0.2, 0.3), ("AA", 0.3, 0.5), ("S", 0.5, 0.6),
          ("AA", 0.6, 0.8), ("SIL", 0.8, 1.0)]


def _curve(times, values):
    """A step curve holding ``values[label index]`` over each phone."""
    out = np.zeros(times.size)
    for (_, s, e), v in zip(PHONES, values):
        out[(times >= s) & (times < e)] = v
    return out


def test_phone_spread_is_the_spread_of_the_phones_middle_thirds():
    t = np.arange(0, 1.0, 0.01)
    c = _curve(t, [0.0, 0.0, 10.0, 2.0, 10.0, 0.0])
    # silences do not count: B 0, AA 10, S 2, AA 10
    assert sm.phone_spread(t, c, PHONES) == pytest.approx(np.std([0.0, 10.0, 2.0, 10.0]))


def test_spread_ratio_sees_blurred_phones_that_the_range_ratio_misses():
    t = np.arange(0, 1.0, 0.01)
    truth = _curve(t, [0.0, 0.0, 10.0, 2.0, 10.0, 0.0])
    # the same span, but S blurred into its vowels: only the spread of the phones drops
    blurred = _curve(t, [0.0, 0.0, 10.0, 9.0, 10.0, 0.0])
    assert sm.range_ratio(blurred, truth) == pytest.approx(1.0)
    want = np.std([0.0, 10.0, 9.0, 10.0]) / np.std([0.0, 10.0, 2.0, 10.0])
    assert want < 0.95
    assert sm.spread_ratio(t, blurred, truth, PHONES) == pytest.approx(want)
    assert sm.spread_ratio(t, 2.0 * truth, truth, PHONES) == pytest.approx(2.0)
