"""The Track tab's clean-up tools, as a capture technician expects them (each edit one undo step):

* **Fix start dot** (Ctrl+Shift+A): click a dot, then the blob that really is that dot in the
  start frame; if another dot had that blob the two exchange their tracks, otherwise the dot is
  tracked afresh from the blob.
* **Swap from here** (Ctrl+Shift+W): click two dots; they exchange identities from the current
  frame to the end of the take.
* **Delete + fill** (Ctrl+Shift+D): the selected dot's samples in the frame range are deleted
  and filled (relational from the neighbours, spline or linear), or left missing.
* **Next doubtful** (N; Shift+N goes back): jump to the next sample the identity check flagged
  and select its dot.
* **Import markers** (Ctrl+Shift+I): C3D or CSV trajectories from another system (3D, mm) to
  clean here; they are drawn from the front in the frame view and exported as they are.
* The dots of the current frame in 3D in the main viewer, coloured by state like the frame view
  (lifted through the depth frame when the take has depth and put on the head by a rigid fit of
  the start frame's dots to the layout's; imported markers as they are).

Clicking a dot (without dragging it) selects it. The edits are
:mod:`app.capture.edits` commands; the work is :mod:`app.capture.cleanup`.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QEvent, QObject, Qt
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSpinBox,
    QWidget,
)

from app.capture.track import DOUBTFUL, MISSING


class CleanupPanel(QWidget):
    """A row of clean-up tools under the Track tab's buttons; ``tab`` is the TrackTab."""

    def __init__(self, tab):
        super().__init__(tab)
        self.tab = tab
        self.mode: str | None = None           # "fix_start" / "swap" while picking
        self.picks: list = []
        self.selected: int | None = None
        self._cloud = None
        self._lift_cache: dict = {}
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        self.fix_button = QPushButton("Fix start dot")
        self.fix_button.setToolTip("Click a dot, then the blob that really is that dot in the "
                                   "start frame: a swapped start assignment is undone, a wrong "
                                   "one re-tracked from the blob (Ctrl+Shift+A)")
        self.swap_button = QPushButton("Swap from here")
        self.swap_button.setToolTip("Click two dots: they exchange identities from this frame "
                                    "to the end of the take (Ctrl+Shift+W)")
        self.dot_box = QComboBox()
        self.dot_box.setToolTip("The selected dot (click a dot in the frame to select it)")
        self.first_box, self.last_box = QSpinBox(), QSpinBox()
        self.first_box.setToolTip("First frame of the stretch to delete")
        self.last_box.setToolTip("Last frame of the stretch to delete")
        self.method_box = QComboBox()
        self.method_box.addItems(["relational", "spline", "linear", "none"])
        self.method_box.setToolTip("How the deleted stretch is filled: from the neighbouring "
                                   "dots' motion, a spline, a straight line, or left missing")
        self.delete_button = QPushButton("Delete + fill")
        self.delete_button.setToolTip("Delete the selected dot's samples in the frame range and "
                                      "fill them (Ctrl+Shift+D)")
        self.next_button = QPushButton("Next doubtful")
        self.next_button.setToolTip("Jump to the next sample the identity check flagged as "
                                    "doubtful and select its dot (N; Shift+N: the previous one)")
        self.import_button = QPushButton("Import markers...")
        self.import_button.setToolTip("Read C3D or CSV marker trajectories (3D, mm) from another "
                                      "system to clean them here (Ctrl+Shift+I)")
        self.hint = QLabel("")
        for w in (self.fix_button, self.swap_button, QLabel("dot"), self.dot_box,
                  QLabel("frames"), self.first_box, self.last_box, self.method_box,
                  self.delete_button, self.next_button, self.import_button):
            row.addWidget(w)
        row.addWidget(self.hint, 1)
        self.fix_button.clicked.connect(lambda: self.start_mode("fix_start"))
        self.swap_button.clicked.connect(lambda: self.start_mode("swap"))
        self.delete_button.clicked.connect(self.delete_stretch)
        self.next_button.clicked.connect(lambda: self.next_doubtful(False))
        self.import_button.clicked.connect(self._ask_import)
        self.dot_box.currentIndexChanged.connect(self._on_dot_box)
        self.keys = {"Ctrl+Shift+A": lambda: self.start_mode("fix_start"),
                     "Ctrl+Shift+W": lambda: self.start_mode("swap"),
                     "Ctrl+Shift+D": self.delete_stretch,
                     "N": lambda: self.next_doubtful(False),
                     "Shift+N": lambda: self.next_doubtful(True),
                     "Esc": self.cancel_mode,
                     "Ctrl+Shift+I": self._ask_import}
        for key, fn in self.keys.items():
            QShortcut(QKeySequence(key), tab, fn, context=Qt.WidgetWithChildrenShortcut)
        # the same keys when they reach the tab unused (a child without them had the focus)
        self._keys = _KeyFilter(self)
        tab.installEventFilter(self._keys)
        self._filter = _ClickFilter(self)
        tab.view.installEventFilter(self._filter)
        tab.slider.valueChanged.connect(self._on_frame)

    # ------------------------------------------------------------------ state
    def refresh(self) -> None:
        """The tab's tracks changed: names, ranges, enabled tools, the 3D dots."""
        tr = self.tab.tracks
        names = [] if tr is None else list(tr.names)
        if [self.dot_box.itemText(i) for i in range(self.dot_box.count())] != names:
            self.dot_box.blockSignals(True)
            self.dot_box.clear()
            self.dot_box.addItems(names)
            self.dot_box.blockSignals(False)
            self.selected = 0 if names else None
        n = 0 if tr is None else tr.n_frames
        lo = 0 if tr is None else tr.start
        for b in (self.first_box, self.last_box):
            b.setRange(lo, max(lo, lo + n - 1))
        has = tr is not None
        video = has and self.tab.source is not None and tr.positions.shape[2] == 2
        self.fix_button.setEnabled(video)
        self.swap_button.setEnabled(has)
        self.delete_button.setEnabled(has)
        self.next_button.setEnabled(has and bool((tr.flags == DOUBTFUL).any()))
        self._lift_cache.clear()
        self._show_3d()

    def _on_dot_box(self, i: int) -> None:
        self.selected = i if i >= 0 else None

    def select(self, dot: int) -> None:
        self.selected = int(dot)
        self.dot_box.setCurrentIndex(int(dot))

    def start_mode(self, mode: str) -> None:
        tr = self.tab.tracks
        if tr is None or (mode == "fix_start" and not self.fix_button.isEnabled()):
            return
        self.mode, self.picks = mode, []
        if mode == "fix_start":
            self.tab.slider.setValue(tr.start)
            self.hint.setText("Fix start: click the dot to fix")
        else:
            self.hint.setText("Swap: click the first dot")

    def cancel_mode(self) -> None:
        self.mode, self.picks = None, []
        self.hint.setText("")

    # ------------------------------------------------------------------ clicks
    def on_click(self, u: float, v: float, dot: int | None) -> bool:
        """A click (no drag) at image pixel (u, v) on ``dot`` (or None). True: consumed."""
        if self.mode is None:
            if dot is not None:
                self.select(dot)
            return False
        tr = self.tab.tracks
        if self.mode == "fix_start":
            if not self.picks:
                if dot is None:
                    return True
                self.picks.append(dot)
                self.select(dot)
                self.hint.setText(f"Fix start: click the blob that is {tr.names[dot]}")
                return True
            self.fix_start(self.picks[0], (u, v))
            return True
        if dot is None:
            return True
        self.picks.append(dot)
        if len(self.picks) == 1:
            self.hint.setText(f"Swap {tr.names[dot]} with: click the second dot")
            return True
        a, b = self.picks
        self.cancel_mode()
        if a != b:
            self.swap(a, b, self.tab.slider.value())
        return True

    # ------------------------------------------------------------------ the edits
    def _push(self, new, text: str) -> None:
        self.tab.push_tracks(new, text)          # a project edit: saved with the session

    def fix_start(self, dot: int, uv) -> None:
        from app.capture.cleanup import fix_start_assignment

        self.cancel_mode()
        tr = self.tab.tracks
        self._push(fix_start_assignment(self.tab.source, tr, dot, uv),
                   f"Fix the start of dot {tr.names[dot]}")

    def swap(self, a: int, b: int, frame: int) -> None:
        from app.capture.cleanup import swap_identities

        tr = self.tab.tracks
        t = int(np.clip(frame - tr.start, 0, tr.n_frames - 1))
        self._push(swap_identities(tr, a, b, t),
                   f"Swap {tr.names[a]} and {tr.names[b]} from frame {frame}")

    def delete_stretch(self) -> None:
        from app.capture.cleanup import delete_stretch

        tr = self.tab.tracks
        if tr is None or self.selected is None:
            return
        a, b = self.first_box.value() - tr.start, self.last_box.value() - tr.start
        method = self.method_box.currentText()
        self._push(delete_stretch(tr, self.selected, a, b, method),
                   f"Delete {tr.names[self.selected]} frames {a + tr.start}-{b + tr.start}"
                   f" ({method})")

    def next_doubtful(self, backwards: bool = False) -> None:
        from app.capture.cleanup import next_flagged

        tr = self.tab.tracks
        if tr is None:
            return
        hit = next_flagged(tr.flags, self.tab.slider.value() - tr.start, backwards)
        if hit is None:
            self.hint.setText("no doubtful samples")
            return
        t, dot = hit
        self.select(dot)
        self.tab.slider.setValue(tr.start + t)
        self.first_box.setValue(tr.start + t)
        run = tr.flags[t:, dot] == DOUBTFUL
        end = t + (int(np.argmin(run)) - 1 if not run.all() else len(run) - 1)
        self.last_box.setValue(tr.start + end)
        self.hint.setText(f"{tr.names[dot]} doubtful from frame {tr.start + t}")

    def _ask_import(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Import markers", "",
                                              "Markers (*.c3d *.csv)")
        if path:
            self.import_markers(path)

    def import_markers(self, path) -> None:
        from pathlib import Path

        from app.capture.cleanup import markers_to_tracks
        from app.errors import UserError
        from app.io.markers import read_c3d, read_csv
        try:
            if Path(path).suffix.lower() not in (".c3d", ".csv"):
                raise UserError(f"{path}: expected a .c3d or .csv marker file")
            ms = (read_c3d if Path(path).suffix.lower() == ".c3d" else read_csv)(path)
        except UserError as err:
            self.tab.window.show_error("Cannot import the markers", str(err))
            return
        tracks = markers_to_tracks(ms)
        self.tab.slider.setRange(0, tracks.n_frames - 1)
        self.tab.push_imported(tracks, path, f"{Path(path).name}: {len(ms.labels)} markers, "
                               f"{ms.n_frames} frames at {ms.rate:g} Hz (3D, mm; drawn from the "
                               "front)")

    # ------------------------------------------------------------------ drawing
    def show_markers(self, i: int) -> None:
        """Imported 3D markers in the frame view: a front view (x right, y up) of frame i."""
        tr = self.tab.tracks
        t = int(np.clip(i - tr.start, 0, tr.n_frames - 1))
        p = tr.positions
        ok = np.isfinite(p).all(2)
        lo, hi = np.nanmin(p[ok][:, :2], 0), np.nanmax(p[ok][:, :2], 0)
        w, h = 640, 480
        s = 0.85 * min(w / max(hi[0] - lo[0], 1e-6), h / max(hi[1] - lo[1], 1e-6))
        c = (lo + hi) / 2
        uv = np.stack([w / 2 + s * (p[t, :, 0] - c[0]), h / 2 - s * (p[t, :, 1] - c[1])], 1)
        rgb = np.full((h, w, 3), 40, np.uint8)
        self.tab.frame_label.setText(f"frame {i} ({i / tr.fps:.2f} s)")
        self.tab.view.set_frame(rgb, uv, tr.flags[t], tr.names)
        self.tab.strip.frame = t
        self.tab.strip.update()

    def _on_frame(self, _i: int) -> None:
        self._show_3d()

    def dots_3d(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(K, 3) mm and (K,) flags of the current frame's dots for the 3D view, or None."""
        tr = self.tab.tracks
        if tr is None:
            return None
        i = self.tab.slider.value()
        t = i - tr.start
        if not 0 <= t < tr.n_frames:
            return None
        if tr.positions.shape[2] == 3:
            return tr.positions[t], tr.flags[t]
        src = self.tab.source
        if src is None or not src.has_depth or src.camera is None:
            return None
        if t not in self._lift_cache:
            pts = self._lift(t)
            if "to_head" not in self._lift_cache:
                self._lift_cache["to_head"] = self._to_head()
            M = self._lift_cache["to_head"]
            if M is not None:
                pts = pts @ M[0].T + M[1]
            self._lift_cache[t] = pts
        return self._lift_cache[t], tr.flags[t]

    def _lift(self, t: int) -> np.ndarray:
        from app.capture.lift import lift_tracks
        from app.capture.track import Tracks

        tr = self.tab.tracks
        one = Tracks(tr.positions[t:t + 1], tr.flags[t:t + 1], tr.names, tr.fps, tr.start + t)
        return lift_tracks(self.tab.source, one)[0]

    def _to_head(self):
        """(R, t): the camera frame -> the head template's frame, fitted (rigid, Kabsch) from
        the start frame's lifted dots to the layout's dots on the neutral face, so that the
        dots are drawn on the head in the viewer; None when the layout is not known."""
        from app.capture.lift import kabsch
        from app.capture.pipeline import layout_neutral_dots
        from app.capture.track import TRACKED
        from app.errors import UserError

        viewer = getattr(self.tab.window, "viewer", None)
        template = getattr(viewer, "template", None)
        if template is None:
            return None
        try:
            neutral, names = layout_neutral_dots(self.tab.source, template)
        except (UserError, ValueError):
            return None
        tr = self.tab.tracks
        if list(names) != list(tr.names):
            return None
        start = self._lift(0)
        ok = np.isfinite(start).all(1) & (tr.flags[0] == TRACKED)
        if ok.sum() < 4:
            return None
        return kabsch(start[ok], neutral[ok])

    def _show_3d(self) -> None:
        viewer = getattr(self.tab.window, "viewer", None)
        got = self.dots_3d()
        if viewer is None:
            return
        if got is None:
            if self._cloud is not None:
                self._cloud.SetVisibility(False)
                viewer.request_render()
            return
        import pyvista as pv

        from app.views.track_tab import FLAG_COLOURS

        pts, flags = got
        ok = np.isfinite(pts).all(1) & (flags != MISSING)
        lut = np.array([[c.red(), c.green(), c.blue()] for _, c in sorted(FLAG_COLOURS.items())],
                       np.uint8)
        if self._cloud is not None:
            viewer.plotter.remove_actor(self._cloud, render=False)
            self._cloud = None
        if ok.any():
            cloud = pv.PolyData(pts[ok])
            cloud["state"] = lut[flags[ok]]
            self._cloud = viewer.plotter.add_points(cloud, scalars="state", rgb=True,
                                                    point_size=9,
                                                    render_points_as_spheres=True,
                                                    render=False, name="track-dots",
                                                    reset_camera=False)
            self.shown_3d = (pts[ok], flags[ok])
        viewer.request_render()


class _ClickFilter(QObject):
    """Clicks on the frame view without a drag go to the panel (picking, selecting)."""

    def __init__(self, panel: CleanupPanel):
        super().__init__(panel)
        self.panel = panel
        self._press = None

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802 - Qt API
        view = self.panel.tab.view
        if ev.type() == QEvent.MouseButtonPress and ev.button() == Qt.LeftButton:
            self._press = ev.position()
            return self.panel.mode is not None         # no drag while picking
        if ev.type() == QEvent.MouseButtonRelease and ev.button() == Qt.LeftButton \
                and self._press is not None:
            moved = (ev.position() - self._press).manhattanLength() > 3
            self._press = None
            if moved and self.panel.mode is None:
                return False
            u, v = view.to_image(ev.position())
            return self.panel.on_click(u, v, view.dot_at(ev.position()))
        return False


class _KeyFilter(QObject):
    """The panel's keys arriving at the tab as key presses (not taken as shortcuts)."""

    def __init__(self, panel: CleanupPanel):
        super().__init__(panel)
        self.panel = panel

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802 - Qt API
        if ev.type() != QEvent.KeyPress:
            return False
        mods = ev.modifiers() & (Qt.ControlModifier | Qt.ShiftModifier | Qt.AltModifier)
        name = QKeySequence(ev.key() | mods.value).toString()
        fn = self.panel.keys.get(name)
        if fn is None:
            return False
        fn()
        return True


def install_cleanup(tab) -> CleanupPanel:
    """Add the clean-up row to a TrackTab's layout (under its buttons) and return it."""
    panel = CleanupPanel(tab)
    tab.layout().insertWidget(1, panel)
    return panel
