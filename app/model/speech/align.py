"""Speech to a phoneme track: forced alignment with pocketsphinx, speech synthesis with espeak-ng.

``align(audio, transcript)`` runs pocketsphinx (its bundled US English model) in a worker process,
so that a crash in the native library cannot take the caller (the GUI with unsaved work) down.

How an alignment runs (each step answers one of the known failure modes of pocketsphinx 5.1):

1. The transcript is normalised (annotations such as ``[noise]`` or ``<laugh>`` dropped, case
   folded) and checked: a transcript in another script is rejected with the offending word.
2. Words missing from the pocketsphinx dictionary get pronunciations from espeak-ng's phonemiser
   (``espeak-ng -x``, mnemonics mapped to ARPAbet by ``resources/speech/espeak_arpabet.tsv``);
   they are reported to the user. A pronunciation is validated before ``add_word`` (an empty one
   crashes the native library).
3. Word pass, in windows: the audio is decoded window by window (``window`` s). Each window is
   aligned against a grammar that starts at the next unaligned word and may end after any word;
   only the words before the last *pause* in the window's first three quarters are kept (pauses
   come from voice-activity detection on the audio, :func:`app.model.speech.signal.find_pauses`), and the
   next window starts in that pause. The last window must take all remaining words.
4. Phone pass, per utterance: the words are grouped into utterances at the detected pauses that
   fall between words, and each utterance is aligned again at phone level (``set_alignment``).
   An utterance whose phone pass fails falls back on its word times with its phones spread
   evenly, with a warning.

``synthesize(text, wav)`` speaks a text with espeak-ng; :func:`app.io.speech_input.text_to_track` aligns that WAV.
"""

from __future__ import annotations

import multiprocessing as mp
import re
import shutil
import subprocess
import tempfile
import time
import unicodedata
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError
from app.model.common.progress import ProgressFn, report
from app.model.speech.phonemes import (
    ARPABET,
    SILENCE,
    Phone,
    PhonemeTrack,
    UnknownPhone,
    Word,
    espeak_label,
)
from app.model.speech.signal import ALIGN_RATE, Audio, find_pauses, resample, to_pcm16

FRAME_RATE = 100  # pocketsphinx frames per second
#: Wide beams: the default ones lose the path on long utterances ("Final result does not match
#: the grammar"); bestpath=False: the lattice pass yields segmentations the state aligner rejects.
DECODER_OPTIONS = dict(lm=None, loglevel="FATAL", bestpath=False, beam=1e-200, wbeam=1e-150, pbeam=1e-200,
                       maxhmmpf=-1)


#: Warning thresholds on the phone alignment's acoustic score per frame (see AlignResult.fits).
POOR_UTTERANCE_FIT = -50.0
POOR_MEAN_FIT = -38.0
#: Below this mean score per frame the transcript is taken to be for other audio: an error unless
#: ``strict=False`` (correct transcripts measured -12 to -27 here, transcripts of other speech
#: of similar length -43 to -89).
MISMATCH_MEAN_FIT = -60.0
#: Detected speech outside every aligned word: a warning above this share of the speech ...
UNCOVERED_WARN = 0.15
#: ... and an error (unless ``strict=False``) above this one (correct transcripts left 0-10 %
#: uncovered here; a one-sentence transcript for a 26 s recording 50-66 %).
UNCOVERED_ERROR = 0.4


class AlignmentError(UserError):
    """The audio and the transcript could not be aligned (or the aligner crashed)."""


@dataclass
class AlignResult:
    """``track``: the aligned phones and words; ``oov``: word -> ARPAbet phones that espeak-ng
    supplied; ``warnings``: things the user should know; ``seconds``: wall time of the alignment;
    ``utterances``: (start, end) s of the utterances of the phone pass."""

    track: PhonemeTrack
    oov: dict[str, list[str]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    utterances: list[tuple[float, float]] = field(default_factory=list)
    #: per utterance: (start, end, acoustic score per frame of the phone alignment, words).
    #: Scores are relative to the best model per frame (0 = perfect); correct transcripts
    #: measured -7 to -45 per utterance here, wrong ones -27 to -76.
    fits: list[tuple[float, float, float, str]] = field(default_factory=list)
    #: wall time of the decoding inside the worker (without process start and model loading)
    worker_seconds: float = 0.0

    @property
    def mean_fit(self) -> float:
        """Duration-weighted mean of the utterance scores per frame."""
        total = sum(e - s for s, e, _, _ in self.fits)
        return sum((e - s) * f for s, e, f, _ in self.fits) / total if total else float("nan")

    @property
    def real_time_factor(self) -> float:
        return self.seconds / max(self.track.end, 1e-9)


# ------------------------------------------------------------------------------ transcript
_ANNOTATION = re.compile(r"\[[^\]]*\]|<[^>]*>|\{[^}]*\}|\([^)]*\)")


def _script_of(ch: str) -> str:
    try:
        return unicodedata.name(ch).split()[0]
    except ValueError:
        return "UNKNOWN"


def normalize_transcript(text: str, path: str | Path | None = None) -> list[str]:
    """Words of a transcript, lower case, ready for the dictionary.

    Drops annotations in brackets (``[noise]``, ``<laugh>``, ``{breath}``, ``(cough)``), splits
    at spaces, hyphens and punctuation (apostrophes inside words stay). A token with digits stays
    whole with its inner signs (``$42.50``, ``3/4/2021``, ``9:30``): espeak-ng pronounces it as one
    word the way it reads it aloud (stripping the signs turned "$42.50" into "4250", "four
    thousand ...", and text input then failed to align). Raises :class:`InputFileError` (or
    :class:`UserError` without ``path``) for an empty transcript and for letters of another
    script than Latin, naming the word and the line.
    """
    words: list[str] = []
    for lineno, line in enumerate(text.splitlines() or [""], start=1):
        clean = _ANNOTATION.sub(" ", line)
        raws = []
        for chunk in clean.split():
            raws += [chunk] if re.search(r"\d", chunk) else re.split(r"[\-–—/]+", chunk)
        for raw in raws:
            token = raw.strip(".,;:!?\"“”‘’'`()*_…").lower().replace("’", "'")
            if re.search(r"\d", token):
                token = re.sub(r"[^\w'$£€%.,/:+&-]", "", token).lstrip("+")
                if token:
                    words.append(token)
                continue
            if not token:
                continue
            foreign = [ch for ch in token if ch.isalpha() and _script_of(ch) != "LATIN"]
            if foreign:
                name = _script_of(foreign[0])
                script = {"CJK": "CJK (Chinese/Japanese)", "HANGUL": "Hangul (Korean)"}.get(
                    name, name.title())
                problem = (f"transcript word {raw!r} is in {script} script; the aligner's model "
                           f"is English: give the transcript in English (Latin letters)")
                if path is not None:
                    raise InputFileError(path, problem, line=lineno)
                raise UserError(problem)
            token = re.sub(r"[^\w']", "", token)
            if token.strip("'"):
                words.append(token.strip("'"))
    if not words:
        where = f"{path}: " if path is not None else ""
        raise UserError(f"{where}the transcript has no words: write the words spoken in the "
                        f"audio")
    return words


# ------------------------------------------------------------------------------ pronunciations
def espeak_available() -> bool:
    return shutil.which("espeak-ng") is not None


def _need_espeak() -> str:
    exe = shutil.which("espeak-ng")
    if exe is None:
        raise UserError("espeak-ng is not installed (apt-get install espeak-ng); it is needed "
                        "for words missing from the dictionary and for text input")
    return exe


def _model_dir() -> Path:
    import pocketsphinx

    return Path(pocketsphinx.get_model_path()) / "en-us"


@lru_cache(maxsize=1)
def dictionary_words() -> frozenset[str]:
    """The words of pocketsphinx's bundled dictionary (alternates ``word(2)`` folded)."""
    words = set()
    with open(_model_dir() / "cmudict-en-us.dict", encoding="utf-8", errors="replace") as fh:
        for line in fh:
            head = line.split(" ", 1)[0]
            words.add(re.sub(r"\(\d+\)$", "", head))
    return frozenset(words)


def phonemise(words: list[str], voice: str = "en-us") -> dict[str, list[str]]:
    """ARPAbet pronunciations of ``words`` from espeak-ng's phonemiser (``-x`` mnemonics).

    Raises :class:`UserError` for a word espeak-ng gives no phones for, or with mnemonics the
    table does not know (never returns an empty pronunciation).
    """
    if not words:
        return {}
    exe = _need_espeak()
    out = subprocess.run([exe, "-v", voice, "-q", "-x", "--sep= "], input="\n".join(words) + "\n",
                         capture_output=True, text=True, timeout=60)
    if out.returncode != 0:
        raise UserError(f"espeak-ng failed: {out.stderr.strip()[:200]}")
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    if len(lines) != len(words):  # keep the pairing certain: phonemise word by word
        lines = []
        for w in words:
            one = subprocess.run([exe, "-v", voice, "-q", "-x", "--sep= ", w],
                                 capture_output=True, text=True, timeout=60)
            lines.append(one.stdout.strip())
    prons: dict[str, list[str]] = {}
    for w, line in zip(words, lines):
        phones: list[str] = []
        for tok in line.split():
            mapped = espeak_label(tok)
            if mapped is None:
                raise UserError(f"espeak-ng pronounced {w!r} as {line.strip()!r}: mnemonic "
                                f"{tok!r} is not in resources/speech/espeak_arpabet.tsv")
            phones.extend(p for p in mapped if p != SILENCE)
        if not phones:
            raise UserError(f"no pronunciation for the word {w!r} (espeak-ng gave none); "
                            f"spell it out in the transcript")
        prons[w] = phones
    return prons


def _valid_pron(phones: list[str]) -> bool:
    return bool(phones) and all(p in ARPABET for p in phones)


# ------------------------------------------------------------------------------ the worker side
def _decoder(extra: dict[str, list[str]], noise_dict: str):
    from pocketsphinx import Decoder

    d = Decoder(samprate=ALIGN_RATE, fdict=noise_dict, **DECODER_OPTIONS)
    items = list(extra.items())
    for i, (w, phones) in enumerate(items):
        if not _valid_pron(phones) or not w.strip():  # an empty pronunciation segfaults
            raise AlignmentError(f"invalid pronunciation for {w!r}: {phones}")
        d.add_word(w, " ".join(phones), update=(i == len(items) - 1))
    return d


def _decode(d, pcm: np.ndarray) -> None:
    d.start_utt()
    d.process_raw(pcm.tobytes(), full_utt=True)
    d.end_utt()


def _segments(d) -> list[tuple[str, float, float]] | None:
    """The current word segmentation: (word without alternate tag, start, end) in seconds."""
    if d.hyp() is None:
        return None
    out = []
    for s in d.seg():
        w = re.sub(r"\(\d+\)$", "", s.word)
        out.append((w, s.start_frame / FRAME_RATE, (s.end_frame + 1) / FRAME_RATE))
    return out


def _is_filler(w: str) -> bool:
    """Silence, noise, and the grammar's epsilon transitions (reported as "(NULL)")."""
    return w.startswith(("<", "[", "+", "(")) or w == ""


def _word_pass_window(d, pcm, words, first, last_window, name):
    """Align ``pcm`` against words[first:...]; returns the segmentation or None."""
    try:
        if last_window:
            d.set_align_text(" ".join(words[first:]))
        else:
            ws = words[first:first + max(8, int(len(pcm) / ALIGN_RATE * 7) + 8)]
            final = len(ws) + 1
            trans = []
            for j, w in enumerate(ws):
                trans.append((j, j + 1, 0.9, w))
                if j > 0:
                    trans.append((j, final, 0.1))
            trans.append((len(ws), final, 1.0))
            fsg = d.create_fsg(name, 0, final, trans)
            d.add_fsg(name, fsg)
            d.activate_search(name)
        _decode(d, pcm)
        return _segments(d)
    except RuntimeError:
        return None
    finally:
        if not last_window:  # drop the window's grammar: hour-long recordings make hundreds
            try:
                d.activate_search()
                d.remove_search(name)
            except (KeyError, RuntimeError):
                pass


def _phone_pass(d, pcm, words):
    """Two-pass alignment of one utterance: [(phone, start, end)] s relative to pcm, or None."""
    try:
        d.set_align_text(" ".join(words))
        _decode(d, pcm)
        if d.hyp() is None:
            return None
        d.set_alignment()
        _decode(d, pcm)
        al = d.get_alignment()
    except RuntimeError:
        return None
    if al is None:
        return None
    out = []
    score = frames = 0
    for p in al.phones():
        lab = p.name if p.name in ARPABET else SILENCE
        out.append((lab, p.start / FRAME_RATE, (p.start + p.duration) / FRAME_RATE))
        score += p.score
        frames += p.duration
    if not out:
        return None
    return out, score / max(frames, 1)


def _align_in_process(pcm: np.ndarray, words: list[str], extra: dict[str, list[str]],
                      window: float, send) -> dict:
    dur = len(pcm) / ALIGN_RATE
    warnings: list[str] = []
    with tempfile.NamedTemporaryFile("w", suffix=".dict", delete=False) as fh:
        fh.write("<s> SIL\n</s> SIL\n<sil> SIL\n")
        noise_dict = fh.name
    try:
        d = _decoder(extra, noise_dict)
        pauses = find_pauses(pcm.astype(np.float32) / 32768.0, ALIGN_RATE, min_pause=0.2)
        # ---- word pass
        aligned: list[tuple[str, float, float]] = []   # (word, start, end) absolute seconds
        t0, wi, k = 0.0, 0, 0
        while wi < len(words):
            last = t0 + window * 1.33 >= dur
            t1 = dur if last else t0 + window
            seg = _word_pass_window(d, pcm[int(t0 * ALIGN_RATE):int(t1 * ALIGN_RATE)], words, wi,
                                    last, f"w{k}")
            k += 1
            if seg is None:
                if last:
                    raise AlignmentError(
                        f"the audio does not match the transcript after {t0:.1f} s (word "
                        f"{wi + 1} {words[wi]!r}): check that the transcript is complete, in "
                        f"order and for this recording")
                window *= 1.5  # a longer window: more context for the grammar
                continue
            seg = [(w, s + t0, e + t0) for w, s, e in seg]
            spoken = [x for x in seg if not _is_filler(x[0])]
            if last:
                aligned.extend(spoken)
                break
            # keep words up to the last detected pause in the first 3/4 of the window that lies
            # between two words of this window's answer
            limit = t0 + 0.75 * (t1 - t0)
            cut = None
            for a, b in pauses:
                mid = 0.5 * (a + b)
                if not (t0 < mid < limit):
                    continue
                before = [x for x in spoken if x[2] <= mid + 0.02]
                inside = [x for x in spoken if x[1] < mid - 0.02 and x[2] > mid + 0.02]
                if before and not inside:
                    cut = (mid, len(before))
            if cut is None:  # no pause: cut after the last word ending before the limit
                before = [x for x in spoken if x[2] <= limit]
                if not before:
                    window *= 1.5
                    continue
                cut = (before[-1][2], len(before))
            aligned.extend(spoken[:cut[1]])
            wi += cut[1]
            t0 = cut[0]
            send(("progress", 0.5 * min(1.0, t0 / dur), f"word pass {t0:.0f}/{dur:.0f} s"))
        got_words = [w for w, _, _ in aligned]
        if got_words != list(words):
            raise AlignmentError(f"the word pass returned {len(got_words)} words for "
                                 f"{len(words)} in the transcript; try a longer window")
        # ---- phone pass, per utterance
        cuts = [0.0]
        for a, b in pauses:
            mid = 0.5 * (a + b)
            if b - a >= 0.3 and not any(s < mid - 0.02 and e > mid + 0.02 for _, s, e in aligned):
                cuts.append(mid)
        cuts.append(dur)
        groups: list[tuple[float, float, list[tuple[str, float, float]]]] = []
        for a, b in zip(cuts[:-1], cuts[1:]):
            ws = [x for x in aligned if a <= 0.5 * (x[1] + x[2]) < b]
            if ws:
                groups.append((a, b, ws))
        phones: list[tuple[str, float, float]] = []
        utterances = []
        fits: list[tuple[float, float, float, str]] = []   # (start, end, score/frame, words)
        for gi, (a, b, ws) in enumerate(groups):
            ua = max(a, ws[0][1] - 0.15)
            ub = min(b, ws[-1][2] + 0.15)
            got = None
            for lo, hi in ((ua, ub), (a, b)):
                got = _phone_pass(d, pcm[int(lo * ALIGN_RATE):int(hi * ALIGN_RATE)],
                                  [w for w, _, _ in ws])
                if got is not None:
                    got, fit = got
                    got = [(lab, s + lo, e + lo) for lab, s, e in got]
                    fits.append((got[0][1], got[-1][2], fit, " ".join(w for w, _, _ in ws)))
                    break
            if got is None:
                warnings.append(f"phone pass failed for {ws[0][1]:.2f}-{ws[-1][2]:.2f} s "
                                f"({' '.join(w for w, _, _ in ws)[:60]}); phones spread evenly "
                                f"within the word times")
                got = []
                for w, s, e in ws:
                    pron = (d.lookup_word(w) or "").split() or ["AH"]
                    step = (e - s) / len(pron)
                    got += [(p, s + i * step, s + (i + 1) * step) for i, p in enumerate(pron)]
            utterances.append((got[0][1], got[-1][2]))
            phones.extend(got)
            send(("progress", 0.5 + 0.5 * (gi + 1) / len(groups), f"phone pass {gi + 1}/"
                  f"{len(groups)}"))
        return {"phones": phones, "words": aligned, "warnings": warnings,
                "utterances": utterances, "duration": dur, "fits": fits, "pauses": pauses}
    finally:
        Path(noise_dict).unlink(missing_ok=True)


def send_outcome(conn, what: str, compute) -> None:
    """In a worker: send ``("result", compute())``, or ``("error", message)`` for any exception
    (``what`` names the failing part), then close the pipe."""
    try:
        conn.send(("result", compute()))
    except UserError as err:
        conn.send(("error", str(err)))
    except Exception as err:  # noqa: BLE001 - everything must reach the parent as a message
        conn.send(("error", f"{what} failed: {type(err).__name__}: {err}"))
    finally:
        conn.close()


def _worker_main(conn, pcm_file, words, extra, window):
    """Entry point of the worker process: sends ("progress", f, msg) ... then ("result", dict)
    or ("error", message). ``pcm_file``: .npy of int16 16 kHz samples (a file, so that starting
    the process never blocks on a large argument)."""

    def compute():
        t0 = time.perf_counter()
        res = _align_in_process(np.load(pcm_file), words, extra, window, conn.send)
        res["worker_seconds"] = time.perf_counter() - t0
        return res

    send_outcome(conn, "aligner", compute)


# ------------------------------------------------------------------------------ the caller side
def _tidy(phones, words, dur, source) -> PhonemeTrack:
    """Make the worker's phones a valid contiguous track from 0 to the end of the audio."""
    out: list[Phone] = []
    t = 0.0
    for lab, s, e in sorted(phones, key=lambda x: x[1]):
        s = max(s, t)
        e = min(e, dur)
        if e - s < 1e-4:
            continue
        if s > t + 1e-6:
            if out and out[-1].label == SILENCE:   # a gap after a silence extends it
                out[-1] = Phone(SILENCE, out[-1].start, s)
            else:
                out.append(Phone(SILENCE, t, s))
        if lab == SILENCE and out and out[-1].label == SILENCE:
            out[-1] = Phone(SILENCE, out[-1].start, e)
        else:
            out.append(Phone(lab, s, e))
        t = e
    if dur > t + 1e-3:
        if out and out[-1].label == SILENCE:
            out[-1] = Phone(SILENCE, out[-1].start, dur)
        else:
            out.append(Phone(SILENCE, t, dur))
    ws, tw = [], 0.0
    for w, s, e in words:
        s = max(s, tw)
        if e - s > 1e-4:
            ws.append(Word(w, s, e))
            tw = e
    return PhonemeTrack(out, words=ws, source=source)


def run_in_worker(target, args: tuple, *, progress: ProgressFn | None = None,
                  timeout: float | None = None, t_start: float | None = None):
    """Run ``target(conn, *args)`` in a fresh (spawned) process and return its result.

    The target sends ``("progress", fraction, message)`` messages, then ``("result", value)`` or
    ``("error", message)``. A crash of the process (a segfault in native code) becomes an
    :class:`AlignmentError`; ``progress`` raising :class:`app.errors.Cancelled` stops the process.
    """
    t_start = time.perf_counter() if t_start is None else t_start
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=target, args=(child, *args), daemon=True)
    proc.start()
    child.close()
    result, done = None, False
    try:
        while True:
            if parent.poll(0.05):
                try:
                    kind, *payload = parent.recv()
                except EOFError:
                    break
                if kind == "progress":
                    report(progress, 0.05 + 0.95 * payload[0], payload[1])
                elif kind == "result":
                    result, done = payload[0], True
                    break
                else:
                    raise AlignmentError(payload[0])
            elif not proc.is_alive():
                if parent.poll(0):
                    continue
                break
            if timeout is not None and time.perf_counter() - t_start > timeout:
                raise AlignmentError(f"alignment took longer than {timeout:.0f} s; stopped")
    finally:
        if proc.is_alive() and not done:
            proc.terminate()
        proc.join(5)
        parent.close()
    if not done:
        raise AlignmentError(f"the aligner process crashed (exit code {proc.exitcode}); your "
                             f"work is safe: check the audio and the transcript and try again")
    return result


def align(audio: Audio, transcript: str, *, transcript_path: str | Path | None = None,
          progress: ProgressFn | None = None, window: float = 30.0,
          timeout: float | None = None, strict: bool = True,
          check_match: bool = True) -> AlignResult:
    """Force-align ``audio`` (any rate, resampled to 16 kHz) to ``transcript``.

    Returns an :class:`AlignResult`. Raises :class:`AlignmentError` when the audio does not
    match the transcript or the aligner crashed, :class:`InputFileError` for a bad transcript,
    :class:`app.errors.Cancelled` when ``progress`` raises it (the worker is stopped).
    ``strict=False`` turns the mismatch checks after alignment (much of the speech outside
    every word, a very poor acoustic fit) from errors into warnings; ``check_match=False``
    skips them (speech synthesised from the very transcript cannot be for other words).
    """
    t_start = time.perf_counter()
    words = normalize_transcript(transcript, transcript_path)
    samples = resample(audio.samples, audio.rate, ALIGN_RATE)
    report(progress, 0.0, "pronunciations")
    known = dictionary_words()
    missing = sorted({w for w in words if w not in known})
    try:
        oov = phonemise(missing) if missing else {}
    except UserError as err:
        if transcript_path is None:
            raise
        raise InputFileError(transcript_path, str(err)) from err
    warnings = list(audio.warnings)
    if oov:
        warnings.append("not in the dictionary, pronounced by espeak-ng: " + ", ".join(
            f"{w} [{' '.join(p)}]" for w, p in oov.items()))
    speech_s = len(samples) / ALIGN_RATE
    if len(words) > speech_s * 8 + 5:
        problem = (f"the transcript has {len(words)} words for {speech_s:.1f} s of audio: it does "
                   f"not belong to this recording; give the transcript of this audio")
        if transcript_path is not None:
            raise InputFileError(transcript_path, problem)
        raise AlignmentError(problem)
    pcm = to_pcm16(samples)
    with tempfile.TemporaryDirectory(prefix="viseme-align-") as tmp:
        pcm_file = str(Path(tmp) / "speech.npy")
        np.save(pcm_file, pcm)
        try:
            result = run_in_worker(_worker_main, (pcm_file, words, oov, window),
                                   progress=progress, timeout=timeout, t_start=t_start)
        except AlignmentError as err:   # name the recording: times in the message are on it
            if audio.path is None:
                raise
            raise AlignmentError(f"{audio.path}: {err}") from err
    src = str(audio.path) if audio.path else "audio"
    track = _tidy(result["phones"], result["words"], result["duration"], f"pocketsphinx:{src}")
    warnings.extend(result["warnings"])
    report(progress, 1.0, "aligned")
    res = AlignResult(track, oov, warnings, time.perf_counter() - t_start, result["utterances"],
                      [tuple(f) for f in result["fits"]], result.get("worker_seconds", 0.0))
    if check_match:
        _check_match(res, result, transcript_path, strict)
    return res


def _check_match(res: AlignResult, result: dict, transcript_path, strict: bool) -> None:
    """Warnings (or, if ``strict``, errors) when the audio does not look like the transcript."""
    warnings, track = res.warnings, res.track
    for s, e, fit, text in res.fits:
        if fit < POOR_UTTERANCE_FIT:
            warnings.append(f"{s:.2f}-{e:.2f} s fits the transcript poorly (score {fit:.0f}/frame):"
                            f" check the words '{text[:50]}' against the audio")
    where = f"{transcript_path}: " if transcript_path is not None else ""
    hint = " (--allow-mismatch keeps the alignment anyway)"
    if res.mean_fit < MISMATCH_MEAN_FIT and strict:
        raise AlignmentError(f"{where}the audio does not match the transcript (acoustic score "
                             f"{res.mean_fit:.0f}/frame, correct transcripts score about -7 to "
                             f"-30): give the transcript of this recording{hint}")
    if res.mean_fit < POOR_MEAN_FIT:
        warnings.append(f"the audio fits the transcript poorly overall (score {res.mean_fit:.0f}/"
                        f"frame; correct transcripts score about -7 to -30): is it the right "
                        f"transcript?")
    share, total, longest = uncovered_speech(result.get("pauses", []), track.words,
                                             result["duration"])
    if total > 0 and share > UNCOVERED_WARN and share * total > 1.0:
        a, b = longest
        msg = (f"{100 * share:.0f}% of the {total:.1f} s of speech in the audio lies outside "
               f"every transcript word (longest stretch {a:.2f}-{b:.2f} s): the transcript is "
               f"incomplete or not for this recording")
        if share > UNCOVERED_ERROR and strict:
            raise AlignmentError(f"{where}the audio does not match the transcript: {msg}; "
                                 f"complete the transcript or trim the audio to it{hint}")
        warnings.append(msg)


def speech_frames(pauses: list[tuple[float, float]], duration: float) -> np.ndarray:
    """(n,) bool per 10 ms frame of ``[0, duration]``: True outside the ``pauses``."""
    speech = np.ones(int(round(duration * FRAME_RATE)), bool)
    for a, b in pauses:
        speech[max(0, int(round(a * FRAME_RATE))):max(0, int(round(b * FRAME_RATE)))] = False
    return speech


def uncovered_speech(pauses: list[tuple[float, float]], words: list[Word], duration: float,
                     pad: float = 0.05) -> tuple[float, float, tuple[float, float]]:
    """How much detected speech no word covers.

    ``pauses``: (start, end) s from :func:`app.model.speech.signal.find_pauses`; speech is the rest of
    ``[0, duration]``. A word covers its interval widened by ``pad`` s. Returns (share of the
    speech time not covered, speech time s, (start, end) s of the longest uncovered stretch).
    """
    n = int(round(duration * FRAME_RATE))
    if n <= 0:
        return 0.0, 0.0, (0.0, 0.0)
    speech = speech_frames(pauses, duration)
    covered = np.zeros(n, bool)
    for w in words:
        covered[max(0, int((w.start - pad) * FRAME_RATE)):max(0, int(np.ceil((w.end + pad)
                                                                              * FRAME_RATE)))] = True
    loose = speech & ~covered
    total = float(speech.sum()) / FRAME_RATE
    if not loose.any():
        return 0.0, total, (0.0, 0.0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], loose.astype(np.int8), [0]])))
    runs = edges.reshape(-1, 2)
    k = int(np.argmax(runs[:, 1] - runs[:, 0]))
    longest = (runs[k, 0] / FRAME_RATE, runs[k, 1] / FRAME_RATE)
    return float(loose.sum()) / FRAME_RATE / max(total, 1e-9), total, longest


# ------------------------------------------------------------------------------ text input
def synthesize(text: str, wav_path: str | Path, *, voice: str = "en-us", speed: int = 160
               ) -> Path:
    """Speak ``text`` with espeak-ng into ``wav_path`` (espeak's own rate, mono)."""
    exe = _need_espeak()
    normalize_transcript(text)  # reject empty or foreign-script text before speaking it
    wav_path = Path(wav_path)
    wav_path.parent.mkdir(parents=True, exist_ok=True)
    out = subprocess.run([exe, "-v", voice, "-s", str(int(speed)), "-w", str(wav_path)],
                         input=text, capture_output=True, text=True, timeout=300)
    if out.returncode != 0 or not wav_path.is_file():
        raise UserError(f"espeak-ng could not speak the text: {out.stderr.strip()[:200]}")
    return wav_path


__all__ = ["AlignResult", "AlignmentError", "UnknownPhone", "align",
           "dictionary_words", "espeak_available", "normalize_transcript", "phonemise",
           "synthesize"]
