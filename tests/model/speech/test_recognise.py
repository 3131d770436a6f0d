"""Audio-only speech input: pocketsphinx word recognition + alignment, the phone loop.

Each recognition runs pocketsphinx in a worker on a short WAV that the test speaks with
espeak-ng (no shared data needed); the accuracy on real recordings is
``python benchmarks/bench_audio_only.py``.
"""

from __future__ import annotations

import pytest

from app.errors import Cancelled, UserError
from app.io.audio import read_audio
from app.model.speech import align as al
from app.model.speech import recognise as rc
from app.model.speech.phonemes import PHONE_SET, SILENCE, Phone, PhonemeTrack
from app.model.speech.transcription import transcribe, viseme_agreement

needs_espeak = pytest.mark.skipif(not al.espeak_available(), reason="espeak-ng not installed")
TEXT = "Peter piped a pile of pepper. Mary made a map of the moon."


@pytest.fixture(scope="module")
def spoken(tmp_path_factory):
    if not al.espeak_available():
        pytest.skip("espeak-ng not installed")
    wav = tmp_path_factory.mktemp("speech") / "spoken.wav"
    al.synthesize(TEXT, wav)
    return wav


@needs_espeak
def test_audio_only_recognises_words_then_aligns(spoken):
    audio = read_audio(spoken)
    res = rc.recognise(audio)
    assert res.path in ("words", "words+phones")
    assert len(res.text.split()) >= 5                     # words came out, to correct
    labels = set(res.track.labels())
    assert labels <= PHONE_SET and len(labels - {SILENCE}) >= 8
    assert res.track.end == pytest.approx(audio.duration, abs=0.02)
    assert res.track.words and res.track.source.startswith("pocketsphinx-recognised")
    assert "words recognised by pocketsphinx" in res.describe()
    # the lip sync follows the one from the text itself (the transcript path) far better than
    # a mouth at rest would (espeak-ng's robotic voice is recognised poorly: measured 0.49-0.62)
    ref = transcribe(al.align(audio, TEXT, check_match=False).track)
    rest = transcribe(PhonemeTrack([Phone(SILENCE, 0.0, audio.duration)]))
    agree = viseme_agreement(ref, transcribe(res.track))
    assert agree > 0.4 and agree > viseme_agreement(ref, rest) + 0.2, agree


def test_audio_only_on_a_recorded_sentence(espeak_mbrola_dir):
    """The MBROLA sentence with exact phone timings: the words are recognised (one wrong) and
    the visemes agree with the exact ones about as well as with the transcript (0.77 both)."""
    from app.io.phoneme_files import read_pho

    res = rc.recognise(read_audio(espeak_mbrola_dir / "s01.wav"))
    assert "quick brown fox jumps over the lazy" in res.text
    exact = transcribe(read_pho(espeak_mbrola_dir / "s01.pho"))
    assert viseme_agreement(exact, transcribe(res.track)) > 0.7


@needs_espeak
def test_phone_loop_path_and_cancel(spoken):
    audio = read_audio(spoken)
    res = rc.recognise(audio, mode="phones")
    assert res.path == "phones" and res.text == "" and res.phone_loop_spans == [(0.0, pytest.approx(
        audio.duration, abs=0.02))]
    assert len([p for p in res.track.phones if p.label != SILENCE]) >= 15
    assert "phone loop" in res.describe()
    calls = []

    def cancel(f, msg=""):
        calls.append(f)
        if len(calls) >= 2:
            raise Cancelled()

    with pytest.raises(Cancelled):
        rc.recognise(audio, progress=cancel)


def test_unknown_mode():
    with pytest.raises(UserError, match="unknown recognition mode 'fast'"):
        rc.recognise(None, mode="fast")


def test_chunks_cut_in_pauses():
    pauses = [(4.0, 4.4), (9.0, 9.5), (17.0, 17.2)]
    chunks = rc._chunks(20.0, pauses, 10.0)
    assert chunks[0] == (0.0, pytest.approx(9.25)) and chunks[-1][1] == 20.0
    assert all(b - a <= 10.0 for a, b in chunks)
    assert all(chunks[i][1] == chunks[i + 1][0] for i in range(len(chunks) - 1))
    assert rc._chunks(25.0, [], 10.0) == [(0.0, 10.0), (10.0, 20.0), (20.0, 25.0)]


def test_unsure_spans_and_splice():
    aligned = {"fits": [(0.0, 1.0, -20.0, "good words"), (1.5, 2.5, -70.0, "poor words")],
               "words": [("good", 0.1, 0.9), ("poor", 1.6, 2.4)],
               "pauses": [(0.95, 1.0), (2.5, 4.0), (4.6, 5.0)]}   # speech 1.0-1.5 and 4.0-4.6
    spans, reasons = rc._unsure_spans(aligned, 5.0)
    assert spans == [(pytest.approx(1.0), pytest.approx(2.5)), (pytest.approx(4.0),
                                                                 pytest.approx(4.6))]
    assert "1 utterance fitting the recognised words poorly" in reasons[0]
    assert "stretch" in reasons[1]
    words = [("AA", 0.0, 1.2), ("B", 1.2, 3.0), ("SIL", 3.0, 5.0)]
    loop = [("M", 1.0, 2.0), ("IY", 2.0, 2.6), ("S", 4.1, 4.5)]
    out = rc._splice(words, loop, [(1.0, 2.5), (4.0, 4.6)])
    assert out == [("AA", 0.0, 1.0), ("M", 1.0, 2.0), ("IY", 2.0, 2.5), ("B", 2.5, 3.0),
                   ("SIL", 3.0, 4.0), ("S", 4.1, 4.5), ("SIL", 4.6, 5.0)]
    track = al._tidy(out, [], 5.0, "test")                 # a valid track: gaps become silence
    assert isinstance(track, PhonemeTrack) and track.phones[-1] == Phone("SIL", 4.5, 5.0)
    assert track.phones[-3] == Phone("SIL", 3.0, 4.1)


def test_viseme_agreement_counts_frames():
    a = transcribe(PhonemeTrack([Phone("SIL", 0, 0.5), Phone("AA", 0.5, 1.0)]))
    b = transcribe(PhonemeTrack([Phone("SIL", 0, 0.75), Phone("AA", 0.75, 1.0)]))
    assert viseme_agreement(a, a) == 1.0
    assert viseme_agreement(a, b) == pytest.approx(0.75)


def test_noise_is_no_speech(tmp_path):
    import numpy as np

    from app.io.audio import write_wav

    rng = np.random.default_rng(0)
    wav = write_wav(tmp_path / "hiss.wav", 0.1 * rng.standard_normal(16000 * 2).astype(
        np.float32), 16000)
    with pytest.raises(al.AlignmentError, match=r"hiss.wav: neither words nor phones "
                                                r"recognised"):
        rc.recognise(read_audio(wav))
