"""Speech dynamics of the reference library, measured the way articulography is (issue 14).

Electromagnetic articulography (EMA) of read English puts sensors on the upper and lower lip
midline and on the lower incisors (jaw) and samples them at 100 Hz. :func:`measure_library`
takes the same measurements on the library's ground-truth performances and reduces them to the
figures of the calibration table (:data:`TARGETS`), so a change of the simulator can be checked
against real speech at any time (``viseme-studio library dynamics``).

Signals per frame (:class:`Track`; mm, s): ``inner`` the inner lip aperture (FP 2.2 above 2.3),
``outer`` the distance of the outer lip midpoints (FP 8.1 above 8.2), ``upper_protrusion`` the
forward position of the upper lip midpoint (FP 8.1) relative to the person's rest face, ``jaw``
the jaw opening: how far the edge of the lower incisors (the person's ``lower_teeth`` part) has
dropped below its rest height. Speeds are central differences at the sampling rate.

Token rules (every figure pools the tokens of all persons and sentences unless it says
otherwise):

* a bilabial token is a run of consecutive P B M phones; *contact* is an inner aperture under
  :data:`CONTACT_MM`; its onset is compared with the acoustic onset (the first phone's start)
  and its duration is the closure plateau; the peak closing (opening) speed is the largest
  aperture speed in the :data:`MOVE_WINDOW_S` before contact (after release), counted only when
  the lips were at least :data:`OPEN_MM` apart there (a movement from or to an open posture);
* the outer-lip height change "beyond the inner gap" compares the frame of widest inner
  aperture before the contact with the middle of the contact: ``(outer drop) - (inner drop)``,
  which is how much the visible red lips were squashed or rolled in;
* the jaw's highest point is the smallest jaw opening of the utterance (speech phones only); an
  alveolar or sibilant token (S Z T D SH CH) scores its mean jaw opening in the phone above
  that, and so does an open vowel (AA AE AO AW AY);
* upper-lip protrusion of a rounded token (UW OW W) is the largest ``upper_protrusion`` in the
  phone minus the median over the utterance's speech (EMA has no rest face to refer to; the
  utterance's typical lip position is its reference);
* the aperture power above 8 Hz is the share of the (mean-removed, Hann-windowed) periodogram
  of ``inner`` above 8 Hz, per performance, median over performances;
* the jaw-aperture correlation is Pearson's r over the speech frames of one utterance;
* a speaker's jaw range is the median over their sentences of (max - min) ``jaw`` in speech.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.model.studio.articulation import normalise_phone

CONTACT_MM = 0.2            # inner aperture below this: the lips touch (the rest gap is 0.4 mm)
OPEN_MM = 3.0               # a closing/opening movement starts/ends at least this open
MOVE_WINDOW_S = 0.2         # closing/opening movements are looked for this long before/after
BILABIAL = frozenset({"P", "B", "M"})
ALVEOLAR_SIBILANT = frozenset({"S", "Z", "T", "D", "SH", "CH"})
OPEN_VOWELS = frozenset({"AA", "AE", "AO", "AW", "AY"})
ROUNDED = frozenset({"UW", "OW", "W"})


@dataclass(frozen=True)
class Target:
    """One row of the calibration table: the figure's key, what it is, the simulator before
    calibration and real speech (as reported), and the accepted range ``lo``..``hi``."""

    key: str
    label: str
    before: str
    real: str
    target: str
    lo: float = -np.inf
    hi: float = np.inf

    def holds(self, value: float) -> bool:
        return bool(self.lo <= value <= self.hi)


#: The calibration table (values of the simulator before the calibration and of real EMA, at
#: 100 frames/s, from the comparison that motivated it).
TARGETS: tuple[Target, ...] = (
    Target("closing_speed", "peak closing speed into p b m, inner lips (median, mm/s)",
           "225", "115", "90-200", 90, 200),
    Target("opening_speed", "peak opening speed out of p b m, inner lips (median, mm/s)",
           "306", "111", "90-200, not faster than closing", 90, 200),
    Target("closing_speed_outer", "peak closing speed, outer lip midpoints (median, mm/s)",
           "511", "115", "90-200", 90, 200),
    Target("opening_speed_outer", "peak opening speed, outer lip midpoints (median, mm/s)",
           "547", "111", "90-200, not faster than closing", 90, 200),
    Target("opening_over_closing", "opening / closing peak speed, inner lips (median ratio)",
           "1.36", "0.97", "<= 1.05", -np.inf, 1.05),
    Target("speed_p95", "fastest 5 % of aperture speed (95th percentile, mm/s)",
           "229", "128", "< 170", -np.inf, 170),
    Target("power_8hz", "aperture power above 8 Hz (median share, %)",
           "1.8-2.1 (25 fps)", "0.6", "< 1 at 25 fps", -np.inf, 1.0),
    Target("outer_squash", "outer lip midpoints' height change at closure beyond the inner "
           "gap (median, mm)", "6-8", "1-2", "<= 2", -np.inf, 2.0),
    Target("jaw_lip_corr", "correlation of jaw opening and lip aperture in an utterance "
           "(median)", "0.70 (0.56-0.97)", "0.39 (0.32-0.78)", "0.3-0.6", 0.3, 0.6),
    Target("jaw_alveolar", "jaw above its highest point during s z t d sh ch (median, mm)",
           "3.9-5.6", "1.9", "<= 2.5", -np.inf, 2.5),
    Target("jaw_open_vowel", "jaw below its highest point during open vowels (median, mm)",
           "6.7-8.0", "3.9", "(reported)"),
    Target("protrusion", "upper-lip protrusion for uw ow w (median, mm)",
           "3-5", "1.3", "1-2", 1.0, 2.0),
    Target("protrusion_absent", "uw ow w tokens with under 0.5 mm protrusion (%)",
           "0", "some", ">= 5", 5.0, np.inf),
    Target("jaw_range_spread", "spread of the speakers' jaw ranges (max - min of the "
           "per-person medians, mm)", "5.1 (7.8-12.9)", "6.0 (5.1-11.1)", ">= 6.0", 6.0),
    Target("contact_missed", "p b m tokens without lip contact (%)", "0", "0", "0", -np.inf, 0.0),
    Target("contact_onset_error", "contact onset minus acoustic onset (median |error|, ms)",
           "", "", "<= 15", -np.inf, 15.0),
    Target("closure_plateau", "closure plateau (median duration, ms)", "", "", "40-70", 40, 70),
)
TARGET_BY_KEY = {t.key: t for t in TARGETS}
#: Rows that are held at 25 frames/s rather than 100 (the issue states them there).
AT_25_FPS = frozenset({"power_8hz"})


@dataclass
class Track:
    """The articulography-style signals of one performance (see the module docstring)."""

    person_id: str
    sentence_id: str
    fps: float
    times: np.ndarray
    inner: np.ndarray
    outer: np.ndarray
    upper_protrusion: np.ndarray
    jaw: np.ndarray
    phones: list[tuple[str, float, float]]

    def decimated(self, step: int) -> Track:
        """Every ``step``-th frame (e.g. 100 -> 25 frames/s)."""
        return Track(self.person_id, self.sentence_id, self.fps / step, self.times[::step],
                     self.inner[::step], self.outer[::step], self.upper_protrusion[::step],
                     self.jaw[::step], self.phones)

    def speech_mask(self) -> np.ndarray:
        sp = [(s, e) for lab, s, e in self.phones if normalise_phone(lab) != "sil"]
        if not sp:
            return np.zeros(self.times.size, dtype=bool)
        return (self.times >= sp[0][0]) & (self.times <= sp[-1][1])


def incisor_point(lower_teeth: np.ndarray) -> np.ndarray:
    """(3,) mm: the top of the front of a lower-teeth part (m, 3): the highest vertex among
    those within a quarter of the arch's half width of the midline, in its front third."""
    v = np.asarray(lower_teeth, dtype=float)
    hw = 0.5 * float(np.ptp(v[:, 0])) or 1.0
    zc = v[:, 2].max() - np.ptp(v[:, 2]) / 3.0
    front = v[(np.abs(v[:, 0] - np.median(v[:, 0])) < 0.25 * hw) & (v[:, 2] >= zc)]
    if not len(front):
        front = v
    return front[np.argmax(front[:, 1])]


def jaw_opening_mm(template, point: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(T,) mm: how far ``point`` (3,) (the lower incisal edge) drops below its rest height
    when the template's jaw opens by ``angles`` (T,) rad."""
    p = np.asarray(point, dtype=float)
    a = np.asarray(angles, dtype=float)
    jaw = template.jaw
    k, c = jaw.axis, jaw.centre
    v = p - c
    # Rodrigues: R v = v cos a + (k x v) sin a + k (k . v)(1 - cos a); the glide is along z
    y = v[1] * np.cos(a) + np.cross(k, v)[1] * np.sin(a) + k[1] * (k @ v) * (1 - np.cos(a))
    return v[1] - y


SENSOR_POINTS = ("2.2", "2.3", "8.1", "8.2")      # the feature points a track measures


def _track(library, person_id: str, sentence_id: str, fps: float, times: np.ndarray,
           points: np.ndarray, jaw_angle: np.ndarray) -> Track:
    """``points`` (T, 4, 3) mm: the skin at :data:`SENSOR_POINTS`."""
    t = library.template
    person = library.person(person_id)
    fp = t.feature_points
    rest = person.shape
    inner = np.clip(points[:, 0, 1] - points[:, 1, 1], 0.0, None)
    outer = points[:, 2, 1] - points[:, 3, 1]
    prot = points[:, 2, 2] - rest[fp["8.1"], 2]
    teeth = (person.parts or {}).get("lower_teeth")
    if teeth is None:
        p = np.asarray(rest[fp.get("2.10", fp.get("2.1"))], dtype=float)
    else:
        p = incisor_point(teeth)
    jaw = jaw_opening_mm(t, p, jaw_angle)
    return Track(person_id, sentence_id, fps, np.asarray(times, float), inner, outer, prot, jaw,
                 list(library.sentence(sentence_id).phones))


def track_of(perf, library) -> Track:
    """The :class:`Track` of a :class:`app.model.studio.library.Performance` of ``library``."""
    fp = library.template.feature_points
    idx = [fp[k] for k in SENSOR_POINTS]
    return _track(library, perf.person_id, perf.sentence_id, perf.fps, perf.times,
                  perf.skin[:, idx], perf.jaw_angle)


def simulate_track(library, person_id: str, sentence_id: str, *, fps: float = 100.0,
                   seed: int = 0) -> Track:
    """The :class:`Track` of the reading :func:`app.model.studio.library.simulate_performance` makes,
    computed on the measured skin points only (the same values, much faster)."""
    from app.model.studio.library import performance_parameters

    person = library.person(person_id)
    times, params, _ = performance_parameters(library, person_id, sentence_id, fps=fps,
                                              seed=seed)
    fp = library.template.feature_points
    idx = np.array([fp[k] for k in SENSOR_POINTS])
    pts = library.rig.apply(person.shape, params, asymmetry=person.style.asymmetry,
                            vertices=idx)
    return _track(library, person_id, sentence_id, fps, times, pts, params[:, 0])


# ------------------------------------------------------------------------------------ per token
def _speed(x: np.ndarray, fps: float) -> np.ndarray:
    return np.gradient(x) * fps if x.size > 1 else np.zeros_like(x)


def _tokens(phones, labels) -> list[tuple[float, float]]:
    """(start, end) s of runs of consecutive phones with a label in ``labels``."""
    out: list[list[float]] = []
    prev_in = False
    for lab, s, e in phones:
        inside = normalise_phone(lab) in labels
        if inside and prev_in:
            out[-1][1] = e
        elif inside:
            out.append([s, e])
        prev_in = inside
    return [(a, b) for a, b in out]


@dataclass
class Closure:
    """One bilabial token: acoustic onset/end, contact on/off (None: no contact), peak speeds
    (None when the lips were not open before/after), outer-lip squash (mm)."""

    start: float
    end: float
    onset: float | None = None
    release: float | None = None
    closing: float | None = None
    opening: float | None = None
    closing_outer: float | None = None
    opening_outer: float | None = None
    squash: float | None = None


def _crossing(times, x, i0, i1, thr):
    """Time where ``x`` crosses ``thr`` between samples i0 and i1 (linear)."""
    a, b = x[i0], x[i1]
    if a == b:
        return float(times[i1])
    f = np.clip((thr - a) / (b - a), 0.0, 1.0)
    return float(times[i0] + f * (times[i1] - times[i0]))


def closures(tr: Track) -> list[Closure]:
    """Every bilabial token of a track, measured (see the module docstring)."""
    t, a, o = tr.times, tr.inner, tr.outer
    va, vo = _speed(a, tr.fps), _speed(o, tr.fps)
    out = []
    for s, e in _tokens(tr.phones, BILABIAL):
        c = Closure(s, e)
        out.append(c)
        win = np.nonzero((t >= s - 0.06) & (t <= e + 0.06))[0]
        touching = win[a[win] < CONTACT_MM]
        if not touching.size:
            continue
        # the contact run nearest the phone middle
        mid = 0.5 * (s + e)
        k = int(touching[np.argmin(np.abs(t[touching] - mid))])
        i0 = k
        while i0 > 0 and a[i0 - 1] < CONTACT_MM:
            i0 -= 1
        i1 = k
        while i1 < t.size - 1 and a[i1 + 1] < CONTACT_MM:
            i1 += 1
        c.onset = _crossing(t, a, i0 - 1, i0, CONTACT_MM) if i0 > 0 else float(t[0])
        c.release = _crossing(t, a, i1, i1 + 1, CONTACT_MM) if i1 < t.size - 1 else float(t[-1])
        before = np.nonzero((t >= t[i0] - MOVE_WINDOW_S) & (t <= t[i0]))[0]
        after = np.nonzero((t >= t[i1]) & (t <= t[i1] + MOVE_WINDOW_S))[0]
        if before.size and a[before].max() >= OPEN_MM:
            c.closing = float(-va[before].min())
            c.closing_outer = float(-vo[before].min())
            j = int(before[np.argmax(a[before])])
            m = int(round(0.5 * (i0 + i1)))
            c.squash = float((o[j] - o[m]) - (a[j] - a[m]))
        if after.size and a[after].max() >= OPEN_MM:
            c.opening = float(va[after].max())
            c.opening_outer = float(vo[after].max())
    return out


def high_frequency_share(x: np.ndarray, fps: float, above_hz: float = 8.0) -> float:
    """Share (0..1) of the power of ``x`` (mean removed, Hann window) above ``above_hz``."""
    y = (np.asarray(x, float) - np.mean(x)) * np.hanning(len(x))
    p = np.abs(np.fft.rfft(y)) ** 2
    f = np.fft.rfftfreq(len(x), 1.0 / fps)
    total = p[1:].sum()
    return float(p[f > above_hz].sum() / total) if total > 0 else 0.0


def _phone_extreme(tr: Track, labels, fn, signal) -> list[tuple[str, float]]:
    out = []
    for lab, s, e in tr.phones:
        if normalise_phone(lab) in labels:
            m = (tr.times >= s) & (tr.times <= e)
            if not m.any():
                m = np.zeros_like(m)
                m[int(np.argmin(np.abs(tr.times - 0.5 * (s + e))))] = True
            out.append((normalise_phone(lab), float(fn(signal[m]))))
    return out


# -------------------------------------------------------------------------------------- figures
@dataclass
class Figures:
    """The figures of :data:`TARGETS` for a set of tracks (``values``) plus details
    (``extra``: ranges, percentiles, counts) for the report."""

    fps: float
    values: dict[str, float] = field(default_factory=dict)
    extra: dict[str, str] = field(default_factory=dict)


def _med(x) -> float:
    x = [v for v in x if v is not None]
    return float(np.median(x)) if x else float("nan")


def figures(tracks: list[Track]) -> Figures:
    """Reduce tracks (one sampling rate) to the calibration figures."""
    fps = tracks[0].fps
    out = Figures(fps)
    v, ex = out.values, out.extra
    cl = [c for tr in tracks for c in closures(tr)]
    v["closing_speed"] = _med(c.closing for c in cl)
    v["opening_speed"] = _med(c.opening for c in cl)
    v["closing_speed_outer"] = _med(c.closing_outer for c in cl)
    v["opening_speed_outer"] = _med(c.opening_outer for c in cl)
    ratios = [c.opening / c.closing for c in cl if c.opening and c.closing]
    v["opening_over_closing"] = v["opening_speed"] / v["closing_speed"] if cl else float("nan")
    ex["opening_over_closing"] = f"per token median {_med(ratios):.2f}"
    ex["closing_speed"] = f"{sum(c.closing is not None for c in cl)} of {len(cl)} tokens"
    speeds = np.concatenate([np.abs(_speed(tr.inner, tr.fps))[tr.speech_mask()]
                             for tr in tracks])
    v["speed_p95"] = float(np.percentile(speeds, 95))
    ex["speed_p95"] = f"median speed {np.median(speeds):.1f} mm/s"
    hf = {tr.person_id: [] for tr in tracks}
    for tr in tracks:
        hf[tr.person_id].append(100 * high_frequency_share(tr.inner, tr.fps))
    v["power_8hz"] = _med([x for xs in hf.values() for x in xs])
    per = [np.median(xs) for xs in hf.values()]
    ex["power_8hz"] = f"per person {min(per):.2f}-{max(per):.2f}"
    v["outer_squash"] = _med(c.squash for c in cl)
    sq = [c.squash for c in cl if c.squash is not None]
    if sq:
        ex["outer_squash"] = f"10-90 % {np.percentile(sq, 10):.1f}-{np.percentile(sq, 90):.1f}"
    corr = []
    for tr in tracks:
        m = tr.speech_mask()
        if m.sum() > 3 and np.std(tr.jaw[m]) > 0 and np.std(tr.inner[m]) > 0:
            corr.append(float(np.corrcoef(tr.jaw[m], tr.inner[m])[0, 1]))
    v["jaw_lip_corr"] = _med(corr)
    if corr:
        ex["jaw_lip_corr"] = f"range {min(corr):.2f}-{max(corr):.2f}"
    alv, opn, rng = [], [], {tr.person_id: [] for tr in tracks}
    for tr in tracks:
        m = tr.speech_mask()
        if not m.any():
            continue
        high = float(tr.jaw[m].min())
        alv += [x - high for _, x in _phone_extreme(tr, ALVEOLAR_SIBILANT, np.mean, tr.jaw)]
        opn += [x - high for _, x in _phone_extreme(tr, OPEN_VOWELS, np.mean, tr.jaw)]
        rng[tr.person_id].append(float(np.ptp(tr.jaw[m])))
    v["jaw_alveolar"] = _med(alv)
    v["jaw_open_vowel"] = _med(opn)
    if alv:
        ex["jaw_alveolar"] = f"90th percentile {np.percentile(alv, 90):.1f}"
    per_person = [float(np.median(r)) for r in rng.values() if r]
    v["jaw_range_spread"] = max(per_person) - min(per_person) if per_person else float("nan")
    if per_person:
        ex["jaw_range_spread"] = f"per-person medians {min(per_person):.1f}-{max(per_person):.1f}"
    prot = []
    for tr in tracks:
        m = tr.speech_mask()
        if m.any():
            base = float(np.median(tr.upper_protrusion[m]))
            prot += [x - base for _, x in _phone_extreme(tr, ROUNDED, np.max,
                                                         tr.upper_protrusion)]
    v["protrusion"] = _med(prot)
    v["protrusion_absent"] = 100 * float(np.mean(np.asarray(prot) < 0.5)) if prot else float("nan")
    if prot:
        ex["protrusion"] = (f"10-90 % {np.percentile(prot, 10):.1f}-{np.percentile(prot, 90):.1f}"
                            f", {len(prot)} tokens")
    v["contact_missed"] = 100 * float(np.mean([c.onset is None for c in cl])) if cl else 0.0
    err = [1000 * (c.onset - c.start) for c in cl if c.onset is not None]
    plat = [1000 * (c.release - c.onset) for c in cl if c.onset is not None]
    v["contact_onset_error"] = _med(np.abs(err)) if err else float("nan")
    v["closure_plateau"] = _med(plat)
    if err:
        ex["contact_onset_error"] = (f"signed median {np.median(err):+.0f}, "
                                     f"{100 * np.mean(np.abs(err) <= 15):.0f} % within 15 ms")
        ex["closure_plateau"] = (f"10-90 % {np.percentile(plat, 10):.0f}-"
                                 f"{np.percentile(plat, 90):.0f}")
    return out


def library_tracks(library, *, fps: float = 100.0, persons=None, sentences=None,
                   seed: int = 0, progress=None) -> list[Track]:
    """Tracks of the reference persons (or ``persons`` ids) reading every sentence (or
    ``sentences`` ids), take ``seed``, at ``fps``."""
    from app.model.common.progress import report

    pids = list(persons) if persons else [p.id for p in library.references]
    sids = list(sentences) if sentences else [s.id for s in library.sentences]
    out = []
    n = len(pids) * len(sids)
    for i, pid in enumerate(pids):
        for j, sid in enumerate(sids):
            out.append(simulate_track(library, pid, sid, fps=fps, seed=seed))
            report(progress, (i * len(sids) + j + 1) / n, f"{pid} {sid} at {fps:g} fps")
    return out


def measure_library(library, *, persons=None, sentences=None, seed: int = 0,
                    progress=None) -> dict[float, Figures]:
    """The calibration figures at 100 and at 25 frames/s (each simulated at its own rate)."""
    from app.model.common.progress import sub_progress

    out = {}
    for k, fps in enumerate((100.0, 25.0)):
        tr = library_tracks(library, fps=fps, persons=persons, sentences=sentences, seed=seed,
                            progress=sub_progress(progress, 0.8 * k, 0.8 + 0.2 * k)
                            if progress else None)
        out[fps] = figures(tr)
    return out


def report_lines(figs: dict[float, Figures]) -> list[str]:
    """The table as text: figure, value at 100 fps, at 25 fps, real speech, target, held?"""
    f100, f25 = figs[100.0], figs[25.0]
    rows = [("figure", "100 fps", "25 fps", "real", "target", "")]
    for t in TARGETS:
        a, b = f100.values.get(t.key, np.nan), f25.values.get(t.key, np.nan)
        held = t.holds(b if t.key in AT_25_FPS else a)
        mark = "" if t.target == "(reported)" else ("ok" if held else "MISSED")
        rows.append((t.label, f"{a:.2f}", f"{b:.2f}", t.real, t.target, mark))
    w = [max(len(r[i]) for r in rows) for i in range(6)]
    lines = ["  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) if i < 3 else c.ljust(w[i])
                       for i, c in enumerate(r)).rstrip() for r in rows]
    lines.append("")
    for key in TARGET_BY_KEY:
        bits = [f"{fps:g} fps: {figs[fps].extra[key]}" for fps in (100.0, 25.0)
                if key in figs[fps].extra]
        if bits:
            lines.append(f"{key}: " + "; ".join(bits))
    return lines
