"""The timeline of a performance: one custom-painted widget with stacked tracks.

Tracks from top to bottom: the time ruler (seconds and frames; drag to scrub, shift-drag to set
the loop range), the audio waveform, words, phonemes, the viseme clips, the 16 Viseme Space
component curves (generated dashed, edited solid) and one lane per emotion track with its keys
and intensity curve. The playhead is drawn from the :class:`~app.model.animation.playback.Playback`
model; the widget only ever moves it through ``playback.set_time``.

Mouse: wheel zooms about the pointer, shift+wheel or middle-drag pans; left-drag on the ruler,
audio, words, phonemes or curves scrubs. On the viseme track a click selects a clip (shift adds,
a drag on empty space selects with a rubber band), dragging a clip's body retimes it (its
touching neighbours give way, the order never changes), dragging an edge moves that boundary.
On an emotion lane, drag a key to move it in time and intensity, double-click to add a key.
Drags preview live (``previewed``) and commit one edit on release (``edited``). Times snap to
frames and, within a few pixels, to phoneme boundaries (toggle with :attr:`snap`).
"""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QEvent, QPointF, QRect, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont, QPainter, QPainterPath, QPen, QPixmap
from PySide6.QtWidgets import QSizePolicy, QToolTip, QWidget

from app.errors import UserError
from app.model.animation import edits as te

HEADER = 92          # px, lane names on the left
RULER_H = 26
LANES = (("audio", "Audio", 52), ("words", "Words", 22), ("phonemes", "Phonemes", 22),
         ("visemes", "Visemes", 36), ("curves", "Curves", 150))
EMOTION_H = 34
EDGE_PX = 5          # px, how close to a clip's edge a press grabs the edge
SNAP_PX = 6          # px, phoneme boundaries this close win over the frame grid
KEY_PX = 6


def component_colour(j: int, alpha: int = 255) -> QColor:
    c = QColor.fromHsv(int(j * 360 / 16 * 7) % 360, 170, 235)
    c.setAlpha(alpha)
    return c


class TimelineView(QWidget):
    """``set_content(doc, generated, edited, audio)`` shows a performance; ``previewed(doc)``
    while a drag goes on, ``edited(doc, text)`` on release, ``failed(message)`` when an edit
    is refused, ``selection_changed()`` when the selected visemes or keys change."""

    previewed = Signal(object)
    edited = Signal(object, str)
    failed = Signal(str)
    selection_changed = Signal()
    #: the "+ emotion" lane was clicked: add an emotion from this time (s)
    add_emotion_requested = Signal(float)

    def __init__(self, playback, parent: QWidget | None = None):
        super().__init__(parent)
        self.playback = playback
        self.doc = None
        self._shown = None           # the doc drawn (a drag's preview, else ``doc``)
        self.generated: np.ndarray | None = None
        self.edited_curves: np.ndarray | None = None
        self.envelope: np.ndarray | None = None     # (k,) max |sample| per millisecond
        self.t0 = 0.0
        self.pps = 200.0             # pixels per second
        self.snap = True
        self.selected: list[int] = []
        self.selected_keys: list[tuple[int, int]] = []
        self.highlight: int | None = None
        #: the Viseme Space components' names ("jaw opening", ...), for the curves' legend
        self.component_names: list[str] = []
        self._drag = None
        self._static = None          # the lanes' cached picture (QPixmap), see paintEvent
        self._static_dirty = True
        self._static_key_drawn = None
        self._playhead_x: float | None = None
        self.lane_paints = 0         # times the lanes were drawn anew (tests)
        self.setFocusPolicy(Qt.StrongFocus)
        self.setMouseTracking(True)
        self.setMinimumHeight(self.content_height(1))
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Expanding)
        self.setToolTip("Wheel: zoom · Shift+wheel or middle-drag: pan · drag a viseme to "
                        "retime it, its edge to move the boundary · double-click an emotion "
                        "lane to add a key · click the '+ emotion' lane to add the emotion "
                        "chosen in the Emotion box there")
        playback.subscribe(self._on_time_change)

    # ------------------------------------------------------------------------------ content
    def set_content(self, doc, generated: np.ndarray | None, edited: np.ndarray | None,
                    audio: np.ndarray | None = None, rate: int = 16000, *,
                    keep_view: bool = True) -> None:
        """Show ``doc``; ``generated``/``edited`` (T, 16) curves at ``doc.fps``; ``audio``
        (n,) float samples at ``rate`` Hz (None: unchanged)."""
        first = self.doc is None or not keep_view
        self.doc = doc
        self._shown = doc
        self.generated, self.edited_curves = generated, edited
        if audio is not None:
            a = np.abs(np.asarray(audio, dtype=np.float32))
            per = max(int(rate // 1000), 1)
            k = a.size // per
            self.envelope = a[:k * per].reshape(k, per).max(axis=1) if k else np.zeros(1)
        n = len(doc.instances())
        self.selected = [i for i in self.selected if i < n]
        self.selected_keys = [(t, k) for t, k in self.selected_keys
                              if t < len(doc.emotions) and k < len(doc.emotions[t].keys)]
        self.setMinimumHeight(self.content_height(len(doc.emotions)))
        if first:
            self.fit()
        self.update()

    def clear_audio(self) -> None:
        self.envelope = None

    def content_height(self, n_emotions: int) -> int:
        return RULER_H + sum(h for _, _, h in LANES) + EMOTION_H * (n_emotions + 1) + 4

    def _lanes(self):
        """The lanes with their heights: the curves take the room the others leave."""
        n = len(self.doc.emotions) if self.doc is not None else 0
        spare = max(self.height() - self.content_height(n), 0)
        return [(k, t, h + spare if k == "curves" else h) for k, t, h in LANES]

    def lane_rect(self, name: str) -> QRectF:
        y = RULER_H
        for key, _, h in self._lanes():
            if key == name:
                return QRectF(HEADER, y, self.width() - HEADER, h)
            y += h
        raise KeyError(name)

    def emotion_rect(self, i: int) -> QRectF:
        """Lane ``i`` of the emotion tracks (``len(doc.emotions)``: the empty 'add' lane)."""
        y = RULER_H + sum(h for _, _, h in self._lanes()) + i * EMOTION_H
        return QRectF(HEADER, y, self.width() - HEADER, EMOTION_H)

    # --------------------------------------------------------------------------- x <-> time
    def x_of(self, t: float) -> float:
        return HEADER + (t - self.t0) * self.pps

    def t_of(self, x: float) -> float:
        return self.t0 + (x - HEADER) / self.pps

    def fit(self) -> None:
        """Show the whole performance."""
        if self.doc is None:
            return
        span = max(self.doc.end - self.doc.start, 0.1)
        self.pps = max((self.width() - HEADER - 12) / span, 5.0)
        self.t0 = self.doc.start
        self.update()

    def zoom(self, factor: float, about_x: float | None = None) -> None:
        x = self.x_of(self.playback.time) if about_x is None else about_x
        t = self.t_of(x)
        self.pps = float(np.clip(self.pps * factor, 5.0, 20000.0))
        self.t0 = t - (x - HEADER) / self.pps
        self.update()

    def snap_time(self, t: float) -> float:
        """``t`` on the nearest phoneme boundary within ``SNAP_PX``, else the nearest frame."""
        if not self.snap or self.doc is None:
            return t
        best = None
        for p in self.doc.transcription.phonemes.phones:
            for b in (p.start, p.end):
                d = abs(b - t) * self.pps
                if d <= SNAP_PX and (best is None or d < best[0]):
                    best = (d, b)
        if best is not None:
            return float(best[1])
        fps = self.doc.fps
        return self.doc.start + round((t - self.doc.start) * fps) / fps

    def _on_time_change(self, t: float, frame: int) -> None:
        scrubbing = self._drag is not None and self._drag[0] == "scrub"
        if self.doc is not None and not scrubbing:
            x = self.x_of(t)                         # keep the playhead in view
            if x > self.width() - 20 or x < HEADER:
                self.t0 = t - 0.1 * (self.width() - HEADER) / self.pps
                self.update()
                return
        # only the playhead moved: repaint the strips under its old and new place (the
        # lanes come from the cached picture)
        for x in (self._playhead_x, self.x_of(t)):
            if x is not None and math.isfinite(x):
                QWidget.update(self, QRect(int(x) - 3, 0, 7, self.height()))

    def update(self, *args) -> None:
        """Repaint; without a rectangle the lanes are drawn anew (their content changed)."""
        if not args:
            self._static_dirty = True
        super().update(*args)

    # ------------------------------------------------------------------------------ painting
    def _static_key(self) -> tuple:
        """What the lanes' picture depends on (besides the content, which calls update())."""
        return (self.width(), self.height(), self.devicePixelRatioF(), self.t0, self.pps,
                id(self._shown), id(self.doc), id(self.generated), id(self.edited_curves), id(self.envelope),
                tuple(self.selected), tuple(self.selected_keys), self.highlight,
                tuple(self.component_names), self.playback.loop, self.playback.fps)

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        # The lanes are drawn into a cached picture only when they change (playback moves
        # the playhead alone: that repaints a strip a few pixels wide from the picture)
        key = self._static_key()
        if self._static is None or self._static_dirty or key != self._static_key_drawn:
            dpr = self.devicePixelRatioF()
            pix = QPixmap(max(1, round(self.width() * dpr)), max(1, round(self.height() * dpr)))
            pix.setDevicePixelRatio(dpr)
            pc = QPainter(pix)
            self._paint_lanes(pc)
            pc.end()
            self._static, self._static_key_drawn, self._static_dirty = pix, key, False
            self.lane_paints += 1
        p = QPainter(self)
        p.setClipRect(event.rect())
        p.drawPixmap(0, 0, self._static)
        p.setRenderHint(QPainter.Antialiasing, True)
        p.setClipRect(QRectF(HEADER, 0, self.width() - HEADER, self.height()), Qt.IntersectClip)
        if self._shown is not None:
            x = self.x_of(self.playback.time)
            p.setPen(QPen(QColor("#ff5050"), 1.5))
            p.drawLine(QPointF(x, 0), QPointF(x, self.height()))
            self._playhead_x = x
        if self._drag is not None and self._drag[0] == "band":
            _, x0, y0, x1, y1 = self._drag[:5]
            p.setPen(QPen(QColor("#8ab4ff"), 1, Qt.DashLine))
            p.setBrush(QColor(138, 180, 255, 40))
            p.drawRect(QRectF(QPointF(x0, y0), QPointF(x1, y1)).normalized())
        p.end()

    def _paint_lanes(self, p: QPainter) -> None:
        """Everything but the playhead and the rubber band."""
        p.setRenderHint(QPainter.Antialiasing, True)
        p.fillRect(self.rect(), QColor("#1f2125"))
        doc = self._shown
        small = QFont(self.font())
        small.setPointSizeF(max(small.pointSizeF() - 1.5, 6.5))
        p.setFont(small)
        self._paint_headers(p, doc)
        p.setClipRect(QRectF(HEADER, 0, self.width() - HEADER, self.height()))
        self._paint_ruler(p)
        if doc is not None:
            self._paint_audio(p)
            self._paint_words(p, doc)
            self._paint_visemes(p, doc)
            self._paint_curves(p)
            self._paint_emotions(p, doc)

    def _paint_headers(self, p: QPainter, doc) -> None:
        p.fillRect(QRectF(0, 0, HEADER, self.height()), QColor("#2a2d33"))
        p.setPen(QColor("#c8ccd4"))
        for key, title, _ in LANES:
            r = self.lane_rect(key)
            p.drawText(QRectF(6, r.top(), HEADER - 8, r.height()), Qt.AlignVCenter, title)
            j = self.highlight
            if key == "curves" and j is not None and j < len(self.component_names):
                p.setPen(component_colour(j))             # the highlighted curve's name
                p.drawText(QRectF(6, r.center().y() + 10, HEADER - 8, r.height() / 2 - 12),
                           Qt.AlignTop | Qt.TextWordWrap, f"{j + 1} {self.component_names[j]}")
            p.setPen(QColor("#3a3e46"))
            p.drawLine(QPointF(0, r.bottom()), QPointF(self.width(), r.bottom()))
            p.setPen(QColor("#c8ccd4"))
        n = len(doc.emotions) if doc is not None else 0
        for i in range(n + 1):
            r = self.emotion_rect(i)
            text = doc.emotions[i].name if i < n else "+ emotion"
            p.setPen(QColor("#c8ccd4") if i < n else QColor("#7d828c"))
            p.drawText(QRectF(6, r.top(), HEADER - 8, r.height()), Qt.AlignVCenter, text)
            p.setPen(QColor("#3a3e46"))
            p.drawLine(QPointF(0, r.bottom()), QPointF(self.width(), r.bottom()))

    def _paint_ruler(self, p: QPainter) -> None:
        p.fillRect(QRectF(HEADER, 0, self.width(), RULER_H), QColor("#2a2d33"))
        if self.playback.loop is not None:
            a, b = self.playback.loop
            p.fillRect(QRectF(self.x_of(a), 0, (b - a) * self.pps, RULER_H),
                       QColor(90, 160, 90, 110))
        fps = self.playback.fps
        steps = [1 / fps, 2 / fps, 5 / fps, 0.5, 1, 2, 5, 10, 30, 60]
        major = next((s for s in steps if s * self.pps >= 70), 60)
        t_a, t_b = self.t_of(HEADER), self.t_of(self.width())
        p.setPen(QColor("#9aa0aa"))
        frame_px = self.pps / fps
        if frame_px >= 4:                            # a tick per frame when they are apart
            k0, k1 = math.floor(t_a * fps), math.ceil(t_b * fps)
            for k in range(k0, k1 + 1):
                x = self.x_of(k / fps)
                p.drawLine(QPointF(x, RULER_H - 4), QPointF(x, RULER_H))
        k0, k1 = math.floor(t_a / major), math.ceil(t_b / major)
        for k in range(k0, k1 + 1):
            t = k * major
            x = self.x_of(t)
            p.drawLine(QPointF(x, RULER_H - 10), QPointF(x, RULER_H))
            p.drawText(QPointF(x + 2, 11), f"{t:.2f} s")
            p.drawText(QPointF(x + 2, RULER_H - 3), f"f{round(t * fps)}")

    def _paint_audio(self, p: QPainter) -> None:
        r = self.lane_rect("audio")
        if self.envelope is None or self.envelope.size == 0:
            p.setPen(QColor("#7d828c"))
            p.drawText(r.adjusted(8, 0, 0, 0), Qt.AlignVCenter, "no audio")
            return
        env = self.envelope
        mid, half = r.center().y(), r.height() / 2 - 2
        x0, x1 = int(max(HEADER, self.x_of(0.0))), int(min(self.width(), self.x_of(env.size
                                                                                   / 1000)))
        if x1 <= x0:
            return
        xs = np.arange(x0, x1 + 1)
        ms = np.clip(((self.t0 + (xs - HEADER) / self.pps) * 1000).astype(np.int64), 0,
                     env.size - 1)
        lo, hi = ms[:-1], np.maximum(ms[1:], ms[:-1] + 1)
        if not lo.size:
            return
        peaks = np.maximum.reduceat(env, lo)      # max over [lo_i, lo_i+1) per pixel column
        peaks[-1] = env[lo[-1]:hi[-1]].max(initial=0.0)   # the last one would run to the end
        p.setPen(QPen(QColor("#5fb3c9"), 1))
        for x, v in zip(xs[:-1], peaks):
            h = float(min(v, 1.0)) * half
            p.drawLine(QPointF(x, mid - h), QPointF(x, mid + h))

    def _paint_words(self, p: QPainter, doc) -> None:
        for lane, items in (("words", [(w.text, w.start, w.end) for w in
                                       doc.transcription.phonemes.words]),
                            ("phonemes", [(ph.label, ph.start, ph.end) for ph in
                                          doc.transcription.phonemes.phones])):
            r = self.lane_rect(lane)
            for text, a, b in items:
                x0, x1 = self.x_of(a), self.x_of(b)
                if x1 < HEADER or x0 > self.width():
                    continue
                box = QRectF(x0, r.top() + 2, max(x1 - x0, 1), r.height() - 4)
                p.fillRect(box, QColor("#3b4250") if lane == "words" else QColor("#343a45"))
                p.setPen(QColor("#566070"))
                p.drawRect(box)
                p.setPen(QColor("#dfe3ea"))
                if box.width() > 10:
                    p.drawText(box.adjusted(2, 0, -1, 0), Qt.AlignVCenter, text)

    def _paint_visemes(self, p: QPainter, doc) -> None:
        r = self.lane_rect("visemes")
        edited = {e.index for e in doc.edits}
        for i, v in enumerate(doc.instances()):
            x0, x1 = self.x_of(v.start), self.x_of(v.end)
            if x1 < HEADER or x0 > self.width():
                continue
            box = QRectF(x0, r.top() + 3, max(x1 - x0, 1), r.height() - 6)
            base = QColor("#4a6fa5") if v.viseme != "neutral" else QColor("#4b4f57")
            if i in edited:
                base = QColor("#a5784a")
            if i in self.selected:
                base = base.lighter(150)
            p.fillRect(box, base)
            p.setPen(QPen(QColor("#ffffff") if i in self.selected else QColor("#1f2125"), 1))
            p.drawRect(box)
            if box.width() > 14:
                p.setPen(QColor("#ffffff"))
                p.drawText(box.adjusted(3, 0, -2, 0), Qt.AlignVCenter,
                           v.viseme.replace("_", " "))

    def _paint_curves(self, p: QPainter) -> None:
        r = self.lane_rect("curves")
        arrs = [a for a in (self.generated, self.edited_curves) if a is not None and a.size]
        if not arrs or self.doc is None:
            return
        lo = min(float(a.min()) for a in arrs)
        hi = max(float(a.max()) for a in arrs)
        span = max(hi - lo, 1e-6)
        fps, start = self.doc.fps, self.doc.start
        n = arrs[0].shape[0]
        i0 = max(int((self.t_of(HEADER) - start) * fps) - 1, 0)
        i1 = min(int((self.t_of(self.width()) - start) * fps) + 2, n)
        if i1 <= i0:
            return
        xs = self.x_of(start + np.arange(i0, i1) / fps)

        def path(col):
            ys = r.bottom() - 4 - (col[i0:i1] - lo) / span * (r.height() - 8)
            pp = QPainterPath(QPointF(xs[0], ys[0]))
            for x, y in zip(xs[1:], ys[1:]):
                pp.lineTo(x, y)
            return pp

        p.setBrush(Qt.NoBrush)
        for j in range(arrs[0].shape[1]):
            wide = 2.4 if self.highlight == j else 1.0
            if self.generated is not None:
                pen = QPen(component_colour(j, 110), wide, Qt.DashLine)
                p.setPen(pen)
                p.drawPath(path(self.generated[:, j]))
            if self.edited_curves is not None:
                p.setPen(QPen(component_colour(j, 255 if self.highlight in (None, j) else 120),
                              wide))
                p.drawPath(path(self.edited_curves[:, j]))

    def _key_point(self, lane: QRectF, t: float, v: float) -> QPointF:
        return QPointF(self.x_of(t), lane.bottom() - 3 - v / te.MAX_INTENSITY * (lane.height()
                                                                                  - 6))

    def _paint_emotions(self, p: QPainter, doc) -> None:
        for i, tr in enumerate(doc.emotions):
            r = self.emotion_rect(i)
            ts = np.linspace(max(self.t_of(HEADER), doc.start - 1), self.t_of(self.width()), 200)
            vs = tr(ts)
            pp = QPainterPath(self._key_point(r, ts[0], vs[0]))
            for t, v in zip(ts[1:], vs[1:]):
                pp.lineTo(self._key_point(r, t, v))
            p.setPen(QPen(QColor("#e0b050"), 1.2))
            p.setBrush(Qt.NoBrush)
            p.drawPath(pp)
            for k, (t, v) in enumerate(tr.keys):
                c = self._key_point(r, t, v)
                sel = (i, k) in self.selected_keys
                p.setBrush(QBrush(QColor("#ffffff") if sel else QColor("#e0b050")))
                p.setPen(QPen(QColor("#1f2125"), 1))
                d = KEY_PX
                diamond = QPainterPath(QPointF(c.x(), c.y() - d))
                for q in ((c.x() + d, c.y()), (c.x(), c.y() + d), (c.x() - d, c.y())):
                    diamond.lineTo(*q)
                diamond.closeSubpath()
                p.drawPath(diamond)

    # ------------------------------------------------------------------------------- hit tests
    def lane_at(self, y: float) -> str | tuple[str, int]:
        if y < RULER_H:
            return "ruler"
        for key, _, _ in self._lanes():
            r = self.lane_rect(key)
            if r.top() <= y < r.bottom():
                return key
        n = len(self.doc.emotions) if self.doc is not None else 0
        for i in range(n + 1):
            r = self.emotion_rect(i)
            if r.top() <= y < r.bottom():
                return ("emotion", i)
        return "none"

    def viseme_at(self, x: float) -> tuple[int, str] | None:
        """(instance, "start" | "end" | "body") under ``x``, or None. The clip drawn under the
        pointer wins: its body, or one of its edges when it is wide enough to have edges; a
        short clip's middle is never its neighbour's edge. Off every clip, an edge within
        ``EDGE_PX`` is still caught."""
        if self.doc is None:
            return None
        spans = [(self.x_of(v.start), self.x_of(v.end)) for v in self.doc.instances()]
        inside = [i for i, (x0, x1) in enumerate(spans) if x0 <= x <= x1]
        if inside:       # on a shared boundary: the clip whose middle is nearer
            i = min(inside, key=lambda k: abs(x - 0.5 * (spans[k][0] + spans[k][1])))
            x0, x1 = spans[i]
            if x1 - x0 > 3 * EDGE_PX:
                if x - x0 <= EDGE_PX:
                    return i, "start"
                if x1 - x <= EDGE_PX:
                    return i, "end"
            return i, "body"
        for i, (x0, x1) in enumerate(spans):
            if x0 - EDGE_PX <= x < x0:
                return (i, "start") if x1 - x0 > 3 * EDGE_PX else (i, "body")
            if x1 < x <= x1 + EDGE_PX:
                return (i, "end") if x1 - x0 > 3 * EDGE_PX else (i, "body")
        return None

    def key_at(self, track: int, pos: QPointF) -> int | None:
        if self.doc is None or track >= len(self.doc.emotions):
            return None
        r = self.emotion_rect(track)
        for k, (t, v) in enumerate(self.doc.emotions[track].keys):
            c = self._key_point(r, t, v)
            if abs(c.x() - pos.x()) <= KEY_PX + 2 and abs(c.y() - pos.y()) <= KEY_PX + 2:
                return k
        return None

    def intensity_at(self, track: int, y: float) -> float:
        r = self.emotion_rect(track)
        v = (r.bottom() - 3 - y) / (r.height() - 6) * te.MAX_INTENSITY
        return round(float(np.clip(v, 0.0, te.MAX_INTENSITY)), 2)

    # ---------------------------------------------------------------------------------- mouse
    def wheelEvent(self, event) -> None:  # noqa: N802 - Qt API
        dy = event.angleDelta().y() or event.angleDelta().x()
        if event.modifiers() & Qt.ShiftModifier:
            self.t0 -= dy / 120.0 * 60.0 / self.pps
            self.update()
        else:
            self.zoom(1.2 ** (dy / 120.0), event.position().x())
        event.accept()

    def mousePressEvent(self, event) -> None:  # noqa: N802 - Qt API
        pos = event.position()
        self.setFocus()
        if self.doc is None:
            return
        if event.button() == Qt.MiddleButton:
            self._drag = ("pan", pos.x(), self.t0)
            return
        if event.button() != Qt.LeftButton:
            return
        lane = self.lane_at(pos.y())
        if isinstance(lane, tuple) and lane[1] == len(self.doc.emotions):
            # the "+ emotion" lane: its title adds at the playhead, the lane where clicked
            t = self.playback.time if pos.x() < HEADER else self.snap_time(self.t_of(pos.x()))
            self.add_emotion_requested.emit(t)
            return
        if pos.x() < HEADER:
            return
        shift = bool(event.modifiers() & Qt.ShiftModifier)
        if lane == "ruler" and shift:
            self._drag = ("loop", self.snap_time(self.t_of(pos.x())))
        elif lane in ("ruler", "audio", "words", "phonemes", "curves"):
            self._drag = ("scrub",)
            self.playback.set_time(self.t_of(pos.x()))
        elif lane == "visemes":
            hit = self.viseme_at(pos.x())
            if hit is None:
                if not shift:
                    self.selected = []
                self._drag = ("band", pos.x(), pos.y(), pos.x(), pos.y(), list(self.selected))
            else:
                i, part = hit
                if shift:
                    self.selected = [s for s in self.selected if s != i] if i in self.selected \
                        else self.selected + [i]
                elif i not in self.selected:
                    self.selected = [i]
                self._drag = ("viseme", i, part, pos.x(), self.doc, None)
            self.selection_changed.emit()
        elif isinstance(lane, tuple):
            track = lane[1]
            k = self.key_at(track, pos)
            if k is None:
                if not shift:
                    self.selected_keys = []
                self.selection_changed.emit()
            else:
                key = (track, k)
                if shift:
                    self.selected_keys = [s for s in self.selected_keys if s != key] \
                        if key in self.selected_keys else self.selected_keys + [key]
                else:
                    self.selected_keys = [key]
                self._drag = ("key", track, k, self.doc, None)
                self.selection_changed.emit()
        self.update()

    def curves_legend(self) -> str:
        """The legend of the curves lane (rich text): each component's number, colour, name."""
        rows = "".join(f'<tr><td style="color:{component_colour(j).name()}">&#9632; {j + 1}'
                       f"</td><td>{name}</td></tr>"
                       for j, name in enumerate(self.component_names))
        return ("<b>Viseme Space components</b> (generated dashed, edited solid)"
                f"<table>{rows}</table>")

    def event(self, ev) -> bool:  # noqa: D401 - Qt API
        if ev.type() == QEvent.ToolTip and self.component_names and \
                self.lane_at(ev.pos().y()) == "curves":
            QToolTip.showText(ev.globalPos(), self.curves_legend(), self)
            return True
        return super().event(ev)

    def mouseMoveEvent(self, event) -> None:  # noqa: N802 - Qt API
        pos = event.position()
        if self._drag is None:
            if self.doc is not None and self.lane_at(pos.y()) == "visemes":
                hit = self.viseme_at(pos.x())
                self.setCursor(Qt.SizeHorCursor if hit and hit[1] != "body"
                               else Qt.OpenHandCursor if hit else Qt.ArrowCursor)
            else:
                self.setCursor(Qt.ArrowCursor)
            return
        kind = self._drag[0]
        if kind == "pan":
            self.t0 = self._drag[2] - (pos.x() - self._drag[1]) / self.pps
        elif kind == "scrub":
            self.playback.set_time(self.t_of(pos.x()))
        elif kind == "loop":
            a, b = self._drag[1], self.snap_time(self.t_of(pos.x()))
            try:
                self.playback.set_loop(a, b)
            except ValueError:
                pass
        elif kind == "band":
            self._drag = ("band", self._drag[1], self._drag[2], pos.x(), pos.y(), self._drag[5])
            lo, hi = sorted((self.t_of(self._drag[1]), self.t_of(pos.x())))
            inside = [i for i, v in enumerate(self.doc.instances()) if v.end >= lo and
                      v.start <= hi]
            self.selected = sorted(set(self._drag[5]) | set(inside))
            self.selection_changed.emit()
        elif kind == "viseme":
            self._drag_viseme(pos)
        elif kind == "key":
            _, track, k, base, _ = self._drag
            t = self.snap_time(self.t_of(pos.x()))
            try:
                new = te.move_key(base, track, k, t, self.intensity_at(track, pos.y()))
            except UserError:
                return
            self._drag = ("key", track, k, base, new)
            self._preview(new)
        self.update()

    def _drag_viseme(self, pos: QPointF) -> None:
        _, i, part, x_press, base, _ = self._drag
        v = base.instances()[i]
        try:
            if part == "body":
                dt = (pos.x() - x_press) / self.pps
                start = self.snap_time(v.start + dt)
                new = te.move(base, i, start - v.start)
            else:
                t = self.snap_time(self.t_of(pos.x()))
                new = te.move_edge(base, i, part, t)
        except UserError:
            return
        self._drag = ("viseme", i, part, x_press, base, new)
        self._preview(new)

    def _preview(self, doc) -> None:
        self._shown = doc
        self.previewed.emit(doc)

    def mouseReleaseEvent(self, event) -> None:  # noqa: N802 - Qt API
        drag, self._drag = self._drag, None
        if drag is None:
            return
        if drag[0] == "viseme" and drag[5] is not None:
            v = drag[4].instances()[drag[1]]
            what = "Retime" if drag[2] == "body" else "Move the edge of"
            self._shown = drag[5]
            self.edited.emit(drag[5], f"{what} viseme {v.viseme.replace('_', ' ')}")
        elif drag[0] == "key" and drag[4] is not None:
            self._shown = drag[4]
            self.edited.emit(drag[4], f"Move {drag[4].emotions[drag[1]].name} key")
        self.update()

    def mouseDoubleClickEvent(self, event) -> None:  # noqa: N802 - Qt API
        pos = event.position()
        if self.doc is None or pos.x() < HEADER:
            return
        lane = self.lane_at(pos.y())
        if isinstance(lane, tuple) and lane[1] < len(self.doc.emotions):
            track = lane[1]
            if self.key_at(track, pos) is not None:
                return
            t = self.snap_time(self.t_of(pos.x()))
            try:
                new = te.add_key(self.doc, track, t, self.intensity_at(track, pos.y()))
            except UserError as err:
                self.failed.emit(str(err))
                return
            self.edited.emit(new, f"Add {self.doc.emotions[track].name} key")
        elif lane == "visemes":
            hit = self.viseme_at(pos.x())
            if hit is not None:
                v = self.doc.instances()[hit[0]]
                self.playback.set_time(v.time)

    # ------------------------------------------------------------------------ programmatic
    def viseme_centre(self, i: int) -> QPointF:
        """Where instance ``i``'s clip is drawn (for tests and for keyboard focus)."""
        v = self.doc.instances()[i]
        return QPointF(self.x_of(v.time), self.lane_rect("visemes").center().y())
