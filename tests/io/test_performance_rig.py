"""New performances from phoneme files, the rig that bakes them, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import UserError
from app.io import performance_rig as pr
from app.model.animation import edits as te


@pytest.fixture
def rig(template):
    from app.model.face_space.character import Character
    from tests.synthetic_speech import synthetic_speech

    space, vis = synthetic_speech(template)
    return pr.PerformanceRig(Character("default", template, weights={"ref00": 1.0}), space, vis)


def test_phoneme_file_to_baked_clip_with_edits(tmp_path, rig):
    p = tmp_path / "ma.tsv"
    p.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
                 "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
    doc = pr.new_performance("take", phonemes=p, fps=30)
    assert doc.source == {"kind": "tsv", "path": str(p)} and doc.audio is None
    clip = rig.bake(doc)
    assert clip.n_frames == 31 and doc.curves.shape == (31, 16)
    gen = rig.generated_curves(doc)
    np.testing.assert_allclose(gen, doc.curves)
    edited = te.add_emotion(te.set_component(doc, 2, 0, 1.0, 16), "joy", 0.1, 0.9)
    clip2 = rig.bake(edited)
    assert np.abs(edited.curves - gen).max() > 0.1
    assert "joy" in clip2.target_names
    np.testing.assert_allclose(rig.generated_curves(edited), gen)     # generated stays


def test_bad_sources(tmp_path):
    with pytest.raises(UserError, match="either|give a text"):
        pr.new_performance("x")
    with pytest.raises(UserError, match="transcript goes with"):
        pr.new_performance("x", transcript=tmp_path / "t.txt")
    bad = tmp_path / "notes.docx"
    bad.write_text("hello")
    with pytest.raises(UserError, match="not a phoneme file"):
        pr.new_performance("x", phonemes=bad)
    with pytest.raises(UserError, match="empty"):
        pr.new_performance("x", text="   ")
