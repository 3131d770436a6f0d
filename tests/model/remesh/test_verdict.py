"""The fit verdict: coverage of the face and the landmark confidence floor (issue 26)."""

from __future__ import annotations

import numpy as np

from app.model.remesh.features import Feature, calibrated
from app.model.remesh.verdict import CONFIDENCE_FLOOR, COVERAGE_FLOOR, judge_fit


class _T:
    def __init__(self, n):
        self.regions = {"face": np.arange(n // 2), "cavities": np.array([0, 1])}
        self.feature_points = {"9.3": 0}


def _lm(**conf):
    return {k[1:].replace("_", "."): Feature(k[1:].replace("_", "."), np.zeros(3), c,
                                             "user" if c == 1.0 else "texture")
            for k, c in conf.items()}


def test_good_and_poor_fits():
    t = _T(100)
    on = np.ones(100, dtype=bool)
    v = judge_fit(t, on, _lm(n9_3=0.9, n3_5=0.8))
    assert v.ok and "good fit" in v.message() and v.face_coverage == 1.0
    # most of the face off the scan: poor, whatever the landmarks
    off = on.copy()
    off[:30] = False
    v = judge_fit(t, off, _lm(n9_3=0.9))
    assert not v.ok and v.face_coverage < COVERAGE_FLOOR
    assert "POOR FIT, not done" in v.message() and "of the face lies on the scan" in v.message()
    # a weak landmark: poor, and listed first; a placed one (confidence 1, "user") is not weak
    v = judge_fit(t, on, _lm(n9_3=0.9, n3_5=0.1, n3_6=0.3, n8_3=1.0))
    assert not v.ok and v.weak == ["3.5", "3.6"]
    assert [k for k, _c in v.worst][:2] == ["3.5", "3.6"] and v.worst[-1][0] == "8.3"
    assert v.message().index("3.5") < v.message().index("3.6")
    # a required landmark that was not found: poor
    v = judge_fit(t, on, _lm(n3_5=0.9))
    assert not v.ok and "not found: 9.3" in v.message()
    # a landmark without a calibration (chin boss) is shown, not judged
    assert "2.10" not in judge_fit(t, on, _lm(n9_3=0.9, n2_10=0.1)).weak


def test_calibration_caps_unreliable_cues():
    # the shape-only pupil was within 5 mm in none of the development cases
    assert calibrated("3.5", "geometry", 0.3) < 0.05 < CONFIDENCE_FLOOR
    # a texture pupil at its usual score keeps the cue's reliability; a weak one is lowered
    assert calibrated("3.5", "texture", 0.6) > CONFIDENCE_FLOOR
    assert calibrated("3.5", "texture", 0.1) < calibrated("3.5", "texture", 0.5)
    assert calibrated("x.y", "texture", 0.42) == 0.42      # no table entry: the raw score
