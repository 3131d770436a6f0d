"""What a viewer sees of speech: mouth opening, jaw drop and lip protrusion, per frame and per
phone class (issue 20: the lip vertex error rewards a mouth that barely moves, so amplitude is
measured on its own).

From skins (T, n, 3) mm on a template with the MPEG-4 feature points:

* ``aperture``: inner-lip opening, the height of the upper inner lip midpoint (FP 2.2) above
  the lower one (FP 2.3), mm (about 0 with the lips closed);
* ``jaw``: jaw drop, how far the chin (FP 2.10, else 2.1) is below its rest height, mm;
* ``protrusion``: how far the outer lip midpoints (FP 8.1 and 8.2, mean) are in front of their
  rest position, mm;
* ``lip_distance``: upper to lower outer lip midpoint (FP 8.1 to 8.2), mm, what an
  articulograph's lip coils measure.

:func:`phone_class` sorts ARPAbet phones into the classes the issue reports (bilabial, open,
rounded, labiodental, other); :func:`class_means` averages a measure over the middle third of
every phone of a class; :func:`range_ratio` compares the 5th-95th percentile spans of two
curves, :func:`spread_ratio` the spreads of the phones' middle-third means (how distinctly
neighbouring phones differ). Units: mm, s.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

MEASURES = ("aperture", "jaw", "protrusion")
CLASSES = ("bilabial", "open", "rounded", "labiodental", "other")
OPEN_PHONES = frozenset({"AA", "AE", "AH", "AY", "AW"})
ROUNDED_PHONES = frozenset({"UW", "UH", "AO", "OW", "OY", "W"})
BILABIAL_PHONES = frozenset({"P", "B", "M"})
LABIODENTAL_PHONES = frozenset({"F", "V"})
SILENCES = frozenset({"", "SIL", "SP", "SIL0", "PAU"})


def phone_class(label: str) -> str | None:
    """The reporting class of an ARPAbet phone (stress digits ignored); None for silence."""
    p = str(label).strip().upper().rstrip("012")
    if p in SILENCES:
        return None
    if p in BILABIAL_PHONES:
        return "bilabial"
    if p in OPEN_PHONES:
        return "open"
    if p in ROUNDED_PHONES:
        return "rounded"
    if p in LABIODENTAL_PHONES:
        return "labiodental"
    return "other"


def mouth_indices(template) -> dict[str, int]:
    """Vertex indices of the feature points the measures use."""
    fp = template.feature_points
    chin = "2.10" if "2.10" in fp else "2.1"
    return {"upper_inner": fp["2.2"], "lower_inner": fp["2.3"], "upper_outer": fp["8.1"],
            "lower_outer": fp["8.2"], "chin": fp[chin]}


def mouth_measures(skins: np.ndarray, rest: np.ndarray, idx: Mapping[str, int]
                   ) -> dict[str, np.ndarray]:
    """(T,) curves ``aperture``, ``jaw``, ``protrusion``, ``lip_distance`` (mm) of skins
    (T, n, 3) against the neutral ``rest`` (n, 3); ``idx`` from :func:`mouth_indices` (the
    skins may be a subset of vertices when ``idx`` indexes that subset)."""
    s = np.asarray(skins, dtype=np.float64)
    r = np.asarray(rest, dtype=np.float64)
    ui, li, uo, lo, ch = (idx[k] for k in ("upper_inner", "lower_inner", "upper_outer",
                                           "lower_outer", "chin"))
    return {
        "aperture": s[:, ui, 1] - s[:, li, 1],
        "jaw": r[ch, 1] - s[:, ch, 1],
        "protrusion": 0.5 * (s[:, uo, 2] + s[:, lo, 2]) - 0.5 * (r[uo, 2] + r[lo, 2]),
        "lip_distance": np.linalg.norm(s[:, uo] - s[:, lo], axis=-1),
    }


def middle_third(times: np.ndarray, start: float, end: float) -> np.ndarray:
    """(T,) bool: the frames in the middle third of ``[start, end]``; the frame nearest the
    centre when no frame falls there (a phone shorter than three frames)."""
    t = np.asarray(times, dtype=np.float64)
    a, b = start + (end - start) / 3.0, end - (end - start) / 3.0
    m = (t >= a - 1e-9) & (t <= b + 1e-9)
    if not m.any() and t.size:
        m[int(np.argmin(np.abs(t - 0.5 * (start + end))))] = True
    return m


def phone_values(times: np.ndarray, curve: np.ndarray,
                 phones: Iterable[tuple[str, float, float]]) -> list[tuple[str, float]]:
    """``[(label, mean of curve over the middle third of the phone)]`` for every non-silent
    phone."""
    out = []
    for lab, s, e in phones:
        if phone_class(lab) is None:
            continue
        out.append((lab, float(np.mean(curve[middle_third(times, s, e)]))))
    return out


def class_means(times: np.ndarray, measures: Mapping[str, np.ndarray],
                phones: Sequence[tuple[str, float, float]]) -> dict[str, dict[str, list[float]]]:
    """class -> measure -> the middle-third means of every phone of that class (lists, so that
    several sentences can be pooled before averaging)."""
    out: dict[str, dict[str, list[float]]] = {c: {m: [] for m in measures} for c in CLASSES}
    for lab, s, e in phones:
        c = phone_class(lab)
        if c is None:
            continue
        m = middle_third(times, s, e)
        for name, curve in measures.items():
            out[c][name].append(float(np.mean(np.asarray(curve)[m])))
    return out


def phone_spread(times: np.ndarray, curve: np.ndarray,
                 phones: Iterable[tuple[str, float, float]]) -> float:
    """The standard deviation, over the non-silent phones, of the curve's mean in the middle
    third of each phone: how distinctly the phones differ from each other (a curve that keeps
    the sentence's span but blurs neighbouring phones into each other scores less)."""
    v = [x for _, x in phone_values(times, curve, phones)]
    return float(np.std(v)) if len(v) > 1 else float("nan")


def spread_ratio(times: np.ndarray, synth: np.ndarray, truth: np.ndarray,
                 phones: Sequence[tuple[str, float, float]]) -> float:
    """phone_spread(synth) / phone_spread(truth) (see :func:`phone_spread`)."""
    t = phone_spread(times, truth, phones)
    return phone_spread(times, synth, phones) / t if t > 1e-9 else float("nan")


def span(x: np.ndarray) -> float:
    """The 5th-95th percentile span of a curve."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, 95) - np.percentile(x, 5)) if x.size else float("nan")


def range_ratio(synth: np.ndarray, truth: np.ndarray) -> float:
    """span(synth) / span(truth) (see :func:`span`)."""
    t = span(truth)
    return span(synth) / t if t > 1e-9 else float("nan")


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r of two curves (NaN where either is constant)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size < 3 or a.std() < 1e-12 or b.std() < 1e-12:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def syllable_contrasts(times: np.ndarray, curve: np.ndarray,
                       phones: Sequence[tuple[str, float, float]],
                       vowels: Iterable[str] | None = None) -> list[tuple[str, float]]:
    """For every vowel: ``(label, peak of the curve in the vowel minus the larger of the
    neighbouring consonants' lowest values)`` (mm); a neighbour is the phone just before or
    after when it is a consonant (silences are not neighbours). The open-close contrast a
    viewer sees in "ba ba ba"."""
    from app.model.speech.transcription import phone_rules

    rules = phone_rules()
    t = np.asarray(times, dtype=np.float64)
    c = np.asarray(curve, dtype=np.float64)

    def kind(lab):
        r = rules.get(str(lab).upper().rstrip("012"))
        return None if r is None else r.kind

    def frames(s, e):
        m = (t >= s - 1e-9) & (t <= e + 1e-9)
        if not m.any():
            m[int(np.argmin(np.abs(t - 0.5 * (s + e))))] = True
        return m

    out = []
    for i, (lab, s, e) in enumerate(phones):
        if kind(lab) not in ("vowel", "diphthong") or (vowels is not None and lab not in vowels):
            continue
        peak = float(c[frames(s, e)].max())
        near = [float(c[frames(ps, pe)].min()) for j in (i - 1, i + 1) if 0 <= j < len(phones)
                for (pl, ps, pe) in [phones[j]] if kind(pl) == "consonant"]
        if near:
            out.append((lab, peak - max(near)))
    return out
