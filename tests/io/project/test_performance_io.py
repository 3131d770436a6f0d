"""Several performances per project, saved and validated with the project format."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import UserError
from app.io.project.document import Project
from app.io.project.performances import (
    delete_performance,
    list_performances,
    load_performance,
    save_performance,
)
from app.model.animation.emotions import EmotionTrack
from app.model.animation.performance import PerformanceDoc, VisemeEdit
from app.model.speech.phonemes import Phone, PhonemeTrack
from app.model.speech.transcription import transcribe


def _doc(name: str) -> PerformanceDoc:
    track = PhonemeTrack([Phone("SIL", 0, 0.2), Phone("M", 0.2, 0.3), Phone("AA", 0.3, 0.5),
                          Phone("SIL", 0.5, 0.8)])
    return PerformanceDoc(name, {"kind": "text", "text": "ma"}, transcribe(track), fps=30.0,
                          variant="radius", lam=1e-4, hold=0.05,
                          edits=[VisemeEdit(2, start=0.32, offset=[0.1] * 16)],
                          emotions=[EmotionTrack.span("joy", 0.1, 0.7, 0.6)],
                          audio="speech.wav", curves=np.linspace(0, 1, 25 * 16).reshape(25, 16))


def test_round_trip_of_several_performances(tmp_path):
    project = Project.new("p")
    save_performance(project, _doc("take 1"))
    save_performance(project, _doc("take 2"))
    path = project.save(tmp_path / "p.vsproj")
    back = Project.load(path)
    assert list_performances(back) == ["take 1", "take 2"]
    d = load_performance(back, "take 2")
    orig = _doc("take 2")
    assert d.to_json() == orig.to_json()
    assert np.array_equal(d.curves, orig.curves)
    assert d.instances()[2].start == pytest.approx(0.32)
    assert d.offsets()[2].shape == (16,)
    assert delete_performance(back, "take 1") and list_performances(back) == ["take 2"]


def test_bad_performances_are_refused(tmp_path):
    project = Project.new("p")
    with pytest.raises(UserError, match="no performance 'nope'"):
        load_performance(project, "nope")
    bad = _doc("x").to_json()
    bad["source"] = {"kind": "telepathy"}
    with pytest.raises(ValueError, match="unknown phoneme source"):
        project.set_value("performances/x", bad)
    with pytest.raises(ValueError, match="shape"):
        project.set_array("performances/x/curves", np.zeros(5))
    with pytest.raises(UserError, match="without '/'"):
        _doc("a/b")
