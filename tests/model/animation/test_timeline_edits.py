"""The timeline editor's edits: retiming keeps order, offsets, replacement, weights, emotion
keys, regeneration that keeps the edits that still apply; all on copies."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import UserError
from app.io.phoneme_files import read_table
from app.model.animation import edits as te
from app.model.animation.performance import PerformanceDoc
from app.model.speech.transcription import transcribe

TSV = ("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
       "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")


@pytest.fixture
def doc(tmp_path):
    p = tmp_path / "ma.tsv"
    p.write_text(TSV)
    tr = transcribe(read_table(p))
    return PerformanceDoc("take", {"kind": "tsv", "path": str(p)}, tr)


def test_move_rolls_touching_neighbours_and_keeps_order(doc):
    before = doc.instances()
    out = te.move(doc, 2, 0.03)
    after = out.instances()
    assert doc.instances() == before                     # the input is untouched
    assert abs(after[2].start - (before[2].start + 0.03)) < 1e-9
    assert abs(after[2].duration - before[2].duration) < 1e-9
    assert abs(after[1].end - after[2].start) < 1e-9 and abs(after[3].start - after[2].end) < 1e-9
    far = te.move(doc, 2, 10.0).instances()              # clamped: the neighbour keeps 10 ms
    assert far[3].duration >= te.MIN_LENGTH - 1e-9
    assert [v.viseme for v in far] == [v.viseme for v in before]
    with pytest.raises(UserError, match="overlap"):
        te.retime(doc, 2, before[1].start, before[2].end)


def test_edge_offset_replace_weight_and_prune(doc):
    out = te.move_edge(doc, 2, "end", doc.instances()[2].end + 0.02)
    assert len(out.edits) == 2
    out = te.set_component(out, 1, 3, 0.5, 16)
    assert out.offsets()[1][3] == 0.5
    out = te.replace_viseme(out, 1, "neutral", known={"neutral"})
    assert out.instances()[1].viseme == "neutral"
    out = te.set_weight(out, 1, 3.0)
    assert out.weights() == {1: 3.0}
    with pytest.raises(UserError):
        te.set_weight(out, 1, 0.0)
    back = te.set_weight(te.set_component(out, 1, 3, 0.0, 16), 1, 1.0)
    back = te.replace_viseme(back, 1, doc.instances()[1].viseme)
    assert [e.index for e in back.edits] == [2, 3]      # the instance-1 edit pruned away
    again = PerformanceDoc.from_json(out.to_json())
    assert again.edits[0].viseme == "neutral" and again.weights() == {1: 3.0}


def test_weight_pulls_the_curve_towards_the_viseme(doc):
    from app.io.template_io import load_builtin_template
    from app.model.animation.animate import speech_curves
    from app.model.animation.trajectory import frame_times
    from tests.synthetic_speech import synthetic_speech

    _, vis = synthetic_speech(load_builtin_template())
    times = frame_times(doc.start, doc.end, doc.fps)
    k = 2
    t = doc.instances()[k].time
    i = int(round(t * doc.fps))
    target = vis[doc.instances()[k].viseme].mean
    base = speech_curves(doc.instances(), vis, times, variant="full", lam=0.05)
    strong = speech_curves(doc.instances(), vis, times, variant="full", lam=0.05,
                           weights={k: 20.0})
    assert np.linalg.norm(strong[i] - target) < np.linalg.norm(base[i] - target)


def test_emotion_keys(doc):
    out = te.add_emotion(doc, "joy", 0.2, 0.8, 0.7)
    assert len(out.emotions) == 1 and len(out.emotions[0].keys) == 4
    out = te.add_key(out, 0, 0.5, 1.2)
    assert len(out.emotions[0].keys) == 5
    moved = te.move_key(out, 0, 2, 5.0, 0.3)            # stays before its right neighbour
    assert moved.emotions[0].keys[2][0] < moved.emotions[0].keys[3][0]
    assert moved.emotions[0].keys[2][1] == 0.3
    with pytest.raises(UserError, match="intensity"):
        te.move_key(out, 0, 2, 0.5, 2.0)
    gone = te.delete_keys(out, [(0, k) for k in range(5)])
    assert gone.emotions == []


def test_regenerate_keeps_edits_that_still_apply(doc, tmp_path):
    out = te.set_component(doc, 2, 0, 0.4, 16)          # AA
    out = te.set_component(out, 4, 0, 0.2, 16)          # IY
    p = tmp_path / "ma2.tsv"                             # the IY is gone, AA shifted a little
    p.write_text(TSV.replace("0.6\t0.8\tIY", "0.6\t0.8\tUW").replace("0.3\t0.5\tAA",
                                                                       "0.32\t0.5\tAA")
                 .replace("0.2\t0.3\tM", "0.2\t0.32\tM"))
    new, rep = te.regenerate(out, transcribe(read_table(p)))
    assert rep.kept == 1 and len(rep.dropped) == 1 and "IY" in rep.dropped[0]
    aa = [i for i, v in enumerate(new.instances()) if v.phoneme == "AA"][0]
    assert new.offsets()[aa][0] == 0.4
    assert "dropped 1" in rep.message()


def test_regenerate_on_the_same_phonemes_keeps_retimes(doc):
    """Regenerate on unchanged text keeps every retime (issue 25, item 8): a retime moves the
    touching neighbours' edges too, so its edits are placed together, not one by one (one of
    them alone overlapped the other's generated span and was dropped)."""
    out = te.move(doc, 2, 0.03)                           # AA later: M and P follow
    out = te.move_edge(out, 4, "end", 0.85)               # IY's end into the silence
    before = out.instances()
    new, rep = te.regenerate(out, doc.transcription)
    assert rep.dropped == [], rep.message()
    assert new.instances() == before
    assert rep.message().startswith("kept all")
