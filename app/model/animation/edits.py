"""The timeline editor's edits of a performance (SPEC step 9), Qt-free.

Every function takes a :class:`~app.model.animation.performance.PerformanceDoc` and returns an edited
copy (the input is left alone), so that a view can turn ``(before, after)`` into one undoable
command (a ``SetValue`` of the performance's project value). An edit that the performance
cannot take -- a viseme that would overlap its neighbour, an intensity outside 0..1.5 -- raises
:class:`app.errors.UserError` with a one-line reason and changes nothing.

:func:`regenerate` re-transcribes the phoneme track and carries the animator's edits over to
the new viseme instances where they still apply (same phoneme, overlapping time), reporting the
ones it dropped. Units: seconds; Viseme Space coordinates are unitless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.errors import UserError
from app.model.animation.emotions import EmotionTrack
from app.model.animation.performance import PerformanceDoc, VisemeEdit

MIN_LENGTH = 0.01          # s, the shortest a viseme instance may become
MAX_INTENSITY = 1.5


def copy_doc(doc: PerformanceDoc) -> PerformanceDoc:
    """A deep copy (through JSON, so it is exactly what the project would store)."""
    out = PerformanceDoc.from_json(doc.to_json(), None if doc.curves is None
                                   else np.array(doc.curves))
    return out


def _edit(doc: PerformanceDoc, index: int) -> VisemeEdit:
    n = len(doc.transcription.visemes)
    if not 0 <= index < n:
        raise UserError(f"there is no viseme instance {index + 1} (the performance has {n})")
    for e in doc.edits:
        if e.index == index:
            return e
    e = VisemeEdit(index)
    doc.edits.append(e)
    doc.edits.sort(key=lambda x: x.index)
    return e


def _prune(doc: PerformanceDoc) -> None:
    """Drop edits that change nothing (so that undoing to 'as generated' leaves no edit)."""
    gen = doc.transcription.visemes
    keep = []
    for e in doc.edits:
        g = gen[e.index]
        if e.start is not None and abs(e.start - g.start) < 1e-9:
            e.start = None
        if e.end is not None and abs(e.end - g.end) < 1e-9:
            e.end = None
        if e.offset is not None and not np.any(np.abs(e.offset) > 1e-12):
            e.offset = None
        if e.viseme is not None and e.viseme == g.viseme:
            e.viseme = None
        if e.weight is not None and abs(e.weight - 1.0) < 1e-12:
            e.weight = None
        if any(x is not None for x in (e.start, e.end, e.offset, e.viseme, e.weight)):
            keep.append(e)
    doc.edits = keep


# ------------------------------------------------------------------------------------ visemes
def retime(doc: PerformanceDoc, index: int, start: float, end: float) -> PerformanceDoc:
    """Instance ``index`` now spans ``start``-``end`` s; it may not cross its neighbours."""
    inst = doc.instances()
    if not 0 <= index < len(inst):
        raise UserError(f"there is no viseme instance {index + 1}")
    start, end = float(start), float(end)
    if not end - start >= MIN_LENGTH - 1e-9:
        raise UserError(f"viseme {inst[index].viseme} would be shorter than "
                        f"{1000 * MIN_LENGTH:.0f} ms")
    if index > 0 and start < inst[index - 1].end - 1e-6:
        raise UserError(f"viseme {inst[index].viseme} would overlap the one before it "
                        f"({inst[index - 1].viseme}, ends at {inst[index - 1].end:.3f} s)")
    if index + 1 < len(inst) and end > inst[index + 1].start + 1e-6:
        raise UserError(f"viseme {inst[index].viseme} would overlap the one after it "
                        f"({inst[index + 1].viseme}, starts at {inst[index + 1].start:.3f} s)")
    if start < doc.start - 1e-9 or end > doc.end + 1e-9:
        raise UserError(f"viseme {inst[index].viseme} would leave the performance "
                        f"({doc.start:.2f}-{doc.end:.2f} s)")
    out = copy_doc(doc)
    e = _edit(out, index)
    e.start, e.end = start, end
    _prune(out)
    return out


def _retime_many(doc: PerformanceDoc, spans: dict[int, tuple[float, float]]) -> PerformanceDoc:
    out = copy_doc(doc)
    for i, (a, b) in spans.items():
        e = _edit(out, i)
        e.start, e.end = float(a), float(b)
    _prune(out)
    out.instances()                                   # raises on an overlap
    return out


def move_limits(doc: PerformanceDoc, index: int) -> tuple[float, float]:
    """(least, greatest) shift in s of instance ``index``: a neighbour that touches it gives
    way (its edge follows) but keeps ``MIN_LENGTH``; one that does not touch it is a wall."""
    inst = doc.instances()
    v = inst[index]
    lo = doc.start - v.start
    hi = doc.end - v.end
    if index > 0:
        p = inst[index - 1]
        lo = max(lo, (p.start + MIN_LENGTH if abs(p.end - v.start) < 1e-6 else p.end) - v.start)
    if index + 1 < len(inst):
        n = inst[index + 1]
        hi = min(hi, (n.end - MIN_LENGTH if abs(n.start - v.end) < 1e-6 else n.start) - v.end)
    return min(lo, 0.0), max(hi, 0.0)


def move(doc: PerformanceDoc, index: int, dt: float) -> PerformanceDoc:
    """Shift instance ``index`` by ``dt`` s keeping its length; the edges of neighbours that
    touch it follow (a roll edit), so the order of the visemes never changes. Clamped where a
    neighbour would get shorter than ``MIN_LENGTH``."""
    inst = doc.instances()
    v = inst[index]
    lo, hi = move_limits(doc, index)
    dt = min(max(float(dt), lo), hi)
    spans = {index: (v.start + dt, v.end + dt)}
    if index > 0 and abs(inst[index - 1].end - v.start) < 1e-6:
        spans[index - 1] = (inst[index - 1].start, v.start + dt)
    if index + 1 < len(inst) and abs(inst[index + 1].start - v.end) < 1e-6:
        spans[index + 1] = (v.end + dt, inst[index + 1].end)
    return _retime_many(doc, spans)


def move_edge(doc: PerformanceDoc, index: int, side: str, t: float) -> PerformanceDoc:
    """Move the ``side`` ("start" or "end") edge of instance ``index`` to ``t`` s; a touching
    neighbour's edge follows. Clamped so that both keep ``MIN_LENGTH``."""
    inst = doc.instances()
    v = inst[index]
    t = float(t)
    if side == "start":
        lo = inst[index - 1].start + MIN_LENGTH if index > 0 and \
            abs(inst[index - 1].end - v.start) < 1e-6 else \
            (inst[index - 1].end if index > 0 else doc.start)
        t = min(max(t, lo), v.end - MIN_LENGTH)
        spans = {index: (t, v.end)}
        if index > 0 and abs(inst[index - 1].end - v.start) < 1e-6:
            spans[index - 1] = (inst[index - 1].start, t)
    elif side == "end":
        nxt = inst[index + 1] if index + 1 < len(inst) else None
        touching = nxt is not None and abs(nxt.start - v.end) < 1e-6
        hi = nxt.end - MIN_LENGTH if touching else (nxt.start if nxt is not None else doc.end)
        t = max(min(t, hi), v.start + MIN_LENGTH)
        spans = {index: (v.start, t)}
        if touching:
            spans[index + 1] = (t, nxt.end)
    else:
        raise ValueError(f"side must be 'start' or 'end', not {side!r}")
    return _retime_many(doc, spans)


def set_offset(doc: PerformanceDoc, index: int, offset) -> PerformanceDoc:
    """Instance ``index``'s point in Viseme Space moved by ``offset`` (d,) from its viseme."""
    off = np.asarray(offset, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(off)):
        raise UserError("a Viseme Space offset must be finite")
    out = copy_doc(doc)
    _edit(out, index).offset = [float(x) for x in off]
    _prune(out)
    return out


def set_component(doc: PerformanceDoc, index: int, component: int, value: float,
                  dim: int) -> PerformanceDoc:
    """One component of instance ``index``'s offset (``dim`` components in all)."""
    cur = doc.offsets().get(index, np.zeros(dim))
    cur = np.array(cur, dtype=np.float64)
    if not 0 <= component < dim:
        raise UserError(f"there is no Viseme Space component {component + 1}")
    cur[component] = float(value)
    return set_offset(doc, index, cur)


def replace_viseme(doc: PerformanceDoc, index: int, viseme: str,
                   known: set[str] | None = None) -> PerformanceDoc:
    """Instance ``index`` shows ``viseme`` instead (one of ``known`` when given)."""
    if known is not None and viseme not in known:
        raise UserError(f"unknown viseme {viseme!r}")
    out = copy_doc(doc)
    _edit(out, index).viseme = str(viseme)
    _prune(out)
    return out


def set_articulation(doc: PerformanceDoc, strength: float) -> PerformanceDoc:
    """The performance with articulation strength ``strength`` (0.5..1.5, 1 = natural)."""
    from app.model.animation.animate import check_articulation

    out = copy_doc(doc)
    out.articulation = check_articulation(strength)
    return out


def set_weight(doc: PerformanceDoc, index: int, weight: float) -> PerformanceDoc:
    """The attraction of instance ``index`` times ``weight`` (> 0; 1 = as generated)."""
    w = float(weight)
    if not (np.isfinite(w) and w > 0):
        raise UserError(f"an attraction weight must be positive, not {weight}")
    out = copy_doc(doc)
    _edit(out, index).weight = w
    _prune(out)
    return out


def reset_instances(doc: PerformanceDoc, indices) -> PerformanceDoc:
    """The instances back as generated (their edits removed)."""
    drop = {int(i) for i in indices}
    out = copy_doc(doc)
    out.edits = [e for e in out.edits if e.index not in drop]
    return out


def paste_edit(doc: PerformanceDoc, source: VisemeEdit, indices) -> PerformanceDoc:
    """Give instances ``indices`` the offset, viseme and weight of ``source`` (not its timing)."""
    out = copy_doc(doc)
    for i in indices:
        e = _edit(out, int(i))
        e.offset = None if source.offset is None else list(source.offset)
        e.viseme, e.weight = source.viseme, source.weight
    _prune(out)
    return out


def edit_of(doc: PerformanceDoc, index: int) -> VisemeEdit:
    """The edit of instance ``index`` (an empty one when it has none)."""
    for e in doc.edits:
        if e.index == index:
            return VisemeEdit.from_json(e.to_json())
    return VisemeEdit(index)


# ----------------------------------------------------------------------------------- emotions
def _check_key(t: float, v: float) -> tuple[float, float]:
    t, v = float(t), float(v)
    if not (np.isfinite(t) and np.isfinite(v)):
        raise UserError("an emotion key needs a finite time and intensity")
    if not 0.0 <= v <= MAX_INTENSITY:
        raise UserError(f"an emotion intensity must be within 0..{MAX_INTENSITY}, not {v:.2f}")
    return t, v


def add_emotion(doc: PerformanceDoc, name: str, start: float, end: float,
                intensity: float = 0.8) -> PerformanceDoc:
    """A new expression track ``name`` rising into ``start``..``end`` s at ``intensity``."""
    _check_key(start, intensity)
    out = copy_doc(doc)
    out.emotions.append(EmotionTrack.span(name, float(start), float(end), float(intensity)))
    return out


def add_key(doc: PerformanceDoc, track: int, t: float, intensity: float) -> PerformanceDoc:
    t, v = _check_key(t, intensity)
    out = copy_doc(doc)
    tr = out.emotions[track]
    if any(abs(k[0] - t) < 1e-6 for k in tr.keys):
        raise UserError(f"{tr.name} already has a key at {t:.3f} s")
    out.emotions[track] = EmotionTrack(tr.name, list(tr.keys) + [(t, v)])
    return out


def move_key(doc: PerformanceDoc, track: int, key: int, t: float,
             intensity: float) -> PerformanceDoc:
    """Key ``key`` of emotion ``track`` to time ``t`` s and ``intensity``; it stays between its
    neighbouring keys (keys keep their order)."""
    t, v = _check_key(t, intensity)
    out = copy_doc(doc)
    tr = out.emotions[track]
    keys = list(tr.keys)
    lo = keys[key - 1][0] + 1e-3 if key > 0 else -np.inf
    hi = keys[key + 1][0] - 1e-3 if key + 1 < len(keys) else np.inf
    keys[key] = (min(max(t, lo), hi), v)
    out.emotions[track] = EmotionTrack(tr.name, keys)
    return out


def delete_keys(doc: PerformanceDoc, keys) -> PerformanceDoc:
    """Remove emotion keys ``[(track, key), ...]``; a track left without keys goes away."""
    out = copy_doc(doc)
    drop: dict[int, set[int]] = {}
    for tr, k in keys:
        drop.setdefault(int(tr), set()).add(int(k))
    tracks = []
    for i, tr in enumerate(out.emotions):
        kept = [k for j, k in enumerate(tr.keys) if j not in drop.get(i, ())]
        if kept:
            tracks.append(EmotionTrack(tr.name, kept))
    out.emotions = tracks
    return out


# --------------------------------------------------------------------------------- regenerate
@dataclass
class RegenerateReport:
    kept: int
    dropped: list[str]

    def message(self) -> str:
        if not self.dropped:
            return f"kept all {self.kept} edits"
        return (f"kept {self.kept} edits; dropped {len(self.dropped)}: "
                + "; ".join(self.dropped))


def regenerate(doc: PerformanceDoc, transcription) -> tuple[PerformanceDoc, RegenerateReport]:
    """``doc`` on a new ``transcription`` (e.g. after the phoneme track changed), with each edit
    moved to the new instance of the same phoneme whose span overlaps the old one most. Timing
    edits that would now overlap a neighbour are dropped; so are edits whose phoneme is gone.

    Edits of touching instances are placed together: a retime moves its neighbours' edges too
    (a roll edit), and one of these edits alone overlaps the other's generated span."""
    old = doc.generated_instances
    out = copy_doc(doc)
    out.transcription = transcription
    out.edits = []
    out.curves = None
    new = transcription.visemes
    dropped: list[str] = []
    used: set[int] = set()
    mapped: list[tuple[VisemeEdit, str]] = []
    for e in doc.edits:
        o = old[e.index]
        best, overlap = None, 0.0
        for j, v in enumerate(new):
            if j in used or v.phoneme != o.phoneme:
                continue
            ov = min(v.end, o.end) - max(v.start, o.start)
            if ov > overlap:
                best, overlap = j, ov
        what = f"{o.viseme} ({o.phoneme or 'silence'}) at {o.start:.2f} s"
        if best is None:
            dropped.append(f"{what}: its phoneme is no longer there")
            continue
        ne = VisemeEdit.from_json(e.to_json())
        ne.index = best
        used.add(best)
        mapped.append((ne, what))
    mapped.sort(key=lambda x: x[0].index)
    groups: list[list[tuple[VisemeEdit, str]]] = []       # runs of neighbouring instances
    for item in mapped:
        if groups and item[0].index == groups[-1][-1][0].index + 1:
            groups[-1].append(item)
        else:
            groups.append([item])

    def fits(edits: list[VisemeEdit]) -> PerformanceDoc | None:
        trial = copy_doc(out)
        trial.edits = sorted(trial.edits + edits, key=lambda x: x.index)
        try:
            trial.instances()
        except UserError:
            return None
        return trial

    for group in groups:
        trial = fits([ne for ne, _ in group])
        if trial is not None:
            out = trial
            continue
        for ne, what in group:                    # the run does not fit: edit by edit
            trial = fits([ne])
            if trial is None:
                ne.start = ne.end = None
                trial = fits([ne]) or out
                dropped.append(f"the new timing of {what}: it would overlap its neighbours")
            out = trial
    _prune(out)
    return out, RegenerateReport(len(mapped), dropped)
