"""Text -> speech with the phone timing the synthesiser itself used (no forced alignment).

``animate --text`` makes its own speech with espeak-ng, so the time of every phone is known
exactly: espeak-ng's library reports a phoneme event at the audio sample where each phoneme
starts. Aligning the synthetic speech again with pocketsphinx (:func:`app.io.speech_input.text_to_track`)
threw that away and, on short repeated syllables, gave 30 ms vowels and invented pauses
("ba ba ba ba": two syllables in 0.13 s, then 0.7 s of "silence"); the face cannot open on a
vowel one frame long.

:func:`speak_with_timing` runs libespeak-ng (through ctypes) in a child process, so that a
crash of the native library cannot take the caller down; the child writes the WAV (the same
samples the events refer to) and prints the events as JSON. Mnemonics map to ARPAbet through
``resources/speech/espeak_arpabet.tsv`` (the table ``espeak-ng -x`` output goes through); a
mnemonic of several phones shares its interval evenly. :func:`app.io.speech_input.text_track`
is what the CLI and the GUI call: this path when libespeak-ng is there, else the aligner.

Units: seconds.
"""

from __future__ import annotations

import ctypes.util
import json
import subprocess
import sys
from pathlib import Path

from app.errors import UserError

_CHILD = r'''
import ctypes, json, sys, wave
text, wav_path, voice, rate_wpm = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
lib = ctypes.CDLL(sys.argv[5])
class ID(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]
class EV(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", ID)]
CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                      ctypes.POINTER(EV))
rate = lib.espeak_Initialize(2, 0, None, 1)      # synchronous, phoneme events on
if rate <= 0:
    sys.exit("espeak-ng could not start")
samples, events = [], []
def cb(wav, n, ev):
    if wav and n > 0:
        samples.extend(wav[:n])
    i = 0
    while ev[i].type != 0:
        e = ev[i]
        if e.type == 7:                                   # phoneme
            events.append(["p", e.sample, bytes(e.id.string).split(b"\0")[0].decode("ascii", "replace")])
        elif e.type == 1:                                 # word
            events.append(["w", e.sample, e.text_position, e.length])
        i += 1
    return 0
keep = CB(cb)
lib.espeak_SetSynthCallback(keep)
if lib.espeak_SetVoiceByName(voice.encode()) != 0:
    sys.exit(f"espeak-ng has no voice {voice!r}")
lib.espeak_SetParameter(1, rate_wpm, 0)
data = text.encode("utf-8")
lib.espeak_Synth(data, len(data) + 1, 0, 1, 0, 1, None, None)
lib.espeak_Synchronize()
with wave.open(wav_path, "wb") as w:
    w.setnchannels(1); w.setsampwidth(2); w.setframerate(rate)
    w.writeframes(b"".join(int(s).to_bytes(2, "little", signed=True) for s in samples))
print(json.dumps({"rate": rate, "n": len(samples), "events": events}))
'''


def espeak_library() -> str | None:
    """The path of libespeak-ng, or None when it is not installed."""
    name = ctypes.util.find_library("espeak-ng")
    if name:
        return name
    for cand in ("libespeak-ng.so.1", "/usr/lib/x86_64-linux-gnu/libespeak-ng.so.1"):
        try:
            ctypes.CDLL(cand)
            return cand
        except OSError:
            continue
    return None


def _text_char_index(text: str, position: int) -> int:
    """espeak's text_position (1-based, counted in UTF-8 bytes for multibyte input) -> index."""
    raw = text.encode("utf-8")
    return len(raw[:max(position - 1, 0)].decode("utf-8", "ignore"))


def speak_with_timing(text: str, wav_path: str | Path, *, voice: str = "en-us",
                      speed: int = 160, timeout: float = 120.0):
    """Speak ``text`` into ``wav_path`` and return its :class:`PhonemeTrack` from the
    synthesiser's own phoneme events (words from its word events). Raises :class:`UserError`
    when libespeak-ng is missing or fails."""
    from app.model.speech.align import normalize_transcript
    from app.model.speech.phonemes import SILENCE, Phone, PhonemeTrack, Word, espeak_label

    lib = espeak_library()
    if lib is None:
        raise UserError("libespeak-ng is not installed (apt-get install espeak-ng)")
    normalize_transcript(text)                       # reject empty or foreign-script text
    wav_path = Path(wav_path)
    wav_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        out = subprocess.run([sys.executable, "-c", _CHILD, text, str(wav_path), voice,
                              str(int(speed)), lib], capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        raise UserError(f"espeak-ng took longer than {timeout:.0f} s; stopped") from None
    if out.returncode != 0:
        raise UserError(f"espeak-ng could not speak the text: {out.stderr.strip()[-200:]}")
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    rate, n = float(doc["rate"]), int(doc["n"])
    end_time = n / rate
    marks: list[tuple[float, tuple[str, ...]]] = []
    word_starts: list[tuple[float, str]] = []
    for ev in doc["events"]:
        t = ev[1] / rate
        if ev[0] == "w":
            i = _text_char_index(text, ev[2])
            word_starts.append((t, text[i:i + max(ev[3], 1)]))
            continue
        mapped = espeak_label(ev[2])
        if mapped is None:
            raise UserError(f"espeak-ng used the phoneme {ev[2]!r}, which "
                            "resources/speech/espeak_arpabet.tsv does not know")
        if not mapped and not ev[2].startswith("_"):
            continue                                  # a mark with no phone of its own
        marks.append((t, mapped if mapped else (SILENCE,)))
    phones: list[Phone] = []
    for k, (t, labels) in enumerate(marks):
        t1 = marks[k + 1][0] if k + 1 < len(marks) else end_time
        if t1 <= t + 1e-6:
            continue
        step = (t1 - t) / len(labels)
        for j, lab in enumerate(labels):
            a, b = t + j * step, t + (j + 1) * step
            if phones and phones[-1].label == SILENCE and lab == SILENCE:
                phones[-1] = Phone(SILENCE, phones[-1].start, b)
            else:
                phones.append(Phone(lab, a, b))
    if not phones:
        raise UserError("espeak-ng spoke no phonemes for the text")
    if phones[0].start > 1e-6:
        phones.insert(0, Phone(SILENCE, 0.0, phones[0].start))
    if phones[-1].end < end_time - 1e-6:
        phones.append(Phone(SILENCE, phones[-1].end, end_time))
    words = []
    for k, (t, w) in enumerate(word_starts):
        nxt = word_starts[k + 1][0] if k + 1 < len(word_starts) else end_time
        speech = [p for p in phones if p.label != SILENCE and t - 1e-6 <= p.start < nxt - 1e-6]
        if speech and w.strip():
            words.append(Word(w.strip(), speech[0].start, speech[-1].end))
    return PhonemeTrack(phones, words, source=f"espeak-ng {voice} (its own phone timing)")
