"""Speech to a phoneme track from audio alone: pocketsphinx word recognition, then alignment.

``recognise(audio)`` runs in a worker process (as :func:`app.model.speech.align.align` does, so
that a crash of the native library cannot take the caller down) and takes one of three paths:

* ``"words"``: the words are recognised with pocketsphinx's bundled US English model (its
  language model ``en-us.lm.bin`` and dictionary), then force-aligned exactly as a user's
  transcript would be (word pass, phone pass per utterance, :mod:`app.model.speech.align`);
* ``"phones"``: the phones are recognised directly with pocketsphinx's phone loop (``allphone``
  search with the bundled phonetic language model ``en-us-phone.lm.bin``, the settings the
  CMUSphinx phoneme-recognition tutorial gives: ``beam 1e-20, pbeam 1e-20, lw 2.0``);
* ``"auto"`` (the default): the word path, but where word recognition is unsure the phone loop's
  phones take over: in an utterance whose phone alignment fits its recognised words poorly
  (score per frame below :data:`app.model.speech.align.POOR_UTTERANCE_FIT`, the threshold the
  aligner already warns at), and in detected speech that no recognised word covers for at least
  :data:`UNCOVERED_SPEECH` s (filler sounds, words the recogniser dropped). When no word is
  recognised at all, or the recognised words do not align, the whole track is the phone loop's.

The result says which path was taken (:attr:`RecognitionResult.path`, :meth:`describe`) and
carries the recognised words, so that the user can correct them and align again with a
transcript. Long recordings are decoded in chunks of at most ``window`` s cut in detected
pauses; progress is reported per chunk and a cancelling ``progress`` stops the worker.
"""

from __future__ import annotations

import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import UserError
from app.model.common.progress import ProgressFn, report
from app.model.speech.align import (
    FRAME_RATE,
    POOR_UTTERANCE_FIT,
    AlignmentError,
    _align_in_process,
    _is_filler,
    _model_dir,
    _tidy,
    run_in_worker,
    send_outcome,
    speech_frames,
)
from app.model.speech.phonemes import ARPABET, SILENCE, PhonemeTrack
from app.model.speech.signal import ALIGN_RATE, Audio, find_pauses, resample, to_pcm16

MODES = ("auto", "words", "phones")
#: Detected speech at least this long (s) that no recognised word covers goes to the phone loop.
UNCOVERED_SPEECH = 0.25
#: Word recognition: pocketsphinx's defaults with the bundled model (language model
#: ``en-us.lm.bin``, the CMU dictionary, batch CMN from the model's ``feat.params``) without
#: the second (flat-lexicon) pass: on the espeak-mbrola development sentences it made the
#: visemes no better (61.8 % of frames agreeing with the exact ones with it, 63.9 % without;
#: ``benchmarks/bench_audio_only.py --dev --mode words [--word-option fwdflat=yes]``) and costs
#: time. Wider beams (beam 1e-80, wbeam 1e-60, pbeam 1e-80: 59.3 %, twice the time) and other
#: language-model weights (lw 4: 59.3 %, lw 10: 51.4 %) did worse there.
WORD_OPTIONS: dict = dict(loglevel="FATAL", fwdflat=False)
#: Phone-loop settings of the CMUSphinx phoneme-recognition tutorial.
PHONE_LOOP_OPTIONS = dict(lm=None, loglevel="FATAL", beam=1e-20, pbeam=1e-20, lw=2.0)


@dataclass
class RecognitionResult:
    """``track``: the phones (and recognised words); ``text``: the recognised words as a
    transcript; ``path``: ``"words"``, ``"phones"`` or ``"words+phones"``; ``phone_loop_spans``:
    (start, end) s where the phone loop's phones were used; ``warnings``; ``seconds``: wall time
    (worker start included); ``fits``: per utterance of the word path (start, end, score per
    frame, words)."""

    track: PhonemeTrack
    text: str
    path: str
    phone_loop_spans: list[tuple[float, float]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    fits: list[tuple[float, float, float, str]] = field(default_factory=list)
    reason: str = ""

    @property
    def real_time_factor(self) -> float:
        return self.seconds / max(self.track.end, 1e-9)

    @property
    def phone_loop_seconds(self) -> float:
        return sum(e - s for s, e in self.phone_loop_spans)

    def describe(self) -> str:
        """One line: which path was taken and why."""
        if self.path == "phones":
            return f"audio only: phones recognised directly by pocketsphinx's phone loop ({self.reason})"
        line = ("audio only: words recognised by pocketsphinx (bundled en-us model), then "
                "aligned")
        if self.path == "words+phones":
            line += (f"; the phone loop's phones in {len(self.phone_loop_spans)} unsure "
                     f"stretch{'es' if len(self.phone_loop_spans) != 1 else ''} "
                     f"({self.phone_loop_seconds:.1f} s of {self.track.end:.1f} s: {self.reason})")
        return line


# ------------------------------------------------------------------------------ worker side
def _chunks(dur: float, pauses: list[tuple[float, float]], window: float) -> list[tuple[float, float]]:
    """[0, dur] cut into pieces of at most ``window`` s, each cut in the middle of a pause when
    there is one in the second half of the piece."""
    out, t0 = [], 0.0
    while dur - t0 > window:
        mids = [0.5 * (a + b) for a, b in pauses if t0 + 0.5 * window < 0.5 * (a + b) < t0 + window]
        cut = mids[-1] if mids else t0 + window
        out.append((t0, cut))
        t0 = cut
    out.append((t0, dur))
    return out


def _decode_segments(d, pcm: np.ndarray, offset: float) -> list[tuple[str, float, float]]:
    d.start_utt()
    d.process_raw(pcm.tobytes(), full_utt=True)
    d.end_utt()
    if d.hyp() is None:
        return []
    return [(re.sub(r"\(\d+\)$", "", s.word), offset + s.start_frame / FRAME_RATE,
             offset + (s.end_frame + 1) / FRAME_RATE) for s in d.seg()]


def _recognise_in_process(pcm: np.ndarray, mode: str, window: float, send,
                          word_options: dict | None = None) -> dict:
    from pocketsphinx import Decoder

    dur = len(pcm) / ALIGN_RATE
    pauses = find_pauses(pcm.astype(np.float32) / 32768.0, ALIGN_RATE, min_pause=0.2)
    chunks = _chunks(dur, pauses, window)
    options = {**WORD_OPTIONS, **(word_options or {})}
    words_dec = Decoder(samprate=ALIGN_RATE, **options) if mode != "phones" else None
    phones_dec = None
    if mode != "words":
        phones_dec = Decoder(samprate=ALIGN_RATE, allphone=str(_model_dir() / "en-us-phone.lm.bin"),
                             **PHONE_LOOP_OPTIONS)
    words: list[tuple[str, float, float]] = []
    loop: list[tuple[str, float, float]] = []
    share = 0.5 if mode != "phones" else 1.0
    for k, (a, b) in enumerate(chunks):
        piece = pcm[int(a * ALIGN_RATE):int(b * ALIGN_RATE)]
        if words_dec is not None:
            words += [x for x in _decode_segments(words_dec, piece, a) if not _is_filler(x[0])]
        if phones_dec is not None:
            loop += [(lab if lab in ARPABET else SILENCE, s, e)
                     for lab, s, e in _decode_segments(phones_dec, piece, a)]
        send(("progress", share * (k + 1) / len(chunks), f"recognising {b:.0f}/{dur:.0f} s"))
    out = {"duration": dur, "pauses": pauses, "loop": loop, "words": words, "aligned": None,
           "align_error": None}
    if mode == "phones" or not words:
        return out

    def send_aligned(msg):
        if msg[0] == "progress":
            msg = ("progress", 0.5 + 0.5 * msg[1], "aligning: " + msg[2])
        send(msg)

    try:
        out["aligned"] = _align_in_process(pcm, [w for w, _, _ in words], {}, window,
                                           send_aligned)
    except AlignmentError as err:
        if mode == "words":
            raise
        out["align_error"] = str(err)
    return out


def _worker_main(conn, pcm_file, mode, window, word_options=None):
    send_outcome(conn, "recogniser", lambda: _recognise_in_process(
        np.load(pcm_file), mode, window, conn.send, word_options))


# ------------------------------------------------------------------------------ caller side


def _runs(mask: np.ndarray) -> list[tuple[float, float]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(a / FRAME_RATE, b / FRAME_RATE) for a, b in edges.reshape(-1, 2)]


def _unsure_spans(aligned: dict, dur: float) -> tuple[list[tuple[float, float]], list[str]]:
    """Where the word path is unsure: poorly fitting utterances, and long enough detected speech
    outside every aligned word. Returns merged (start, end) spans and the reasons."""
    n = int(round(dur * FRAME_RATE))
    unsure = np.zeros(n, bool)
    poor = [(s, e) for s, e, fit, _ in aligned["fits"] if fit < POOR_UTTERANCE_FIT]
    for s, e in poor:
        unsure[int(round(s * FRAME_RATE)):int(round(e * FRAME_RATE))] = True
    covered = np.zeros(n, bool)
    for _, s, e in aligned["words"]:
        covered[max(0, int((s - 0.05) * FRAME_RATE)):int(np.ceil((e + 0.05) * FRAME_RATE))] = True
    loose = [(a, b) for a, b in _runs(speech_frames(aligned["pauses"], dur) & ~covered)
             if b - a >= UNCOVERED_SPEECH]
    for a, b in loose:
        unsure[int(round(a * FRAME_RATE)):int(round(b * FRAME_RATE))] = True
    reasons = []
    if poor:
        reasons.append(f"{len(poor)} utterance{'s' if len(poor) != 1 else ''} fitting the "
                       f"recognised words poorly")
    if loose:
        reasons.append(f"{len(loose)} stretch{'es' if len(loose) != 1 else ''} of speech "
                       f"without a recognised word")
    return _runs(unsure), reasons


def _splice(word_phones, loop_phones, spans):
    """The word path's phones with the phone loop's inside ``spans`` (cut at the span edges)."""
    out = []
    for lab, s, e in word_phones:
        pieces = [(s, e)]
        for a, b in spans:
            nxt = []
            for ps, pe in pieces:
                if pe <= a or ps >= b:
                    nxt.append((ps, pe))
                    continue
                if ps < a:
                    nxt.append((ps, a))
                if pe > b:
                    nxt.append((b, pe))
            pieces = nxt
        out += [(lab, ps, pe) for ps, pe in pieces if pe - ps > 1e-4]
    for a, b in spans:
        out += [(lab, max(s, a), min(e, b)) for lab, s, e in loop_phones
                if min(e, b) - max(s, a) > 1e-4]
    return sorted(out, key=lambda x: x[1])


def recognise(audio: Audio, *, mode: str = "auto", progress: ProgressFn | None = None,
              window: float = 30.0, timeout: float | None = None,
              word_options: dict | None = None) -> RecognitionResult:
    """Phonemes of ``audio`` (any rate) without a transcript; see the module's docstring.
    ``word_options``: pocketsphinx settings over :data:`WORD_OPTIONS` (for measurements).

    Raises :class:`AlignmentError` when the recogniser crashed or (``mode="words"``) found no
    words or could not align them, :class:`app.errors.Cancelled` when ``progress`` raises it.
    """
    if mode not in MODES:
        raise UserError(f"unknown recognition mode {mode!r}; use one of {', '.join(MODES)}")
    t_start = time.perf_counter()
    samples = resample(audio.samples, audio.rate, ALIGN_RATE)
    report(progress, 0.0, "recognising")
    pcm = to_pcm16(samples)
    with tempfile.TemporaryDirectory(prefix="viseme-recognise-") as tmp:
        pcm_file = str(Path(tmp) / "speech.npy")
        np.save(pcm_file, pcm)
        try:
            res = run_in_worker(_worker_main, (pcm_file, mode, window, word_options),
                                progress=progress,
                                timeout=timeout, t_start=t_start)
        except AlignmentError as err:
            if audio.path is None:
                raise
            raise AlignmentError(f"{audio.path}: {err}") from err
    dur = res["duration"]
    src = f"pocketsphinx-recognised:{audio.path}" if audio.path else "pocketsphinx-recognised"
    warnings = list(audio.warnings)
    words = res["words"]
    text = " ".join(w for w, _, _ in words)
    aligned = res["aligned"]
    if aligned is None:
        if mode == "words":
            raise AlignmentError(f"{audio.path or 'the audio'}: no words recognised; is it "
                                 f"English speech? (the phone loop, --recognition phones, needs "
                                 f"no words)")
        reason = ("phone loop asked for" if mode == "phones" else "no words recognised"
                  if not words else f"the recognised words did not align: {res['align_error']}")
        if not any(lab != SILENCE for lab, _, _ in res["loop"]):
            raise AlignmentError(f"{audio.path or 'the audio'}: neither words nor phones "
                                 f"recognised: is there speech in it?")
        track = _tidy(res["loop"], [], dur, src)
        spans = [(0.0, dur)]
        return RecognitionResult(track, text, "phones", spans, warnings,
                                 time.perf_counter() - t_start, [], reason)
    warnings += aligned["warnings"]
    phones = aligned["phones"]
    spans, reasons = ([], []) if mode == "words" else _unsure_spans(aligned, dur)
    if spans:
        phones = _splice(phones, res["loop"], spans)
    track = _tidy(phones, aligned["words"], dur, src)
    report(progress, 1.0, "recognised")
    return RecognitionResult(track, text, "words+phones" if spans else "words", spans, warnings,
                             time.perf_counter() - t_start,
                             [tuple(f) for f in aligned["fits"]], "; ".join(reasons))


__all__ = ["MODES", "RecognitionResult", "recognise"]
