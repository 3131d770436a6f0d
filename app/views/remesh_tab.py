"""The Remesh tab: fit the head template to a 3D scan, correct landmarks by hand, accept the fit.

A technician opens a scan (a cylindrical scan or a head mesh; the mesh's units and up axis are
guessed and shown with a one-click fix), the fit runs in a worker, the landmarks appear in the
viewer (coloured by confidence, labelled) and in a table (confidence, error). Dragging a
landmark sphere, or selecting a landmark and pressing P over the scan, moves it onto the scan
surface and re-fits at once; every move is an undo step (the landmarks are a project value,
``remesh/landmarks``). *Accept* stores the fitted head as a character in the project.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QEvent, Qt, QTimer
from PySide6.QtGui import QColor, QKeySequence, QShortcut
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QFileDialog,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.io.project.document import register_value_schema
from app.io.project.file_refs import check_ref, file_ref, resolve_ref
from app.model.common.commands import DeleteKey, Macro, SetArray, SetValue
from app.model.remesh.features import FEATURE_NAMES

LANDMARKS_KEY = "remesh/landmarks"
SCAN_KEY = "remesh/scan"
#: where the fit's alignment ended: with the scan and the landmarks it makes the same fit again
FIT_STATE_KEY = "remesh/fit_state"
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
_UNSET = object()


def _check_landmarks(value) -> str | None:
    if not isinstance(value, dict):
        return "expected {feature point: [x, y, z]}"
    for k, v in value.items():
        if not isinstance(v, list) or len(v) != 3 or not all(
                isinstance(c, int | float) and not isinstance(c, bool) and np.isfinite(c)
                for c in v):
            return f"{k}: expected three finite numbers (mm)"
    return None


def _check_scan(value) -> str | None:
    problem = check_ref(value)
    if problem:
        return problem
    for k, allowed in (("unit", ("m", "cm", "mm", "in")), ("up", AXES), ("forward", AXES)):
        if value.get(k) is not None and value[k] not in allowed:
            return f"field {k!r} must be one of {', '.join(allowed)} or null"
    return None


register_value_schema(LANDMARKS_KEY, _check_landmarks)
register_value_schema(SCAN_KEY, _check_scan)


def _check_fit_state(value) -> str | None:
    if not isinstance(value, dict) or not isinstance(value.get("x"), list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
            for v in value["x"]) or not isinstance(value.get("names"), list) or not all(
            isinstance(n, str) for n in value["names"]):
        return "expected {x: finite numbers, names: feature point names}"
    return None


register_value_schema(FIT_STATE_KEY, _check_fit_state)


def _prepare(source, unit, up, forward, template, overrides, *, progress, warm=None):
    """Worker: load (a path) or take (a scan), detect, fit (continuing from the alignment state
    ``warm`` of an earlier fit of the same scan). Returns (scan, guess, session, result)."""
    from app.io.scans.load import load_any_scan
    from app.model.remesh.fit import RemeshSession

    progress(0.05, "reading the scan")
    if isinstance(source, str | Path):
        scan, guess = load_any_scan(source, unit=unit, up=up, forward=forward)
    else:
        scan, guess = source, None
    session = RemeshSession(template, scan, progress=progress)
    try:
        session.warm_start(warm)
    except (ValueError, KeyError, TypeError):
        session.warm_start(None)                 # a damaged state: fit afresh
    result = session.fit(overrides, progress=progress, texture=True)
    return scan, guess, session, result


def _refit(session, overrides, *, progress):
    return session.fit(overrides, progress=progress)


def _start(tab, title, fn, *args, **kwargs):
    """Run ``fn`` in a worker with Python's cyclic garbage collector paused: collected in the
    worker thread, garbage from closed windows (VTK render windows, Qt objects) would be
    destroyed off the GUI thread while it renders. Collected here first, resumed when done."""
    import gc

    from app.views.workers import run_with_progress

    gc.collect()
    gc.disable()
    done, error, cancel = kwargs.pop("on_done"), kwargs.pop("on_error"), kwargs.pop("on_cancel")

    def resume(cb):
        def call(*a):
            gc.enable()
            cb(*a)
        return call

    return run_with_progress(tab, title, fn, *args, on_done=resume(done), on_error=resume(error),
                             on_cancel=resume(cancel), **kwargs)


class RemeshTab(QWidget):
    """The Remesh page of the main window (see the module docstring)."""

    #: project values that reference files (made relative to the project when it is saved)
    FILE_REF_KEYS = (SCAN_KEY,)

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.scan = None
        self.guess = None
        self.session = None
        self.result = None
        self.selected: str | None = None
        self._job = None
        self._pending = False
        self._fitted_overrides: dict | None = None
        self._source = None
        self._project = None
        self._template = None          # the template the fit is made on (the project's)
        self._loaded = None            # the project's scan value shown now
        self._resync = False           # the project's scan changed while a fit ran
        self._sync_timer = QTimer(self)
        self._sync_timer.setSingleShot(True)
        self._sync_timer.setInterval(0)
        self._sync_timer.timeout.connect(self._sync_from_project)
        from app.render.remesh_view import RemeshScene

        self.scene = RemeshScene(window.viewer.plotter)
        self._build()
        self.attach_project(window.project)
        # the sphere widgets must go before the window (and its render window) does
        window.installEventFilter(self)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt API
        if obj is self.window and event.type() == QEvent.Close:
            self.scene.disable_dragging()
        return False

    # ------------------------------------------------------------------ layout
    def _build(self) -> None:
        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        self.btn_open = QPushButton("Open Scan...")
        self.btn_open.setToolTip("Open a cylindrical scan (.scan.npz or a range/texture folder) "
                                 "or a head mesh (OBJ, PLY, glTF/GLB) and fit the template "
                                 "(Ctrl+Shift+O)")
        self.btn_open.setShortcut(QKeySequence("Ctrl+Shift+O"))
        self.btn_open.clicked.connect(self.open_scan_dialog)
        self.btn_fit = QPushButton("Re-fit")
        self.btn_fit.setToolTip("Fit again with the current landmarks (F5)")
        self.btn_fit.setShortcut(QKeySequence("F5"))
        self.btn_fit.clicked.connect(self.refit)
        self.btn_accept = QPushButton("Accept as Character...")
        self.btn_accept.setToolTip("Store the fitted head (skin, eyes, teeth, jaw pivots, "
                                   "texture) as a character in the project; undoable")
        self.btn_accept.clicked.connect(self.accept_dialog)
        for b in (self.btn_open, self.btn_fit, self.btn_accept):
            row.addWidget(b)
        lay.addLayout(row)

        # import guess with its one-click fix
        box = QGroupBox("Scan")
        g = QGridLayout(box)
        self.lbl_scan = QLabel("No scan open.")
        self.lbl_scan.setWordWrap(True)
        g.addWidget(self.lbl_scan, 0, 0, 1, 4)
        self.cmb_unit = QComboBox()
        self.cmb_unit.addItems(["m", "cm", "mm", "in"])
        self.cmb_unit.setToolTip("Units of the mesh file (guessed from the head's size)")
        self.cmb_up = QComboBox()
        self.cmb_up.addItems(AXES)
        self.cmb_up.setToolTip("File axis that points up (guessed from the face)")
        self.cmb_fwd = QComboBox()
        self.cmb_fwd.addItems(AXES)
        self.cmb_fwd.setToolTip("File axis the face looks along (guessed from the nose)")
        self.btn_fix = QPushButton("Apply")
        self.btn_fix.setToolTip("Re-import the mesh with these units and axes and fit again")
        self.btn_fix.clicked.connect(self.apply_import_fix)
        for k, (lbl, w) in enumerate((("units", self.cmb_unit), ("up", self.cmb_up),
                                      ("front", self.cmb_fwd))):
            g.addWidget(QLabel(lbl), 1, k)
            g.addWidget(w, 2, k)
        g.addWidget(self.btn_fix, 2, 3)
        self._import_widgets = []
        for r in (1, 2):
            for c in range(4):
                item = g.itemAtPosition(r, c)
                if item is not None and item.widget() is not None:
                    self._import_widgets.append(item.widget())
        self._set_import_enabled(False)
        lay.addWidget(box)

        vis = QHBoxLayout()
        self.chk_scan = QCheckBox("Scan")
        self.chk_scan.setChecked(True)
        self.chk_scan.setToolTip("Show the scan surface")
        self.chk_fit = QCheckBox("Fit")
        self.chk_fit.setChecked(True)
        self.chk_fit.setToolTip("Show the fitted template")
        self.chk_side = QCheckBox("Side by side")
        self.chk_side.setChecked(True)
        self.chk_side.setToolTip("Draw the scan beside the fit instead of over it")
        self.chk_heat = QCheckBox("Heat map")
        self.chk_heat.setChecked(True)
        self.chk_heat.setToolTip("Colour the fit by its distance to the scan (mm, blue inside, "
                                 "red outside, grey: no scan data)")
        for c in (self.chk_scan, self.chk_fit, self.chk_side, self.chk_heat):
            c.toggled.connect(self._on_visibility_change)
            vis.addWidget(c)
        vis.addStretch(1)
        lay.addLayout(vis)
        self.lbl_fit = QLabel("")
        self.lbl_fit.setWordWrap(True)
        self.lbl_fit.setMinimumHeight(48)
        self.lbl_fit.setAlignment(Qt.AlignTop | Qt.AlignLeft)
        lay.addWidget(self.lbl_fit)

        self.table = QTableWidget(0, 5)
        self.table.setHorizontalHeaderLabels(["point", "what", "found by", "confidence",
                                              "error (mm)"])
        self.table.setSelectionBehavior(QAbstractItemView.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.setToolTip("Landmarks: select one, then drag its sphere in the view or press "
                              "P over the scan to move it there")
        self.table.itemSelectionChanged.connect(self._on_selection_change)
        lay.addWidget(self.table, 1)
        self.btn_reset = QPushButton("Reset Landmark")
        self.btn_reset.setToolTip("Give the selected landmark back to the automatic detection")
        self.btn_reset.clicked.connect(self.reset_selected)
        lay.addWidget(self.btn_reset)
        self._pick = QShortcut(QKeySequence("P"), self.window.viewer)
        self._pick.activated.connect(self._pick_under_cursor)

    def _set_import_enabled(self, on: bool) -> None:
        """The units/axes fix is for meshes only: hidden for cylindrical scans."""
        for w in getattr(self, "_import_widgets", []):
            w.setVisible(on)

    # ------------------------------------------------------------------ project
    def attach_project(self, project) -> None:
        """Follow ``project``: its scan (if any) is opened again and fitted with its landmarks."""
        self._project = project
        self._loaded = _UNSET                 # whatever the project holds: shown anew
        self._sync_from_project()

    def overrides(self) -> dict[str, np.ndarray]:
        raw = self.window.project.get_value(LANDMARKS_KEY, {}) or {}
        return {k: np.asarray(v, dtype=float) for k, v in raw.items()}

    def on_project_change(self, key: str = "") -> None:
        if key == SCAN_KEY:
            self._sync_timer.start()     # with the landmarks of the same edit (one macro)
        elif key == LANDMARKS_KEY and self.session is not None and not self._sync_timer.isActive():
            self.refit()

    def _sync_from_project(self) -> None:
        """Show the project's scan: opened and fitted when it is another one than shown, gone
        when the project has none (an undo of opening it)."""
        self._sync_timer.stop()
        value = self._project.get_value(SCAN_KEY) if self._project is not None else None
        if value == self._loaded:
            return
        if self._job is not None and self._job.running:
            self._resync = True
            self._job.cancel()
            return
        self._loaded = value
        if value is None:
            if isinstance(self._source, str | Path) or self._source is None:
                self._clear()
            return
        path = resolve_ref(value, self._project.path)
        if not path.exists():
            self._clear()
            self.lbl_scan.setText(f"The scan of this project is missing: {path} (stored as "
                                  f"{value.get('relative') or value['path']}). Open it again "
                                  "where it is now (Open Scan...); its landmarks are kept.")
            return
        self._start_fit(str(path), value.get("unit"), value.get("up"), value.get("forward"))

    def _clear(self) -> None:
        self.scene.clear()
        self.scan = self.guess = self.session = self.result = None
        self._source = None
        self.table.setRowCount(0)
        self.lbl_scan.setText("No scan open.")
        self.lbl_fit.setText("")
        self._set_import_enabled(False)
        if self.window.owns_view(self):
            self.window.show_scene(force=True)

    # ------------------------------------------------------------------ scan in
    def open_scan_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Open Scan", "", "Scans and meshes (*.npz *.obj *.ply *.gltf *.glb);;All (*)")
        if path:
            self.load_scan(path)

    def load_scan(self, source, *, unit=None, up=None, forward=None):
        """Open a scan file or mesh (``source`` a path: stored in the project, relative to it)
        or take a CylindricalScan (not stored), then fit. Opening another scan clears the
        landmarks placed on the previous one (the same undo step); the same scan again keeps
        them."""
        from app.views.undo import push

        if not isinstance(source, str | Path):
            self._start_fit(source, unit, up, forward)
            return self._job
        project = self.window.project
        value = {**file_ref(source, project.path), "unit": unit, "up": up, "forward": forward}
        old = project.get_value(SCAN_KEY)
        same = old is not None and resolve_ref(old, project.path) == Path(value["path"]) and all(
            old.get(k) == value[k] for k in ("unit", "up", "forward"))
        if same:
            self._loaded = None                # fit it again, with the landmarks kept
            self._sync_from_project()
            return self._job
        cmds = [SetValue(project, SCAN_KEY, value)]
        if project.get_value(LANDMARKS_KEY):
            cmds.append(SetValue(project, LANDMARKS_KEY, {}))
        if project.get_value(FIT_STATE_KEY) is not None:
            cmds.append(DeleteKey(project, FIT_STATE_KEY))
        self.result = None
        push(self.window.undo_stack, Macro(f"Open scan {Path(source).name}", cmds))
        self._sync_from_project()              # now, not when the event loop runs
        return self._job

    def _start_fit(self, source, unit, up, forward) -> None:
        self._source = source
        self.session = None
        self.result = None
        self.scene.clear()
        self._template = self.window.project_template()
        stored = isinstance(source, str | Path)
        ov = self.overrides() if stored else {}
        warm = self.window.project.get_value(FIT_STATE_KEY) if stored else None
        self._job = _start(
            self, "Fitting the template", _prepare, source, unit, up, forward,
            self._template, ov, warm=warm,
            on_done=lambda out, ov=ov: self._on_prepared(out, ov),
            on_error=self._on_error, on_cancel=self._on_prepare_cancelled)

    def _on_prepare_cancelled(self) -> None:
        self._job = None
        self.lbl_fit.setText("Fit cancelled.")
        self._after_job()

    def _after_job(self) -> None:
        if self._resync:
            self._resync = False
            self._loaded = _UNSET              # whatever the project holds now: shown anew
            self._sync_from_project()

    def apply_import_fix(self) -> None:
        if isinstance(self._source, str | Path):
            self.load_scan(self._source, unit=self.cmb_unit.currentText(),
                           up=self.cmb_up.currentText(), forward=self.cmb_fwd.currentText())

    def _on_prepared(self, out, ov=None) -> None:
        self.scan, self.guess, self.session, self.result = out
        self._job = None
        self._fitted_overrides = dict(ov or {})
        if self._resync:
            self._after_job()
            return
        now = self.overrides()
        if ov is not None and (now.keys() != ov.keys() or any(
                not np.allclose(now[k], ov[k]) for k in ov)):
            QTimer.singleShot(0, self.refit)    # landmarks moved while this fit ran
        from app.io.scans.load import coverage_report

        cov = coverage_report(self.scan)
        text = f"{self.scan.shape[1]} angles x {self.scan.shape[0]} heights; {cov['message']}."
        if self.guess is not None:
            text = f"Mesh: {self.guess.describe()}. " + text
            if self.guess.notes:
                text += " " + " ".join(self.guess.notes)
            for cmb, val in ((self.cmb_unit, self.guess.unit), (self.cmb_up, self.guess.up),
                             (self.cmb_fwd, self.guess.forward)):
                cmb.setCurrentText(val)
        self._set_import_enabled(self.guess is not None)
        self.lbl_scan.setText(text)
        self._place_scan()
        self._show_result()
        if self.window.owns_view(self):
            self._hide_head()
            self.window.viewer.plotter.reset_camera()
            self.window.viewer.request_render()

    # ------------------------------------------------------------------ the shared 3D view
    def _hide_head(self) -> None:
        """The scan and the fit stand in for the head while this tab is shown."""
        viewer = self.window.viewer
        if viewer.head is not None:
            viewer.head.set_skin_visible(False)
            for name in viewer.template.parts:
                viewer.head.set_part_visible(name, False)

    def enter_view(self) -> None:
        """This tab became current: its scan, fit and landmarks come back (the head hidden)."""
        self._pick.setEnabled(True)
        self.scene.set_shown(True)
        if self.scan is None:
            return
        self._hide_head()
        if self.result is not None:
            self.scene.enable_dragging(self.result.landmarks, self.move_landmark)

    def leave_view(self) -> None:
        """Another tab takes the view: the scan, fit, landmarks and their handles go out."""
        self._pick.setEnabled(False)
        self.scene.disable_dragging()
        self.scene.set_shown(False)

    def _on_error(self, err, _tb: str) -> None:
        self._job = None
        self.window.show_error("Cannot fit the scan", str(err))
        self.lbl_fit.setText(f"Fit failed: {err}")
        self._after_job()

    # ------------------------------------------------------------------ fit
    def refit(self, wait: bool = False) -> None:
        """Fit again with the project's landmarks (in a worker; a newer request cancels an
        older one). ``wait``: block until done (scripts and tests)."""
        if self.session is None:
            return
        if self._job is not None and self._job.running:
            self._pending = True
            self._job.cancel()
            return
        ov = self.overrides()
        self.lbl_fit.setText("Fitting...")
        self._job = _start(self, "Re-fitting", _refit, self.session, ov,
                                      on_done=lambda r, ov=ov: self._on_refit(r, ov),
                                      on_error=self._on_error,
                                      on_cancel=self._on_refit_cancelled, show_dialog=False)

    def _on_refit(self, result, ov) -> None:
        self._job = None
        self.result = result
        self._fitted_overrides = ov
        self._show_result()
        if self._pending:
            self._pending = False
            self.refit()

    def _on_refit_cancelled(self) -> None:
        self._job = None
        if self._pending:
            self._pending = False
            self.refit()

    def busy(self) -> bool:
        return self._job is not None and self._job.running

    def _show_result(self) -> None:
        res = self.result
        if res is None:
            return
        if isinstance(self._source, str | Path) and self.session.alignment_state is not None:
            # kept with the project (not an edit): reopened, the same fit comes back
            self.window.set_value_quietly(FIT_STATE_KEY, self.session.alignment_state)
        dist = self.session.radial_offset(res.skin_scan)
        self.scene.set_fit(self._template, res.skin_scan, dist)
        self.scene.set_landmarks(res.landmarks, res.landmark_error, self.selected)
        if self.window.owns_view(self):
            self.scene.enable_dragging(res.landmarks, self.move_landmark)
        else:
            self.scene.set_shown(False)
        self._fill_table()
        proj = res.projected
        d = np.abs(dist[np.isfinite(dist)])
        t = sum(v for k, v in res.timings.items() if k not in ("prepare", "features"))
        verdict = res.verdict
        text = (f"{100 * proj.mean():.0f}% of the skin on the scan; distance to the scan mean "
                f"{d.mean():.2f} mm, 95% within {np.percentile(d, 95):.2f} mm; fit {t:.2f} s."
                + (" " + "; ".join(res.warnings) if res.warnings else ""))
        if verdict is not None:
            # a poor fit says so first, in red, with the landmarks to drag (worst first)
            text = f"{verdict.message(FEATURE_NAMES)}.\n{text}"
            self.lbl_fit.setStyleSheet("" if verdict.ok else "color: #b00020;")
        self.lbl_fit.setText(text)
        self.window.viewer.request_render()

    def _fill_table(self) -> None:
        res = self.result
        verdict = res.verdict
        names = sorted(res.landmarks, key=lambda n: [int(x) for x in n.split(".")])
        if verdict is not None and not verdict.ok:
            names = [k for k, _c in verdict.worst]          # worst first: drag these
        weak = set(verdict.weak) if verdict is not None else set()
        self.table.blockSignals(True)
        self.table.setRowCount(len(names))
        for r, n in enumerate(names):
            f = res.landmarks[n]
            cells = [n, FEATURE_NAMES.get(n, ""), "you" if f.cue == "user" else f.cue,
                     f"{f.confidence:.2f}", f"{res.landmark_error.get(n, 0.0):.2f}"]
            for c, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if c == 3:
                    item.setToolTip("about the chance that the landmark is within 5 mm of the "
                                    "true point; below 0.5 check it")
                if n in weak:
                    item.setBackground(QColor(255, 214, 214))
                self.table.setItem(r, c, item)
            if n == self.selected:
                self.table.selectRow(r)
        self.table.blockSignals(False)

    # ------------------------------------------------------------------ landmark edits
    def _on_selection_change(self) -> None:
        rows = self.table.selectionModel().selectedRows()
        self.selected = self.table.item(rows[0].row(), 0).text() if rows else None
        if self.result is not None:
            self.scene.set_landmarks(self.result.landmarks, self.result.landmark_error,
                                     self.selected)
            self.window.viewer.plotter.render()

    def snap(self, p: np.ndarray) -> np.ndarray:
        """A point moved onto the scan surface along its cylinder ray (kept if no data there)."""
        s = self.scan
        a, y, _r = s.cylindrical_coords(np.asarray(p, dtype=float).reshape(1, 3))[0]
        r = s.radius_at(np.array([a]), np.array([y]))[0]
        if not np.isfinite(r):
            near = self.scene.pick_on_scan(p)
            return np.asarray(p, dtype=float) if near is None else near
        return np.array([s.axis_x + r * np.sin(a), y, s.axis_z + r * np.cos(a)])

    def move_landmark(self, name: str, position) -> None:
        """Move landmark ``name`` to ``position`` (mm, scan frame; snapped onto the scan) as one
        undo step; the fit updates."""
        from app.views.undo import push

        if self.scan is None:
            return
        p = self.snap(position)
        cur = dict(self.window.project.get_value(LANDMARKS_KEY, {}) or {})
        cur[name] = [round(float(c), 4) for c in p]
        self.selected = name
        push(self.window.undo_stack, SetValue(self.window.project, LANDMARKS_KEY, cur,
                                              text=f"Move landmark {name}"))

    def reset_selected(self) -> None:
        from app.views.undo import push

        cur = dict(self.window.project.get_value(LANDMARKS_KEY, {}) or {})
        if self.selected in cur:
            del cur[self.selected]
            push(self.window.undo_stack, SetValue(self.window.project, LANDMARKS_KEY, cur,
                                                  text=f"Reset landmark {self.selected}"))

    def _pick_under_cursor(self) -> None:
        if self.selected is None or self.scan is None:
            return
        plotter = self.window.viewer.plotter
        pos = plotter.mapFromGlobal(plotter.cursor().pos())
        picker = __import__("vtk").vtkCellPicker()
        h = plotter.height()
        if picker.Pick(pos.x(), h - pos.y(), 0, plotter.renderer):
            p = np.array(picker.GetPickPosition())
            if self.scene.is_scan_actor(picker.GetActor()):
                p = p - self.scene.scan_offset
            self.move_landmark(self.selected, p)

    def _place_scan(self) -> None:
        """Draw the scan, beside the fit (shifted towards the viewer's right) or over it."""
        side = self.chk_side.isChecked() and self.chk_fit.isChecked()
        width = float(np.ptp(self.result.skin_scan[:, 0])) if self.result is not None else 160.0
        self.scene.scan_offset = np.array([1.25 * width, 0.0, 0.0]) if side else np.zeros(3)
        self.scene.set_scan(self.scan)

    def _on_visibility_change(self, *_args) -> None:
        self.scene.set_visibility(scan=self.chk_scan.isChecked(), fit=self.chk_fit.isChecked(),
                                  heat=self.chk_heat.isChecked())
        if self.scan is not None:
            self._place_scan()
        self._show_result()

    # ------------------------------------------------------------------ accept
    def accept_dialog(self) -> None:
        if self.result is None:
            return
        verdict = self.result.verdict
        if verdict is not None and not verdict.ok:
            from PySide6.QtWidgets import QMessageBox

            answer = QMessageBox.question(
                self, "Poor fit", f"{verdict.message(FEATURE_NAMES)}.\n\nAccept it anyway?",
                QMessageBox.Yes | QMessageBox.No, QMessageBox.No)
            if answer != QMessageBox.Yes:
                return
        default = Path(str(self._source)).name.split(".")[0] if isinstance(
            self._source, str | Path) else "scan"
        name, ok = QInputDialog.getText(self, "Accept as Character", "Character name:",
                                        text=default)
        if ok and name:
            self.accept(name)

    def accept(self, name: str) -> None:
        """Store the fit as character ``name`` in the project (one undo step)."""
        from app.io.project.characters import character_entries, character_keys
        from app.model.remesh.fit import fit_character
        from app.views.undo import push

        res = self.result
        if res is None:
            return
        if res.texture is None:
            res.texture = self.session.fit(self.overrides(), texture=True).texture
        try:
            ch = fit_character(res, self._template, name,
                               source=str(self._source) if isinstance(self._source, str | Path)
                               else "scan")
        except ValueError as err:
            self.window.show_error("Cannot accept the fit", str(err))
            return
        project = self.window.project
        entries = character_entries(ch)
        cmds = []

        for k in character_keys(project, name):
            if k not in entries:
                cmds.append(DeleteKey(project, k))
        for k, (kind, v) in entries.items():
            cmds.append(SetValue(project, k, v) if kind == "value" else SetArray(project, k, v))
        push(self.window.undo_stack, Macro(f"Accept fit as character {name}", cmds))
        self.window.statusBar().showMessage(f"Character {name} stored in the project", 5000)
