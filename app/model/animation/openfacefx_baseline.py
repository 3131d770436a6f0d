"""The OpenFaceFX baseline of the realism evaluations (``benchmarks/bench_animate.py`` method (e),
the demo's evaluation stage): OpenFaceFX's viseme-weight curves (PyPI ``openfacefx``, JALI rules
on) made from a phoneme track, each of its 15 curves driving the personalised point of the
matching viseme of ours, so that it differs from our synthesis only in how the curves are made.

``openfacefx`` is a test dependency, imported when a function needs it (ImportError without it).
Points and curves are Viseme Space coordinates; times in seconds.
"""

from __future__ import annotations

import numpy as np

#: OpenFaceFX's 15 visemes -> ours.
OFX_MAP = {"sil": "neutral", "PP": "bilabial", "FF": "labiodental", "TH": "dental",
           "DD": "lingual", "kk": "lingual", "SS": "lingual", "nn": "lingual",
           "CH": "postalveolar", "RR": "approximant", "aa": "vowel_open", "E": "vowel_mid_front",
           "I": "vowel_close_front", "O": "vowel_mid_rounded", "U": "vowel_close_rounded"}
#: Our consonant classes: each has a rounded and a widened point (``bilabial_rounded`` ...).
CONSONANT_CLASSES = {"bilabial", "labiodental", "dental", "lingual", "postalveolar", "approximant"}


def frame_lips(transcription, times: np.ndarray) -> list[str]:
    """The lip variant ("rounded" or "widened") of ``transcription`` (a
    :func:`~app.model.speech.transcription.transcribe` result) at each frame time: the
    viseme's own, else its phoneme's rule."""
    from app.model.speech.transcription import phone_rules

    rules = phone_rules()
    starts = np.array([v.start for v in transcription.visemes])
    out = []
    for t in times:
        k = int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1))
        name = transcription.visemes[k].viseme
        if name.endswith(("_rounded", "_widened")):
            out.append(name.rsplit("_", 1)[1])
        else:
            ph = transcription.visemes[k].phoneme
            lip = rules[ph].lips if ph in rules else "widened"
            out.append(lip if lip in ("rounded", "widened") else "widened")
    return out


def ofx_weights(track) -> tuple[np.ndarray, np.ndarray]:
    """OpenFaceFX's curves of a :class:`~app.model.speech.phonemes.PhonemeTrack` at 100 fps,
    JALI rules on: (times (T,) s, weights (T, 15) in ``openfacefx.visemes.VISEMES`` order)."""
    from openfacefx import CoartParams, PhonemeSegment, build_viseme_curves

    segs = [PhonemeSegment("sil" if p.label == "SIL" else p.label, p.start, p.end)
            for p in track.phones]
    t, m = build_viseme_curves(segs, fps=100.0, params=CoartParams(jali=True))
    return np.asarray(t, dtype=float), np.asarray(m, dtype=float)


def ofx_curves(track, transcription, visemes: dict, times: np.ndarray, *,
               weights: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(T, k) Viseme Space curves at ``times``: OpenFaceFX's weights of ``track`` (or the
    ``weights`` of :func:`ofx_weights` already made), normalised to sum to one per frame, times
    our ``visemes`` (name -> point with ``.mean`` (k,)); a consonant takes the rounded or
    widened point :func:`frame_lips` gives the frame. A curve that stays at zero needs no
    point."""
    from openfacefx.visemes import VISEMES

    t, m = ofx_weights(track) if weights is None else weights
    w = np.stack([np.interp(times, t, m[:, j]) for j in range(m.shape[1])], axis=1)
    w /= np.maximum(w.sum(1, keepdims=True), 1e-9)
    lips = frame_lips(transcription, times)
    out = np.zeros((len(times), len(next(iter(visemes.values())).mean)))
    for j, name in enumerate(VISEMES):
        if not np.any(w[:, j] > 0):
            continue
        ours = OFX_MAP[name]
        if ours in CONSONANT_CLASSES:
            pts = np.stack([visemes[f"{ours}_{lip}"].mean for lip in lips])
        else:
            pts = np.broadcast_to(visemes[ours].mean, out.shape)
        out += w[:, j:j + 1] * pts
    return out
