"""Decoding a performance on a character: morph targets, lip seal, jaw, tongue, emotions."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import UserError
from app.model.animation.animate import (
    SEAL_TARGET,
    animate_performance,
    bilabial_closure,
    build_clip,
    jaw_angles,
    speech_curves,
    tongue_curves,
)
from app.model.animation.emotions import EmotionTrack, load_emotions
from app.model.speech.phonemes import Phone, PhonemeTrack
from app.model.speech.transcription import transcribe


@pytest.fixture(scope="module")
def speech(template):
    from tests.synthetic_speech import synthetic_speech

    return synthetic_speech(template)


def _track():
    lab = [("SIL", 0.0, 0.3), ("B", 0.3, 0.4), ("AA", 0.4, 0.6), ("L", 0.6, 0.7),
           ("UW", 0.7, 0.9), ("M", 0.9, 1.0), ("IY", 1.0, 1.2), ("K", 1.2, 1.3),
           ("SIL", 1.3, 1.6)]
    return PhonemeTrack([Phone(a, b, c) for a, b, c in lab])


def test_clip_morph_targets_reproduce_the_decoded_skin(template, speech):
    space, vis = speech
    tr = transcribe(_track())
    times = np.arange(0, 1.6, 1 / 30)
    c = speech_curves(tr.visemes, vis, times, variant="full", lam=1e-5, hold=0.0)
    clip = build_clip(template, space, c, times, 30.0, tongue=tongue_curves(tr, times))
    assert clip.target_names[:16] == space.names
    want = template.vertices[None] + np.einsum("tk,knd->tnd", c, space.components)
    assert np.abs(clip.skins() - want).max() < 1e-3
    assert np.array_equal(clip.meta["curves"], c)
    # the jaw angle recovered from the chin follows the jaw mode (0.2 rad per unit)
    assert np.abs(clip.jaw_angle - 0.2 * c[:, 0]).max() < 0.01


def test_lip_seal_closes_p_b_m_under_every_emotion(template, speech):
    space, vis = speech
    tr = transcribe(_track())
    times = np.arange(0, 1.6, 1 / 50)
    c = speech_curves(tr.visemes, vis, times, variant="full", lam=1e-5, hold=0.0)
    closure = bilabial_closure(tr.visemes, times)
    fps = template.feature_points
    held = [v for v in tr.visemes if v.viseme.startswith("bilabial")]
    inside = np.zeros(times.size, bool)
    for v in held:
        inside |= (times >= v.start) & (times <= v.end)
    from app.model.animation.emotions import expression_fields

    fields = expression_fields(template)
    assert SEAL_TARGET not in build_clip(template, space, c, times, 50.0).target_names
    far = ~np.convolve(inside, np.ones(9), "same").astype(bool)
    for name in load_emotions().names:
        emo = [EmotionTrack.span(name, 0.0, 1.6, 1.0, ramp=0.0)]
        clip = build_clip(template, space, c, times, 50.0, closure=closure, emotions=emo,
                          emotion_fields=fields)
        k = clip.target_names.index(SEAL_TARGET)
        d = clip.target_deltas[:, [fps["2.2"], fps["2.3"]], 1].astype(float)   # (m, 2)
        lip_y = template.vertices[[fps["2.2"], fps["2.3"]], 1] + clip.weights @ d
        gap = lip_y[:, 0] - lip_y[:, 1]
        assert gap[inside].max() < 0.05, name
        assert np.abs(clip.weights[far, k]).max() < 1e-9, name    # the seal acts near p b m only


def test_tongue_rises_for_l_n_d_t_and_back_for_velars(template):
    tr = transcribe(_track())
    times = np.array([0.1, 0.65, 0.8, 1.25])
    tongue = tongue_curves(tr, times)
    assert tongue[1, 0] == 1.0 and tongue[0, 0] == 0.0 and tongue[2, 0] == 0.0
    assert tongue[3, 1] == 1.0 and tongue[1, 1] == 0.0


def test_jaw_angles_match_the_jaw_model(template):
    rest = template.vertices[template.feature_points["2.10"]]
    angles = np.linspace(-0.3, 0.9, 13)
    chins = np.stack([template.jaw.apply(a, rest[None])[0] for a in angles])
    assert np.abs(jaw_angles(template, chins) - angles).max() < 1e-4
    for a, ch in zip(angles[::4], chins[::4]):
        assert abs(template.jaw.angle_from_chin(rest, ch) - a) < 1e-4


@pytest.mark.parametrize("fps", [24.0, 60.0, 120.0])
def test_performance_doc_bakes_at_any_rate_with_edits(template, speech, fps):
    from app.model.animation.performance import PerformanceDoc, VisemeEdit

    space, vis = speech
    doc = PerformanceDoc("take 1", {"kind": "tsv", "path": "x.tsv"}, transcribe(_track()),
                         fps=fps, lam=1e-5, hold=0.0,
                         emotions=[EmotionTrack.span("joy", 0.2, 1.2)])
    clip = animate_performance(doc, template, space, vis)
    assert clip.n_frames == int(np.floor(1.6 * fps + 1e-9)) + 1
    assert "joy" in clip.target_names and doc.curves.shape == (clip.n_frames, 16)
    k = next(i for i, v in enumerate(doc.transcription.visemes) if v.viseme == "vowel_open")
    v = doc.transcription.visemes[k]
    off = np.zeros(16)
    off[0] = 1.0
    doc.edits = [VisemeEdit(k, offset=list(off))]
    edited = animate_performance(doc, template, space, vis)
    i = int(np.argmin(np.abs(edited.times - v.time)))
    assert edited.weights[i, 0] > clip.weights[i, 0] + 0.3     # the edit opens the jaw there
    doc.edits = [VisemeEdit(k, start=v.end, end=v.start)]
    with pytest.raises(UserError, match="ends before it starts"):
        animate_performance(doc, template, space, vis)


def test_bad_input(template, speech):
    space, vis = speech
    tr = transcribe(_track())
    partial = {k: v for k, v in vis.items() if k != "vowel_open"}
    with pytest.raises(UserError, match="no data in Viseme Space"):
        speech_curves(tr.visemes, partial, np.arange(0, 1, 0.04))
    from dataclasses import replace

    small = replace(template, vertices=template.vertices[:100])
    with pytest.raises(UserError, match="not on the same template"):
        build_clip(small, space, np.zeros((3, 16)), np.arange(3) / 25, 25.0)


def test_separate_gains_scale_jaw_drop_opening_and_the_rest_on_their_own(template, speech):
    """The jaw gain scales the chin's drop exactly, the opening gain the inner lips' parting
    beyond what the jaw does, the lips' gain the motion that moves neither (issue 20)."""
    from app.model.animation.animate import (
        apply_articulation,
        articulation_axes,
        chin_index,
        decode,
        rest_coordinates,
    )

    space, vis = speech
    axes = articulation_axes(space, template)
    assert np.allclose(axes @ axes.T, np.eye(2), atol=1e-9)
    tr = transcribe(_track())
    times = np.arange(0, 1.6, 1 / 30)
    c = speech_curves(tr.visemes, vis, times, variant="full", lam=1e-5, hold=0.0)
    rest = rest_coordinates(space)
    fp = template.feature_points
    ch, iu, il = chin_index(template), fp["2.2"], fp["2.3"]

    def parts(curves):
        d = decode(space, curves) - decode(space, rest[None])
        return d[:, ch, 1], d[:, iu, 1] - d[:, il, 1], d

    chin, gap, d = parts(c)
    assert np.ptp(chin) > 1.0 and np.ptp(gap) > 1.0
    chin2, gap2, d2 = parts(apply_articulation(c, rest, 1.0, axes, (1.5, 1.0)))
    assert np.allclose(chin2, 1.5 * chin, atol=1e-3)
    # the lips' gain alone moves neither the chin nor the inner-lip gap
    chin3, gap3, d3 = parts(apply_articulation(c, rest, 1.4, axes, (1.0, 1.0)))
    assert np.allclose(chin3, chin, atol=1e-3) and np.allclose(gap3, gap, atol=1e-3)
    assert np.abs(d3 - d).max() > 0.1
    # the opening gain parts the lips further without moving the chin
    chin4, gap4, _ = parts(apply_articulation(c, rest, 1.0, axes, (1.0, 1.3)))
    assert np.allclose(chin4, chin, atol=1e-3)
    assert np.ptp(gap4) > np.ptp(gap) + 0.05
    # one strength for all is the plain scaling about the rest face
    assert np.allclose(apply_articulation(c, rest, 1.2, axes, (1.2, 1.2)),
                       rest + 1.2 * (c - rest))
