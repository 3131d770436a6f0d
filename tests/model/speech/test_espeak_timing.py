"""Text -> speech with espeak-ng's own phone timing (issue 20: no 30 ms vowels from aligning
synthetic speech)."""

from __future__ import annotations

import wave

import pytest

from app.model.speech.espeak_timing import espeak_library, speak_with_timing

pytestmark = pytest.mark.skipif(espeak_library() is None, reason="libespeak-ng is not installed")


def test_repeated_syllables_get_real_vowels(tmp_path):
    wav = tmp_path / "ba.wav"
    track = speak_with_timing("ba ba ba ba", wav)
    speech = track.speech_phones()
    assert [p.label for p in speech] == ["B", "AA"] * 4
    assert all(p.duration > 0.1 for p in speech if p.label == "AA")
    with wave.open(str(wav)) as w:
        duration = w.getnframes() / w.getframerate()
    assert abs(track.end - duration) < 0.02
    assert [w.text for w in track.words] == ["ba"] * 4


def test_a_sentence_has_its_words_and_phones_in_order(tmp_path):
    track = speak_with_timing("Please put the blue book back on the top shelf.", tmp_path / "s.wav")
    labels = [p.label for p in track.speech_phones()]
    assert labels[:4] == ["P", "L", "IY", "Z"] and "AA" in labels and labels[-1] == "F"
    assert [w.text for w in track.words][-2:] == ["top", "shelf."] or \
        [w.text.strip(".") for w in track.words][-2:] == ["top", "shelf"]
