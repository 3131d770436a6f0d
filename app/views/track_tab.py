"""The Track tab: painted dots through a take, cleaned up, written as labelled 3D markers.

* **Open take** (Ctrl+Shift+O): a recording folder (frames, depth, camera.json).
* **Track** (Ctrl+Shift+T): detect the dots in the current frame, assign them to the layout's
  identities and track them through the take, in a worker with progress and cancel.
* The frame view shows the dots coloured by state (green tracked, orange predicted from the
  neighbours, blue filled), named on hover. Drag a dot to where it really is: it is re-tracked
  forward and backward from the fix (one undoable edit).
* The quality strip (one row per dot, one column per frame) and the gap list show where dots
  were not tracked; **Fill gaps** (Ctrl+Shift+F) fills them from the neighbouring dots.
* **Export C3D** (Ctrl+Shift+E): lift the dots to 3D through the depth frames, write C3D or CSV.
* The clean-up row (:mod:`app.views.track_cleanup`): fix a start-frame assignment, swap two
  dots from a frame on, delete and fill a stretch, jump to the next doubtful sample (N), import
  C3D/CSV markers; the current frame's dots in 3D in the viewer.

The tracking session is part of the project (saved with it, reopened in this tab): the take
(``track/take``, a file reference relative to the project), the tracks (``track/positions``,
``track/flags``) and how they were made (``track/session``: dot names, start frame, frame
rate, summary). Tracking, a moved dot and filled gaps are each one undoable project edit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QColor, QImage, QKeySequence, QPainter, QPen, QShortcut
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QPushButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from app.capture.track import DOUBTFUL, FILLED, MISSING, PREDICTED, TRACKED, Tracks
from app.io.project.document import register_array_schema, register_value_schema
from app.io.project.file_refs import check_ref, file_ref, resolve_ref
from app.model.common.commands import DeleteKey, Macro, SetArray, SetValue

TAKE_KEY = "track/take"
SESSION_KEY = "track/session"
POSITIONS_KEY = "track/positions"
FLAGS_KEY = "track/flags"


def _check_session(value) -> str | None:
    if not isinstance(value, dict):
        return "expected {names, start, fps, summary}"
    names = value.get("names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        return "field 'names' must be the list of dot names"
    if not isinstance(value.get("start"), int) or isinstance(value.get("start"), bool) \
            or value["start"] < 0:
        return "field 'start' must be a frame number"
    fps = value.get("fps")
    if not isinstance(fps, int | float) or isinstance(fps, bool) or not 0 < fps < 10_000:
        return "field 'fps' must be a frame rate"
    return None


register_value_schema(TAKE_KEY, check_ref)
register_value_schema(SESSION_KEY, _check_session)
register_array_schema(POSITIONS_KEY, dtypes=["float64"], shape=[None, None, None],
                      description="tracked dots per frame: (u, v) px, or (x, y, z) mm for "
                                  "imported markers; NaN where missing")
register_array_schema(FLAGS_KEY, dtypes=["uint8"], shape=[None, None],
                      description="state of each tracked dot per frame")

FLAG_COLOURS = {TRACKED: QColor(60, 220, 90), PREDICTED: QColor(255, 160, 30),
                FILLED: QColor(70, 150, 255), MISSING: QColor(90, 90, 90),
                DOUBTFUL: QColor(235, 40, 200)}


class FrameView(QWidget):
    """A colour frame with the dots drawn over it; dots can be dragged."""

    dot_moved = Signal(int, float, float)           # dot index, u, v (px)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.setMouseTracking(True)
        self.image: QImage | None = None
        self.points: np.ndarray | None = None       # (K, 2) px
        self.flags: np.ndarray | None = None
        self.names: list[str] = []
        self._drag: int | None = None
        self._drag_pos: QPointF | None = None

    def set_frame(self, rgb: np.ndarray | None, points=None, flags=None, names=None) -> None:
        if rgb is not None:
            h, w = rgb.shape[:2]
            self._rgb = np.ascontiguousarray(rgb)
            self.image = QImage(self._rgb.data, w, h, 3 * w, QImage.Format_RGB888)
        self.points, self.flags = points, flags
        self.names = list(names) if names is not None else self.names
        self.update()

    def _scale(self) -> tuple[float, float, float]:
        if self.image is None:
            return 1.0, 0.0, 0.0
        s = min(self.width() / self.image.width(), self.height() / self.image.height())
        return s, (self.width() - s * self.image.width()) / 2, \
            (self.height() - s * self.image.height()) / 2

    def to_widget(self, uv) -> QPointF:
        s, ox, oy = self._scale()
        return QPointF(ox + s * (uv[0] + 0.5), oy + s * (uv[1] + 0.5))

    def to_image(self, p: QPointF) -> tuple[float, float]:
        s, ox, oy = self._scale()
        return (p.x() - ox) / s - 0.5, (p.y() - oy) / s - 0.5

    def dot_at(self, p: QPointF, radius_px: float = 8.0) -> int | None:
        if self.points is None:
            return None
        u, v = self.to_image(p)
        d = np.hypot(self.points[:, 0] - u, self.points[:, 1] - v)
        d[~np.isfinite(d)] = np.inf
        i = int(np.argmin(d))
        s = self._scale()[0]
        return i if d[i] * s <= radius_px else None

    def paintEvent(self, _ev) -> None:  # noqa: N802 - Qt API
        qp = QPainter(self)
        qp.fillRect(self.rect(), QColor(30, 30, 30))
        if self.image is None:
            qp.setPen(QColor(200, 200, 200))
            qp.drawText(self.rect(), Qt.AlignCenter, "Open a take (a recording folder)")
            return
        s, ox, oy = self._scale()
        qp.drawImage(self.to_widget((-0.5, -0.5)), self.image.scaled(
            int(self.image.width() * s), int(self.image.height() * s)))
        if self.points is None:
            return
        r = max(3.0, 3.5 * s)
        for i, (p, f) in enumerate(zip(self.points, self.flags)):
            if not np.all(np.isfinite(p)) or f == MISSING:
                continue
            qp.setPen(QPen(FLAG_COLOURS[int(f)], 1.6))
            c = self._drag_pos if (self._drag == i and self._drag_pos is not None) \
                else self.to_widget(p)
            qp.drawEllipse(c, r, r)

    def mousePressEvent(self, ev) -> None:  # noqa: N802 - Qt API
        self._drag = self.dot_at(ev.position())
        self._drag_pos = None

    def mouseMoveEvent(self, ev) -> None:  # noqa: N802 - Qt API
        if self._drag is not None and ev.buttons() & Qt.LeftButton:
            self._drag_pos = ev.position()
            self.update()
            return
        i = self.dot_at(ev.position())
        if i is not None and self.flags is not None:
            state = {TRACKED: "tracked", PREDICTED: "predicted from its neighbours",
                     FILLED: "gap filled", MISSING: "missing",
                     DOUBTFUL: "doubtful identity (check it)"}[int(self.flags[i])]
            u, v = self.points[i]
            self.setToolTip(f"{self.names[i]}: {state} at ({u:.1f}, {v:.1f}) px")
        else:
            self.setToolTip("")

    def mouseReleaseEvent(self, ev) -> None:  # noqa: N802 - Qt API
        if self._drag is not None and self._drag_pos is not None:
            u, v = self.to_image(self._drag_pos)
            i = self._drag
            self._drag, self._drag_pos = None, None
            self.dot_moved.emit(i, u, v)
        self._drag, self._drag_pos = None, None
        self.update()


class QualityStrip(QWidget):
    """One row per dot, one column per frame, coloured by state; a line at the current frame."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumHeight(90)
        self.setToolTip("Per-dot quality over time: green tracked, orange predicted from the "
                        "neighbours, blue filled, grey missing, magenta doubtful (the identity "
                        "check flagged it; N jumps to the next one)")
        self.flags: np.ndarray | None = None
        self.frame = 0
        self._img: QImage | None = None

    def set_flags(self, flags: np.ndarray | None) -> None:
        self.flags = flags
        if flags is not None:
            lut = np.zeros((len(FLAG_COLOURS), 3), np.uint8)
            for f, c in FLAG_COLOURS.items():
                lut[f] = (c.red(), c.green(), c.blue())
            self._rgb = np.ascontiguousarray(lut[flags.T])         # (K, T, 3)
            k, t = flags.shape[1], flags.shape[0]
            self._img = QImage(self._rgb.data, t, k, 3 * t, QImage.Format_RGB888)
        self.update()

    def paintEvent(self, _ev) -> None:  # noqa: N802 - Qt API
        qp = QPainter(self)
        qp.fillRect(self.rect(), QColor(30, 30, 30))
        if self._img is None:
            return
        qp.drawImage(self.rect(), self._img)
        x = (self.frame + 0.5) / self.flags.shape[0] * self.width()
        qp.setPen(QPen(QColor(255, 255, 255), 1))
        qp.drawLine(QPointF(x, 0), QPointF(x, self.height()))


class TrackTab(QWidget):
    """The Track page of the main window (see the module docstring)."""

    #: project values that reference files (made relative to the project when it is saved)
    FILE_REF_KEYS = (TAKE_KEY,)

    def __init__(self, window):
        super().__init__(window)
        self.window = window
        self.source = None
        self.result = None
        self.tracks: Tracks | None = None
        self.job = None
        self._project = None
        self._track_dirty = False
        # redraw after an edit (push, undo, redo) is complete: the stack's index moved
        from PySide6.QtCore import QTimer

        self._sync_timer = QTimer(self)
        self._sync_timer.setSingleShot(True)
        self._sync_timer.setInterval(0)
        self._sync_timer.timeout.connect(self._sync_if_dirty)
        window.undo_stack.indexChanged.connect(self._sync_if_dirty)
        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        self.open_button = QPushButton("Open take...")
        self.open_button.setToolTip("Open a recording folder: frames/, depth/, camera.json "
                                    "(Ctrl+Shift+O)")
        self.library_button = QPushButton("Library take...")
        self.library_button.setToolTip("Open a take of the built-in reference library (a "
                                       "person reading a sentence), rendered on first use")
        self.library_button.clicked.connect(self._ask_library_take)
        self.track_button = QPushButton("Track")
        self.track_button.setToolTip("Detect the dots in the current frame (face neutral), "
                                     "assign them to the layout and track them through the take "
                                     "(Ctrl+Shift+T)")
        self.fill_button = QPushButton("Fill gaps")
        self.fill_button.setToolTip("Fill the samples that are not tracked from the motion of "
                                    "the neighbouring dots (gaps up to 50 frames; Ctrl+Shift+F)")
        self.export_button = QPushButton("Export C3D...")
        self.export_button.setToolTip("Lift the dots to 3D (mm, camera frame) through the depth "
                                      "frames and write C3D or CSV (Ctrl+Shift+E)")
        for b in (self.open_button, self.library_button):
            row.addWidget(b)
        row.addStretch(1)
        lay.addLayout(row)
        row = QHBoxLayout()
        for b in (self.track_button, self.fill_button, self.export_button):
            row.addWidget(b)
        row.addStretch(1)
        lay.addLayout(row)
        self.view = FrameView()
        lay.addWidget(self.view, 1)
        srow = QHBoxLayout()
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setToolTip("Scrub through the take's frames (25 per second)")
        self.frame_label = QLabel("frame -")
        srow.addWidget(self.slider, 1)
        srow.addWidget(self.frame_label)
        lay.addLayout(srow)
        self.strip = QualityStrip()
        lay.addWidget(self.strip)
        self.gaps = QListWidget()
        self.gaps.setToolTip("Dots not tracked: dot, frames, and what stands in for them now. "
                             "Click to go there.")
        self.gaps.setMaximumHeight(140)
        lay.addWidget(self.gaps)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        lay.addWidget(self.info)
        self._gap_rows: list[tuple[str, int, int, str]] = []
        self.open_button.clicked.connect(self._ask_open)
        self.track_button.clicked.connect(self.track)
        self.fill_button.clicked.connect(self.fill)
        self.export_button.clicked.connect(self._ask_export)
        self.slider.valueChanged.connect(self.show_frame)
        self.view.dot_moved.connect(self.move_dot)
        self.gaps.currentRowChanged.connect(self._on_gap)
        for key, fn in (("Ctrl+Shift+O", self._ask_open), ("Ctrl+Shift+T", self.track),
                        ("Ctrl+Shift+F", self.fill), ("Ctrl+Shift+E", self._ask_export)):
            QShortcut(QKeySequence(key), self, fn, context=Qt.WidgetWithChildrenShortcut)
        from app.views.track_cleanup import install_cleanup

        self.cleanup = install_cleanup(self)        # fix start, swap, delete + fill, import
        self._update_enabled()

    # ------------------------------------------------------------------ state
    def _update_enabled(self) -> None:
        busy = self.job is not None and self.job.running
        self.track_button.setEnabled(self.source is not None and not busy)
        self.fill_button.setEnabled(self.tracks is not None and not busy)
        self.export_button.setEnabled(self.tracks is not None and not busy)

    # ------------------------------------------------------------------ project
    def attach_project(self, project) -> None:
        """Follow ``project``: its tracking session (if any) comes back in the tab."""
        self._project = project
        self._sync_from_project()

    def on_project_change(self, key: str = "") -> None:
        """A track key changed: redrawn once the whole edit is done (an edit sets several keys
        one after the other, and the states in between do not go together)."""
        if key.startswith("track/"):
            self._track_dirty = True
            self._sync_timer.start()

    def _sync_if_dirty(self, *_args) -> None:
        if getattr(self, "_track_dirty", False):
            self._sync_from_project()

    def _sync_from_project(self) -> None:
        """Redraw from the project: the take (opened again if it changed) and the tracks."""
        self._track_dirty = False
        self._sync_timer.stop()
        project = self._project
        ref = project.get_value(TAKE_KEY) if project is not None else None
        session = project.get_value(SESSION_KEY) if project is not None else None
        imported = isinstance(session, dict) and bool(session.get("imported"))
        if ref is None and not imported:
            self.source, self.tracks, self.result = None, None, None
            self.view.set_frame(None)
            self.view.image = None
            self.info.setText("")
            self.refresh()
            return
        if ref is None:                       # markers imported from a file: no frames
            self.source, self.result = None, None
        else:
            path = resolve_ref(ref, project.path)
            if self.source is None or Path(self.source.path) != path:
                if not self._open_source(path):
                    self.source, self.tracks = None, None
                    self.refresh()
                    return
        pos, flags = project.get_array(POSITIONS_KEY, None), project.get_array(FLAGS_KEY, None)
        if session is None or pos is None or flags is None:
            self.tracks = None
        else:
            self.tracks = Tracks(np.array(pos, dtype=np.float64), np.array(flags, np.uint8),
                                 np.array(session["names"]), float(session["fps"]),
                                 int(session["start"]),
                                 meta={"imported": True} if imported else {})
            if imported:
                self.slider.setRange(0, self.tracks.n_frames - 1)
            self.info.setText(str(session.get("summary", "")))
        self.refresh()

    def push_tracks(self, new, text: str) -> None:
        """One undoable project edit: the tracks' positions and flags become ``new``."""
        pos, flags = new
        self._push(text, {}, {POSITIONS_KEY: np.asarray(pos, np.float64),
                              FLAGS_KEY: np.asarray(flags, np.uint8)})

    def push_imported(self, tracks, path, summary: str) -> None:
        """Markers imported from ``path`` become the project's session (no take): one step."""
        session = {"names": [str(n) for n in tracks.names], "start": int(tracks.start),
                   "fps": float(tracks.fps), "summary": summary, "imported": str(path)}
        self._push(f"Import {Path(path).name}", {SESSION_KEY: session},
                   {POSITIONS_KEY: np.asarray(tracks.positions, np.float64),
                    FLAGS_KEY: np.asarray(tracks.flags, np.uint8)}, delete=(TAKE_KEY,))

    def _open_source(self, path) -> bool:
        from app.capture.frames import open_source
        from app.errors import UserError

        try:
            src = open_source(path)
        except UserError as err:
            self.info.setText(f"The take of this project cannot be opened: {err}. Open it "
                              "again where it is now (Open take...).")
            return False
        self.source, self.result = src, None
        self.slider.blockSignals(True)
        self.slider.setRange(0, src.n_frames - 1)
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.info.setText(self._take_text())
        return True

    def _take_text(self) -> str:
        src = self.source
        return (f"{src.path.name}: {src.n_frames} frames at {src.fps:g} fps, "
                f"{src.size[0]}x{src.size[1]}" + (", depth" if src.has_depth else ""))

    def _push(self, text: str, values: dict, arrays: dict, delete=()) -> None:
        from app.views.undo import push

        cmds = [SetValue(self._project, k, v) for k, v in values.items()]
        cmds += [SetArray(self._project, k, v) for k, v in arrays.items()]
        cmds += [DeleteKey(self._project, k) for k in delete
                 if self._project.kind(k) is not None]
        push(self.window.undo_stack, Macro(text, cmds))

    def open_take(self, path) -> None:
        """Open the recording folder ``path`` (one undo step; tracks of another take go)."""
        from app.capture.frames import open_source
        from app.errors import UserError

        try:
            open_source(path)                      # refused here, with the reason, if broken
        except UserError as err:
            self.window.show_error("Cannot open the take", str(err))
            return
        self._push(f"Open take {Path(path).name}",
                   {TAKE_KEY: file_ref(path, self._project.path)}, {},
                   delete=(SESSION_KEY, POSITIONS_KEY, FLAGS_KEY))

    def refresh(self) -> None:
        self.strip.set_flags(self.tracks.flags if self.tracks is not None else None)
        from app.capture.cleanup import gap_list

        self._gap_rows = [] if self.tracks is None else gap_list(self.tracks)
        self.gaps.blockSignals(True)
        self.gaps.clear()
        for name, a, b, what in self._gap_rows[:2000]:
            self.gaps.addItem(f"{name}: frames {a}-{b} ({b - a + 1}), {what}")
        self.gaps.blockSignals(False)
        self.show_frame(self.slider.value())
        self._update_enabled()
        self.cleanup.refresh()

    def show_frame(self, i: int) -> None:
        if self.source is None:
            if self.tracks is not None:             # imported markers: a front view
                self.cleanup.show_markers(i)
            return
        self.frame_label.setText(f"frame {i} ({i / self.source.fps:.2f} s)")
        pts = flags = names = None
        tr = self.tracks
        if tr is not None and tr.start <= i < tr.start + tr.n_frames:
            pts, flags, names = tr.positions[i - tr.start], tr.flags[i - tr.start], tr.names
        self.view.set_frame(self.source.color(i), pts, flags, names)
        self.strip.frame = i - (tr.start if tr is not None else 0)
        self.strip.update()

    # ------------------------------------------------------------------ library takes
    def make_library_dialog(self):
        """The dialog choosing a library take (its person, sentence and length)."""
        from app.views.track_library import LibraryTakeDialog

        return LibraryTakeDialog(self)

    def _ask_library_take(self) -> None:
        dlg = self.make_library_dialog()
        if dlg.exec():
            self.open_library_take(*dlg.choice())

    def open_library_take(self, person: str, sentence: str, frames: int | None = None, *,
                          small: bool = False, show_dialog: bool = True):
        """Render (once, in a worker) and open the library's ``person`` reading ``sentence``."""
        from app.views.track_library import render_library_take
        from app.views.workers import run_with_progress

        if self.job is not None and self.job.running:
            return None
        self.job = run_with_progress(
            self, f"Rendering {person} reading {sentence}", render_library_take, person,
            sentence, frames, small=small, on_done=self._on_library_take,
            on_error=lambda err, _tb: self._fail("Cannot render the take", err),
            on_cancel=self._update_enabled, show_dialog=show_dialog)
        self._update_enabled()
        return self.job

    def _on_library_take(self, path) -> None:
        self._update_enabled()
        self.open_take(path)

    def _fail(self, title: str, err) -> None:
        self._update_enabled()
        self.window.show_error(title, str(err))

    # ------------------------------------------------------------------ actions
    def _ask_open(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Open take (recording folder)")
        if d:
            self.open_take(d)

    def track(self) -> None:
        if self.source is None or (self.job is not None and self.job.running):
            return
        from app.capture.pipeline import run_tracking
        from app.views.workers import run_with_progress

        self.job = run_with_progress(self, "Tracking dots", _track_job, self.source,
                                     self.slider.value(), run_tracking, on_done=self._on_tracked,
                                     on_error=self._on_error,
                                     on_cancel=self._update_enabled)
        self._update_enabled()

    def _on_tracked(self, result) -> None:
        tr = result.tracks
        a = result.assignment
        sh = tr.flag_shares()
        summary = (f"{a.n_assigned} of {len(a.index)} dots assigned (median confidence "
                   f"{np.median(a.confidence[a.index >= 0]):.2f}); tracked "
                   f"{100 * sh['tracked']:.1f} %, predicted {100 * sh['predicted']:.1f} %, "
                   f"missing {100 * sh['missing']:.1f} %, doubtful "
                   f"{100 * sh['doubtful']:.1f} % of the samples"
                   + "".join(f". Note: {n}" for n in getattr(result, "notes", ())))
        session = {"names": [str(n) for n in tr.names], "start": int(tr.start),
                   "fps": float(tr.fps), "summary": summary}
        self._push("Track dots", {SESSION_KEY: session},
                   {POSITIONS_KEY: np.asarray(tr.positions, np.float64),
                    FLAGS_KEY: np.asarray(tr.flags, np.uint8)})
        self.result = result

    def _on_error(self, err, _tb: str) -> None:
        self._update_enabled()
        self.window.show_error("Tracking failed", str(err))

    def move_dot(self, dot: int, u: float, v: float) -> None:
        if self.tracks is None or self.source is None or self.tracks.positions.shape[2] != 2:
            return
        from app.capture.cleanup import retrack_dot

        t = self.slider.value() - self.tracks.start
        if not 0 <= t < self.tracks.n_frames:
            return
        pos, flags = retrack_dot(self.source, self.tracks, dot, t, (u, v))
        self._push(f"Move dot {self.tracks.names[dot]}", {},
                   {POSITIONS_KEY: np.asarray(pos, np.float64),
                    FLAGS_KEY: np.asarray(flags, np.uint8)})

    def fill(self) -> None:
        if self.tracks is None:
            return
        from app.capture.cleanup import fill_tracks_2d

        pos, flags = fill_tracks_2d(self.tracks)
        self._push("Fill gaps", {}, {POSITIONS_KEY: np.asarray(pos, np.float64),
                                     FLAGS_KEY: np.asarray(flags, np.uint8)})

    def _on_gap(self, row: int) -> None:
        if 0 <= row < len(self._gap_rows):
            self.slider.setValue(self._gap_rows[row][1])

    def _ask_export(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export markers", "markers.c3d",
                                              "C3D (*.c3d);;CSV (*.csv)")
        if path:
            self.export(path)

    def export(self, path) -> None:
        """Lift the current tracks to 3D and write C3D/CSV (in a worker)."""
        from app.views.workers import run_with_progress

        self.job = run_with_progress(self, "Exporting markers", _export_job, self.source,
                                     self.tracks, str(path), on_done=self._on_exported,
                                     on_error=self._on_error, on_cancel=self._update_enabled)
        self._update_enabled()

    def _on_exported(self, path) -> None:
        self.info.setText(f"markers -> {path}")
        self._update_enabled()


def _track_job(source, start, run_tracking, progress=None):
    from app.io.template_io import load_builtin_template

    return run_tracking(source, template=load_builtin_template(), start=start, fill=None,
                        progress=progress)


def _export_job(source, tracks, path, progress=None):
    from pathlib import Path

    from app.capture.lift import lift_tracks
    from app.io.markers import MarkerSet, write_c3d, write_csv

    if tracks.positions.shape[2] == 3:          # imported markers: already 3D
        pts = tracks.positions
    else:
        pts = lift_tracks(source, tracks, progress=progress)
    ms = MarkerSet(list(tracks.names), pts, tracks.flags,
                   source.fps if source is not None else tracks.fps)
    return (write_csv if Path(path).suffix.lower() == ".csv" else write_c3d)(ms, path)
