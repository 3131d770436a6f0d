"""Audio input and forced alignment (pocketsphinx in a worker, espeak-ng for text and OOV words).

Alignment is slow-ish (a worker process per call): each test aligns one short file. The
full-accuracy run on the 26 s recordings is ``python benchmarks/bench_align.py``.
"""

from __future__ import annotations

import os
import signal
import wave

import numpy as np
import pytest

from app.errors import Cancelled, InputFileError, UserError
from app.io import speech_input as si
from app.io.audio import read_audio, write_wav
from app.io.phoneme_files import read_pho
from app.model.speech import align as al
from app.model.speech.phonemes import PHONE_SET, boundary_differences
from app.model.speech.signal import find_pauses, level_problems
from app.model.speech.transcription import transcribe

needs_espeak = pytest.mark.skipif(not al.espeak_available(), reason="espeak-ng not installed")


# ------------------------------------------------------------------------------- audio
def test_read_audio_converts_rate_and_channels(tmp_path, espeak_mbrola_dir):
    mono = read_audio(espeak_mbrola_dir / "s04.wav")
    assert mono.rate == 16000 and mono.samples.ndim == 1
    # a 44.1 kHz stereo copy (right channel at half level) reads back to the same 16 kHz signal
    from scipy.signal import resample_poly

    hi = resample_poly(mono.samples, 441, 160)
    stereo = np.stack([hi, 0.5 * hi], axis=1)
    p = tmp_path / "stereo.wav"
    import soundfile as sf

    sf.write(p, stereo, 44100)
    back = read_audio(p)
    assert back.rate == 16000 and abs(len(back.samples) - len(mono.samples)) <= 2
    n = min(len(back.samples), len(mono.samples))
    err = np.abs(back.samples[:n] - 0.75 * mono.samples[:n])
    assert np.median(err) < 0.01
    assert any("channels" in w for w in back.warnings)


def test_silent_clipped_truncated_audio(tmp_path, espeak_mbrola_dir):
    silent = tmp_path / "silent.wav"
    write_wav(silent, np.zeros(16000, np.float32), 16000)
    with pytest.raises(InputFileError, match="silent") as e:
        read_audio(silent)
    assert str(silent) in str(e.value)
    x = read_audio(espeak_mbrola_dir / "s01.wav").samples
    loud = np.clip(x * 20, -1, 1)
    fatal, warnings = level_problems(loud, 16000)
    assert fatal is None and any("clipped" in w for w in warnings)
    assert level_problems(x, 16000) == (None, [])
    cut = tmp_path / "cut.wav"
    cut.write_bytes((espeak_mbrola_dir / "s01.wav").read_bytes()[:30])
    with pytest.raises(InputFileError, match="cannot read audio|no samples"):
        read_audio(cut)
    with pytest.raises(InputFileError, match="no such"):
        read_audio(tmp_path / "missing.wav")


def test_find_pauses_on_bursts():
    rate = 16000
    t = np.arange(int(0.5 * rate)) / rate
    tone = 0.3 * np.sin(2 * np.pi * 220 * t).astype(np.float32)
    gap = np.random.default_rng(0).normal(0, 1e-4, int(0.4 * rate)).astype(np.float32)
    x = np.concatenate([gap, tone, gap, tone, gap])
    pauses = find_pauses(x, rate, min_pause=0.25)
    assert len(pauses) == 3
    for (a, b), (ea, eb) in zip(pauses, [(0, 0.4), (0.9, 1.3), (1.8, 2.2)]):
        assert abs(a - ea) < 0.04 and abs(b - eb) < 0.04


# ------------------------------------------------------------------------------- transcript
def test_normalize_transcript():
    assert al.normalize_transcript("Judge Shelly's [noise] <laugh> well-known, (cough) 42!") == [
        "judge", "shelly's", "well", "known", "42"]
    with pytest.raises(UserError, match="Cyrillic"):
        al.normalize_transcript("hello Привет")
    with pytest.raises(InputFileError, match="CJK") as e:
        al.normalize_transcript("hello\n你好", path="t.txt")
    assert e.value.line == 2
    with pytest.raises(UserError, match="no words"):
        al.normalize_transcript("  [noise] ... ")


@needs_espeak
def test_phonemise_oov_words():
    prons = al.phonemise(["zorblax", "viseme"])
    assert set(prons) == {"zorblax", "viseme"}
    for phones in prons.values():
        assert phones and all(p in PHONE_SET and p != "SIL" for p in phones)
    assert prons["zorblax"][0] == "Z"
    assert "zorblax" not in al.dictionary_words() and "quick" in al.dictionary_words()


# ------------------------------------------------------------------------------- alignment
def test_align_mbrola_sentence_against_exact_timings(tmp_path, espeak_mbrola_dir):
    """s03 as a 44.1 kHz stereo file through align_files: converted, aligned, accurate."""
    import soundfile as sf
    from scipy.signal import resample_poly

    audio = read_audio(espeak_mbrola_dir / "s03.wav")
    hi = resample_poly(audio.samples, 441, 160)
    wav = tmp_path / "s03_44k_stereo.wav"
    sf.write(wav, np.stack([hi, hi], axis=1), 44100)
    text = (espeak_mbrola_dir / "s03.txt").read_text()
    seen = []
    res = si.align_files(wav, espeak_mbrola_dir / "s03.txt",
                         progress=lambda f, m: seen.append(f))
    track = res.track
    assert track.start == 0 and track.end == pytest.approx(audio.duration, abs=0.02)
    assert [w.text for w in track.words] == al.normalize_transcript(text)
    m = boundary_differences(read_pho(espeak_mbrola_dir / "s03.pho"), track)
    # measured here: median 6 ms, 96% within 20 ms (benchmarks/bench_align.py); bounds with margin
    assert m["median_abs"] < 0.025
    assert m["within_20ms"] > 0.6 and m["within_50ms"] > 0.85
    assert m["matched"] >= 0.9 * m["reference_phones"]
    assert seen and seen == sorted(seen) and seen[-1] == 1.0
    assert res.real_time_factor < 3.0
    tr = transcribe(track)
    assert tr.visemes[0].start == 0.0


@needs_espeak
def test_text_to_speech_alignment_keeps_the_wav(tmp_path):
    wav = tmp_path / "speech.wav"
    text = "Peter picked a zorblax of pickled peppers."
    res, audio = si.text_to_track(text, wav)
    assert wav.is_file() and audio.rate == 16000
    with wave.open(str(wav)) as w:  # espeak-ng's own file, kept as the performance's audio
        assert w.getnchannels() == 1
    assert [w.text for w in res.track.words] == al.normalize_transcript(text)
    assert "zorblax" in res.oov and any("zorblax" in w for w in res.warnings)
    labels = [p.label for p in res.track.speech_phones()]
    assert labels[:3] == ["P", "IY", "T"]
    assert abs(res.track.end - audio.duration) < 0.02
    # each word's phones lie inside the word
    for w in res.track.words:
        inside = [p for p in res.track.speech_phones() if w.start - 0.011 <= p.start < w.end]
        assert inside, w


def test_transcript_that_cannot_belong_to_the_audio(espeak_mbrola_dir):
    audio = read_audio(espeak_mbrola_dir / "s06.wav")
    with pytest.raises(al.AlignmentError, match="does not belong"):
        al.align(audio, " ".join(["banana"] * 80))


def test_wrong_transcript_is_reported(espeak_mbrola_dir):
    audio = read_audio(espeak_mbrola_dir / "s01.wav")
    right = al.align(audio, (espeak_mbrola_dir / "s01.txt").read_text())
    assert not any("poorly" in w for w in right.warnings)
    try:
        wrong = al.align(audio, (espeak_mbrola_dir / "s02.txt").read_text())
    except al.AlignmentError as err:
        assert "does not match" in str(err)
    else:
        assert wrong.mean_fit < right.mean_fit - 15
        assert any("poorly" in w for w in wrong.warnings)


def test_windowed_word_pass_on_concatenated_sentences(espeak_mbrola_dir):
    """Three sentences in a row, aligned with a 3 s window: the grammar-with-exits path, cut at
    detected pauses, must keep every word in order and the boundaries accurate."""
    from app.model.speech.phonemes import Phone, PhonemeTrack
    from app.model.speech.signal import Audio

    samples, phones, texts, t = [], [], [], 0.0
    for name in ("s01", "s04", "s06"):
        a = read_audio(espeak_mbrola_dir / f"{name}.wav")
        gap = np.zeros(int(0.4 * a.rate), np.float32)
        samples += [a.samples, gap]
        phones += [Phone(p.label, p.start + t, p.end + t)
                   for p in read_pho(espeak_mbrola_dir / f"{name}.pho").phones]
        texts.append((espeak_mbrola_dir / f"{name}.txt").read_text())
        t += a.duration + 0.4
        phones = [p for p in phones if p.end <= t - 0.4 + 1e-6]
    audio = Audio(np.concatenate(samples), 16000)
    res = al.align(audio, " ".join(texts), window=3.0)
    assert [w.text for w in res.track.words] == al.normalize_transcript(" ".join(texts))
    m = boundary_differences(PhonemeTrack(phones), res.track)
    assert m["median_abs"] < 0.025 and m["within_50ms"] > 0.85
    assert len(res.utterances) >= 3


def test_align_files_errors(tmp_path, espeak_mbrola_dir):
    t = tmp_path / "t.txt"
    t.write_text("The quick brown fox\nнеправильно\n")
    with pytest.raises(InputFileError, match="Cyrillic") as e:
        si.align_files(espeak_mbrola_dir / "s01.wav", t)
    assert e.value.line == 2 and str(t) in str(e.value)
    b = tmp_path / "b.txt"
    b.write_bytes(b"\xff\xfe\x00broken\xc3")
    with pytest.raises(InputFileError):
        si.align_files(espeak_mbrola_dir / "s01.wav", b)


# ------------------------------------------------------------------------------- worker process
def _crashing_worker(conn):
    conn.send(("progress", 0.5, "about to crash"))
    os.kill(os.getpid(), signal.SIGSEGV)


def _slow_worker(conn):
    import time

    for i in range(100):
        conn.send(("progress", i / 100, "working"))
        time.sleep(0.05)
    conn.send(("result", "done"))


def test_native_crash_in_worker_is_an_error_not_a_crash():
    with pytest.raises(al.AlignmentError, match="crashed"):
        al.run_in_worker(_crashing_worker, ())


def test_cancel_stops_the_worker():
    calls = []

    def progress(f, msg):
        calls.append(f)
        if len(calls) >= 3:
            raise Cancelled()

    with pytest.raises(Cancelled):
        al.run_in_worker(_slow_worker, (), progress=progress)
    assert len(calls) == 3


# ------------------------------------------------------------------------------- mismatch checks
def test_uncovered_speech_measures_speech_outside_words():
    from app.model.speech.phonemes import Word

    pauses = [(0.0, 1.0), (3.0, 4.0)]                # speech 1-3 s and 4-6 s
    words = [Word("a", 1.0, 3.0)]
    share, total, longest = al.uncovered_speech(pauses, words, 6.0, pad=0.0)
    assert total == pytest.approx(4.0) and share == pytest.approx(0.5)
    assert longest == (pytest.approx(4.0), pytest.approx(6.0))
    share, _, _ = al.uncovered_speech(pauses, words + [Word("b", 4.0, 6.0)], 6.0)
    assert share == 0.0


def test_transcript_of_only_part_of_the_audio_is_an_error(espeak_mbrola_dir):
    """Three sentences of audio, the transcript of the first only: no silent success."""
    from app.model.speech.signal import Audio

    parts = []
    for name in ("s01", "s04", "s06"):
        parts += [read_audio(espeak_mbrola_dir / f"{name}.wav").samples, np.zeros(6400, np.float32)]
    audio = Audio(np.concatenate(parts), 16000)
    text = (espeak_mbrola_dir / "s01.txt").read_text()
    with pytest.raises(al.AlignmentError, match="does not match") as e:
        al.align(audio, text)
    assert "outside every transcript word" in str(e.value)       # measured: 51% of the speech
    assert "--allow-mismatch" in str(e.value)
    kept = al.align(audio, text, strict=False)          # kept, with a warning
    assert [w.text for w in kept.track.words] == al.normalize_transcript(text)
    assert any("outside every transcript word" in w for w in kept.warnings)


def test_aligned_track_has_no_consecutive_silences():
    phones = [("SIL", 0.0, 0.3), ("AA", 0.3, 0.5), ("SIL", 0.5, 0.6), ("SIL", 0.7, 0.9),
              ("B", 0.9, 1.0)]
    track = al._tidy(phones, [], 1.2, "test")
    labels = track.labels()
    assert labels == ["SIL", "AA", "SIL", "B", "SIL"]
    assert track.phones[2].start == pytest.approx(0.5) and track.phones[2].end == pytest.approx(0.9)


def test_audio_and_transcript_file_errors(tmp_path, espeak_mbrola_dir):
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    with pytest.raises(InputFileError, match="empty"):
        read_audio(empty)
    png = tmp_path / "image.wav"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))
    with pytest.raises(InputFileError, match="PNG image, not audio"):
        read_audio(png)
    with pytest.raises(InputFileError, match="PNG image, not a transcript"):
        si.align_files(espeak_mbrola_dir / "s01.wav", png)
    with pytest.raises(InputFileError, match="does not belong") as e:
        si.align_files(espeak_mbrola_dir / "s06.wav", _write(tmp_path / "long.txt",
                                                              "banana " * 80))
    assert str(tmp_path / "long.txt") in str(e.value)


def _write(path, text):
    path.write_text(text)
    return path


def test_tokens_with_digits_stay_whole():
    assert al.normalize_transcript("Paid $42.50 on 3/4/2021, at 9:30; 50% off, well-known.") == [
        "paid", "$42.50", "on", "3/4/2021", "at", "9:30", "50%", "off", "well", "known"]


@needs_espeak
def test_text_with_numbers_and_signs_aligns(tmp_path):
    """espeak-ng reads '$42.50' as 'dollar forty two point five zero': the transcript must
    follow its reading (this text used to fail: 'audio does not match the transcript')."""
    text = "Mr. Smith paid $42.50 for the CD on 3/4/2021!"
    res, audio = si.text_to_track(text, tmp_path / "s.wav")
    assert [w.text for w in res.track.words] == al.normalize_transcript(text)
    assert "$42.50" in res.oov and res.oov["$42.50"][:3] == ["D", "AA", "L"]
    money = next(w for w in res.track.words if w.text == "$42.50")
    assert money.end - money.start > 0.8            # seven spoken words, not "4250"
    assert not any("transcript" in w for w in res.warnings)


def test_noise_and_constant_audio(tmp_path, espeak_mbrola_dir):
    import soundfile as sf

    dc = tmp_path / "dc.wav"
    sf.write(dc, np.full(32000, 0.5, np.float32), 16000)
    with pytest.raises(InputFileError, match="no sound"):
        read_audio(dc)
    noise = tmp_path / "noise.wav"
    rng = np.random.default_rng(0)
    sf.write(noise, (0.03 * rng.standard_normal(48000)).astype(np.float32), 16000)
    with pytest.raises(al.AlignmentError, match="does not match") as e:
        si.align_files(noise, espeak_mbrola_dir / "s03.txt")
    msg = str(e.value)
    assert msg.startswith(str(noise)) and "\n" not in msg
