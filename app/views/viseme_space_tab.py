"""The Viseme Space tab: build the space, move along its 16 modes, see the visemes.

* **Build** (Ctrl+Shift+B) runs :func:`app.model.viseme_space.space.build_viseme_space` on the
  project's reference library (the built-in one when the project has none) in a worker with
  progress and cancel; the result is stored in the project as one undoable edit. With the source
  "tracked takes" it asks for a folder of takes (recordings, C3D/CSV marker files with their
  phonemes: :func:`app.io.takes.scan_take_folder`) of the library's reference persons and
  learns from the tracked dots instead.
* **Character**: any face of the library; its Face Space weights on the reference persons give
  its personalised visemes.
* **Modes**: one slider per component (-3..+3 SD) shows the point on the character in the 3D
  viewer, and the displacement it causes as a heat map in the small view; ICA or PCA modes.
* **Scatter**: the visemes in any two components, one colour per viseme: reference persons as
  small points, the character's personalised visemes as large points with their 1-SD ellipses.
  Click a large point to show that viseme.
* **Viseme**: show a viseme on the character, personalised or copied from one reference person.

Slider positions, the character and the chosen viseme are view state, not project data.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QColor, QKeySequence, QPainter, QPen, QPolygonF, QShortcut
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QRadioButton,
    QScrollArea,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from app.model.viseme_space.space import VisemePoint

TRACKED = "tracked takes"
SLIDER_STEPS = 100          # slider units per SD
SLIDER_SD = 3.0


def viseme_colour(i: int, n: int) -> QColor:
    return QColor.fromHsv(int(round(360 * i / max(n, 1))) % 360, 190, 215)


class VisemeScatter(QWidget):
    """Viseme points of two components (small: reference persons; large + 1-SD ellipse: the
    character's personalised visemes)."""

    viseme_clicked = Signal(str)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumHeight(240)
        self.setMouseTracking(True)
        self.persons: dict[str, dict[str, VisemePoint]] = {}
        self.personal: dict[str, VisemePoint] = {}
        self.names: list[str] = []
        self.axes = (0, 1)
        self.axis_names = ("", "")
        self.selected = ""
        self._screen: dict[str, QPointF] = {}
        self.setToolTip("Visemes in two components (SD): small points are the reference "
                        "persons, large points with 1-SD ellipses the character's personalised "
                        "visemes; click one to show it")

    def set_data(self, persons, personal, names) -> None:
        self.persons, self.personal, self.names = persons, personal, list(names)
        self.update()

    def set_axes(self, i: int, j: int, names=("", "")) -> None:
        self.axes = (int(i), int(j))
        self.axis_names = names
        self.update()

    def _bounds(self):
        i, j = self.axes
        pts = [p.mean[[i, j]] for v in self.persons.values() for p in v.values()]
        for p in self.personal.values():
            s = np.sqrt(np.diag(p.cov)[[i, j]])
            pts += [p.mean[[i, j]] - s, p.mean[[i, j]] + s]
        if not pts:
            return np.array([-3.0, -3.0]), np.array([3.0, 3.0])
        a = np.array(pts)
        lo, hi = a.min(0), a.max(0)
        pad = 0.08 * np.maximum(hi - lo, 1e-3)
        return lo - pad, hi + pad

    def paintEvent(self, _event) -> None:  # noqa: N802 - Qt API
        qp = QPainter(self)
        qp.setRenderHint(QPainter.Antialiasing)
        qp.fillRect(self.rect(), QColor(250, 250, 252))
        m = 34
        w, h = self.width() - 2 * m, self.height() - 2 * m
        lo, hi = self._bounds()
        i, j = self.axes

        def to_px(x: float, y: float) -> QPointF:
            return QPointF(m + (x - lo[0]) / (hi[0] - lo[0]) * w,
                           m + h - (y - lo[1]) / (hi[1] - lo[1]) * h)

        qp.setPen(QPen(QColor(200, 200, 205), 1))
        qp.drawRect(m, m, w, h)
        if lo[0] < 0 < hi[0]:
            qp.drawLine(to_px(0, lo[1]), to_px(0, hi[1]))
        if lo[1] < 0 < hi[1]:
            qp.drawLine(to_px(lo[0], 0), to_px(hi[0], 0))
        qp.setPen(QColor(60, 60, 70))
        qp.drawText(m, self.height() - 8, f"{i + 1}. {self.axis_names[0]} (SD)")
        qp.save()
        qp.translate(12, m + h)
        qp.rotate(-90)
        qp.drawText(0, 0, f"{j + 1}. {self.axis_names[1]} (SD)")
        qp.restore()
        n = len(self.names)
        col = {v: viseme_colour(k, n) for k, v in enumerate(self.names)}
        for pts in self.persons.values():
            for v, p in pts.items():
                if v in col:
                    qp.setPen(Qt.NoPen)
                    c = QColor(col[v])
                    c.setAlpha(150)
                    qp.setBrush(c)
                    qp.drawEllipse(to_px(*p.mean[[i, j]]), 2.5, 2.5)
        self._screen = {}
        t = np.linspace(0, 2 * np.pi, 49)
        for v, p in self.personal.items():
            if v not in col:
                continue
            c2 = p.cov[np.ix_([i, j], [i, j])]
            evals, evecs = np.linalg.eigh(c2)
            circle = np.stack([np.cos(t), np.sin(t)], axis=1) * np.sqrt(np.maximum(evals, 0))
            ell = p.mean[[i, j]] + circle @ evecs.T
            pen = QPen(col[v], 2.5 if v == self.selected else 1.2)
            qp.setPen(pen)
            qp.setBrush(Qt.NoBrush)
            qp.drawPolygon(QPolygonF([to_px(x, y) for x, y in ell]))
            centre = to_px(*p.mean[[i, j]])
            self._screen[v] = centre
            qp.setBrush(col[v])
            qp.setPen(QPen(QColor(30, 30, 30), 1.5 if v == self.selected else 0.6))
            qp.drawEllipse(centre, 6.0, 6.0)
            if v == self.selected:
                qp.setPen(QColor(40, 40, 50))
                qp.drawText(centre + QPointF(8, -6), v.replace("_", " "))
        qp.end()

    def viseme_at(self, x: float, y: float) -> str:
        """The personalised viseme drawn within 12 px of widget position (x, y), or ""."""
        best, dist = "", 12.0
        for v, c in self._screen.items():
            d = float(np.hypot(c.x() - x, c.y() - y))
            if d < dist:
                best, dist = v, d
        return best

    def mouseMoveEvent(self, event) -> None:  # noqa: N802 - Qt API
        v = self.viseme_at(event.position().x(), event.position().y())
        if v:
            from PySide6.QtWidgets import QToolTip

            QToolTip.showText(event.globalPosition().toPoint(), v.replace("_", " "), self)

    def mousePressEvent(self, event) -> None:  # noqa: N802 - Qt API
        best = self.viseme_at(event.position().x(), event.position().y())
        if best:
            self.viseme_clicked.emit(best)


class VisemeSpaceTab(QWidget):
    """The Viseme Space tab (see the module docstring). ``window``: the MainWindow."""

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.space = None
        self.visemes = None
        self.neutrals = None
        self.library = None
        self._library_project = None
        self._project = None
        self._revision = None
        self.job = None
        self.coords = np.zeros(16)
        self.personal: dict[str, VisemePoint] = {}
        self.weights: dict[str, float] = {}
        self._updating = False

        # the page scrolls when the window is too short for it (nothing squeezed over another)
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        page = QScrollArea()
        page.setWidgetResizable(True)
        page.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        outer.addWidget(page)
        body = QWidget()
        page.setWidget(body)
        lay = QVBoxLayout(body)
        top = QHBoxLayout()
        self.build_button = QPushButton("Build Viseme Space")
        self.build_button.setToolTip("Learn the 16 components from the reference persons' train "
                                     "sentences (dots -> RBF warp -> PCA -> ICA) (Ctrl+Shift+B)")
        self.build_button.clicked.connect(self.build)
        self.source = QComboBox()
        self.source.addItems(["dots", "skin", TRACKED])
        self.source.setToolTip("Train on the ground-truth 3D dots through the RBF warp (as a "
                               "capture measures it), on the ground-truth skin, or on tracked "
                               "takes: a folder of recordings and C3D/CSV marker files with "
                               "their phonemes (asked for when building)")
        top.addWidget(self.build_button)
        top.addWidget(QLabel("from"))
        top.addWidget(self.source)
        top.addStretch(1)
        lay.addLayout(top)
        QShortcut(QKeySequence("Ctrl+Shift+B"), self, activated=self.build)
        self.info = QLabel("No Viseme Space in this project yet: build it.")
        self.info.setWordWrap(True)
        self.info.setObjectName("visemeSpaceInfo")
        self.info.setMinimumHeight(34)
        lay.addWidget(self.info)

        row = QHBoxLayout()
        row.addWidget(QLabel("Character"))
        self.character = QComboBox()
        self.character.setToolTip("The face the modes and visemes are shown on; its Face Space "
                                  "weights on the reference persons personalise its visemes")
        self.character.currentIndexChanged.connect(self._on_character_change)
        row.addWidget(self.character, 1)
        self.ica_button = QRadioButton("ICA modes")
        self.pca_button = QRadioButton("PCA modes")
        self.ica_button.setChecked(True)
        self.ica_button.setToolTip("Sliders move along the independent components")
        self.pca_button.setToolTip("Sliders move along the principal components (whitened), "
                                   "for comparison")
        self._mode_group = QButtonGroup(self)
        self._mode_group.addButton(self.ica_button)
        self._mode_group.addButton(self.pca_button)
        self.ica_button.toggled.connect(self._on_mode_kind_change)
        row.addWidget(self.ica_button)
        row.addWidget(self.pca_button)
        lay.addLayout(row)

        self.weights_label = QLabel("")
        self.weights_label.setWordWrap(True)
        lay.addWidget(self.weights_label)

        sliders = QWidget()
        grid = QGridLayout(sliders)
        grid.setContentsMargins(2, 2, 2, 2)
        grid.setColumnMinimumWidth(0, 200)
        grid.setColumnStretch(1, 1)
        self.sliders: list[QSlider] = []
        self.slider_names: list[QLabel] = []
        self.slider_values: list[QLabel] = []
        for k in range(16):
            name = QLabel(f"{k + 1}.")
            s = QSlider(Qt.Horizontal)
            s.setRange(int(-SLIDER_SD * SLIDER_STEPS), int(SLIDER_SD * SLIDER_STEPS))
            s.valueChanged.connect(lambda v, k=k: self._on_slider_change(k, v))
            s.setToolTip(f"Component {k + 1} of the Viseme Space, in standard deviations "
                         f"(-{SLIDER_SD:g}..+{SLIDER_SD:g} SD); named once the space is built")
            val = QLabel("+0.00")
            val.setMinimumWidth(40)
            grid.addWidget(name, k, 0)
            grid.addWidget(s, k, 1)
            grid.addWidget(val, k, 2)
            self.sliders.append(s)
            self.slider_names.append(name)
            self.slider_values.append(val)
        scroll = QScrollArea()
        scroll.setWidget(sliders)
        scroll.setWidgetResizable(True)
        scroll.setMinimumHeight(180)
        lay.addWidget(scroll, 2)
        buttons = QHBoxLayout()
        self.mean_button = QPushButton("Mean face")
        self.mean_button.setToolTip("All components at 0 SD: the mean speaking face")
        self.mean_button.clicked.connect(lambda: self.set_coords(np.zeros(16)))
        self.rest_button = QPushButton("Neutral")
        self.rest_button.setToolTip("The character's neutral face (no deformation)")
        self.rest_button.clicked.connect(self._show_neutral)
        buttons.addWidget(self.mean_button)
        buttons.addWidget(self.rest_button)
        buttons.addStretch(1)
        lay.addLayout(buttons)

        from pyvistaqt import QtInteractor

        self.heat_view = QtInteractor(self)
        self.heat_view.setMinimumHeight(200)
        self.heat_view.set_background("#f2f3f6")
        self.heat_view.setToolTip("Displacement (mm) of the sliders' point from the mean face, "
                                  "on the character")
        self._heat_mesh = None
        lay.addWidget(self.heat_view, 2)
        self.heat_label = QLabel("")
        lay.addWidget(self.heat_label)

        scat = QGroupBox("Visemes in two components")
        sl = QVBoxLayout(scat)
        axes = QHBoxLayout()
        self.axis_x = QComboBox()
        self.axis_y = QComboBox()
        for c, tip in ((self.axis_x, "Component on the horizontal axis"),
                       (self.axis_y, "Component on the vertical axis")):
            c.setToolTip(tip)
            c.currentIndexChanged.connect(self._on_axes_change)
        axes.addWidget(QLabel("x"))
        axes.addWidget(self.axis_x, 1)
        axes.addWidget(QLabel("y"))
        axes.addWidget(self.axis_y, 1)
        sl.addLayout(axes)
        self.scatter = VisemeScatter()
        self.scatter.viseme_clicked.connect(self._on_scatter_click)
        sl.addWidget(self.scatter)
        lay.addWidget(scat, 3)

        vrow = QHBoxLayout()
        self.viseme = QComboBox()
        self.viseme.setToolTip("Viseme to show on the character")
        self.personal_button = QRadioButton("personalised")
        self.personal_button.setChecked(True)
        self.personal_button.setToolTip("Weighted by the character's Face Space weights")
        self.copied_button = QRadioButton("copied from")
        self.copied_button.setToolTip("One reference person's viseme put on the character")
        self.copy_person = QComboBox()
        self.copy_person.setToolTip("Reference person to copy the viseme from")
        self.show_button = QPushButton("Show")
        self.show_button.setToolTip("Show the viseme on the character (Ctrl+Shift+V)")
        self.show_button.clicked.connect(self.show_viseme)
        QShortcut(QKeySequence("Ctrl+Shift+V"), self, activated=self.show_viseme)
        vrow.addWidget(QLabel("Viseme"))
        vrow.addWidget(self.viseme, 1)
        vrow.addWidget(self.personal_button)
        vrow.addWidget(self.copied_button)
        vrow.addWidget(self.copy_person)
        vrow.addWidget(self.show_button)
        lay.addLayout(vrow)

        window.undo_stack.indexChanged.connect(self._sync_project)
        window.undo_stack.cleanChanged.connect(self._sync_project)
        self._set_enabled(False)
        self._sync_project()

    # ------------------------------------------------------------------ model -> view
    def showEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().showEvent(event)
        self._sync_project()

    def _set_enabled(self, on: bool) -> None:
        for w in (self.character, self.ica_button, self.pca_button, self.mean_button,
                  self.rest_button, self.axis_x, self.axis_y, self.viseme, self.show_button,
                  self.personal_button, self.copied_button, self.copy_person, *self.sliders):
            w.setEnabled(on)

    def _sync_project(self, *_args) -> None:
        """Follow the window's project: (re)load the stored Viseme Space when it changed."""
        from app.io.project.viseme_space import KEY, has_viseme_space, load_viseme_space

        project = self.window.project
        doc = project.get_value(KEY)
        rev = None if doc is None else (id(project), repr(doc.get("info", {}).get(
            "build_seconds")), len(project.array_keys()))
        if project is self._project and rev == self._revision:
            return
        self._project, self._revision = project, rev
        if not has_viseme_space(project):
            self.space = self.visemes = self.neutrals = None
            self.info.setText("No Viseme Space in this project yet: build it (Ctrl+Shift+B).")
            self._set_enabled(False)
            self.scatter.set_data({}, {}, [])
            return
        try:
            self.space, self.visemes, self.neutrals = load_viseme_space(project)
        except Exception as err:   # a broken document: say so, keep the GUI usable
            self.window.show_error("Cannot read Viseme Space", str(err))
            self.space = None
            self._set_enabled(False)
            return
        self._after_load()

    def _lib(self):
        """The project's reference library (the built-in one when the project has none)."""
        from app.io import library_io

        project = self.window.project
        if self.library is None or self._library_project is not project:
            if project.get_value(library_io.PROJECT_KEY) is not None:
                self.library = library_io.load_library_from_project(project)
            else:
                self.library = library_io.build_default_library()
            self._library_project = project
        return self.library

    def _after_load(self) -> None:
        sp = self.space
        info = sp.info
        text = (f"{len(self.visemes.person_ids)} reference persons, {info.get('frames', '?')} "
                f"frames ({info.get('source', '?')}); 16 components explain "
                f"{100 * info.get('variance_explained', 0):.1f} % of the variance")
        w = info.get("warp")
        if w:
            text += (f"; dot warp error face {w['face_mean_mm']:.2f} mm, lips "
                     f"{w['lips_mean_mm']:.2f} mm (mean)")
        if "build_seconds" in info:
            text += f"; built in {info['build_seconds']:.0f} s"
        self.info.setText(text)
        self._updating = True
        try:
            lib = self._lib()
            current = self.character.currentText()
            self.character.clear()
            ids = [p.id for p in lib.persons]
            self.character.addItems(ids)
            default = next((p.id for p in lib.persons if not p.is_reference), ids[0])
            self.character.setCurrentText(current if current in ids else default)
            for c in (self.axis_x, self.axis_y):
                c.clear()
                c.addItems([f"{k + 1}. {n}" for k, n in enumerate(sp.names)])
            self.axis_x.setCurrentIndex(0)
            self.axis_y.setCurrentIndex(min(4, sp.n_components - 1))
            names = self.visemes.viseme_names()
            self.viseme.clear()
            self.viseme.addItems(names)
            self.copy_person.clear()
            self.copy_person.addItems(self.visemes.person_ids)
        finally:
            self._updating = False
        self._set_enabled(True)
        self._relabel_sliders()
        self._on_character_change()

    def _relabel_sliders(self) -> None:
        sp = self.space
        for k, lab in enumerate(self.slider_names):
            if sp is None:
                continue
            if self.ica_button.isChecked():
                lab.setText(f"{k + 1}. {sp.names[k]}")
                mm = float(np.linalg.norm(sp.components[k], axis=1).max())
                tip = f"Independent component {k + 1}: {sp.names[k]}"
            else:
                lab.setText(f"PCA {k + 1} ({100 * sp.explained[k]:.1f} %)")
                mm = float(np.linalg.norm(sp.pca_components[k], axis=1).max())
                tip = f"Principal component {k + 1} ({100 * sp.explained[k]:.2f} % of the variance)"
            self.sliders[k].setToolTip(f"{tip}; -3..+3 SD, at most {mm:.1f} mm per SD")

    # ------------------------------------------------------------------ character
    def character_neutral(self) -> np.ndarray:
        lib = self._lib()
        pid = self.character.currentText() or lib.persons[0].id
        return np.asarray(lib.person(pid).shape, dtype=np.float64)

    def _show_character_in_viewer(self) -> None:
        """The viewer shows the character itself (its texture, eyes and teeth placed for its
        face), so the skin the sliders move fits its parts; the viewer goes back to the
        project's template when the project changes."""
        if not self.window.owns_view(self):
            return
        lib = self._lib()
        pid = self.character.currentText()
        viewer = self.window.viewer
        current = getattr(viewer.template, "name", "")
        if pid and current != f"{lib.template.name}:{pid}":
            viewer.set_template(lib.person_template(pid))

    def _on_character_change(self, *_args) -> None:
        if self._updating or self.space is None:
            return
        from app.model.viseme_space.space import face_space_weights

        t = self._lib().template
        self.weights = face_space_weights(self.neutrals, self.visemes.person_ids,
                                          self.character_neutral(),
                                          vertices=t.regions.get("face"))
        self.personal = self.visemes.personalise(self.weights)
        top = sorted(self.weights.items(), key=lambda kv: -abs(kv[1]))[:5]
        self.weights_label.setText("Face Space weights: " + ", ".join(
            f"{k} {v:+.2f}" for k, v in top) + (" ..." if len(self.weights) > 5 else ""))
        self.scatter.set_data(self.visemes.persons, self.personal, self.visemes.viseme_names())
        self._on_axes_change()
        self._build_heat_view()
        self._show_character_in_viewer()
        self.set_coords(self.coords)

    # ------------------------------------------------------------------ sliders
    def _on_mode_kind_change(self, *_args) -> None:
        self._relabel_sliders()
        self.set_coords(np.zeros(16))

    def set_coords(self, coords: np.ndarray) -> None:
        """Move the sliders to (16,) coordinates (SD) and show that point."""
        self.coords = np.clip(np.asarray(coords, dtype=np.float64), -SLIDER_SD, SLIDER_SD)
        self._updating = True
        try:
            for k, s in enumerate(self.sliders):
                s.setValue(int(round(self.coords[k] * SLIDER_STEPS)))
                self.slider_values[k].setText(f"{self.coords[k]:+.2f}")
        finally:
            self._updating = False
        self._show_point(self.coords)

    def _on_slider_change(self, k: int, value: int) -> None:
        if self._updating:
            return
        self.coords[k] = value / SLIDER_STEPS
        self.slider_values[k].setText(f"{self.coords[k]:+.2f}")
        self._show_point(self.coords)

    def deformation(self, coords: np.ndarray) -> np.ndarray:
        sp = self.space
        return sp.decode(coords) if self.ica_button.isChecked() else sp.pca_decode(coords)

    def _show_point(self, coords: np.ndarray, deformation: np.ndarray | None = None) -> None:
        if self.space is None:
            return
        d = self.deformation(coords) if deformation is None else deformation
        neutral = self.character_neutral()
        if self.window.owns_view(self):
            self.window.viewer.set_skin(neutral + d)
        heat = np.linalg.norm(d - self.space.mean, axis=1)
        if self._heat_mesh is not None:
            self._heat_mesh.points = neutral + d
            self._heat_mesh.point_data["displacement (mm)"] = heat
            self.heat_view.render()
        self.heat_label.setText(f"largest displacement from the mean face: {heat.max():.1f} mm")

    def enter_view(self) -> None:
        """This tab became current: its character and point come back into the view."""
        if self.space is not None:
            self._show_character_in_viewer()
            self._show_point(self.coords)

    def _show_neutral(self) -> None:
        if self.space is not None:
            self._show_point(self.coords, deformation=np.zeros_like(self.space.mean))

    def _build_heat_view(self) -> None:
        from app.render.head import quad_polydata
        from app.render.viseme_render import HEAT_CMAP, face_view

        t = self._lib().template
        self.heat_view.clear()
        mesh = quad_polydata(self.character_neutral(), t.faces)
        mesh.point_data["displacement (mm)"] = np.zeros(t.n_vertices)
        self.heat_view.add_mesh(mesh, scalars="displacement (mm)", cmap=HEAT_CMAP,
                                clim=(0.0, 8.0), smooth_shading=True,
                                scalar_bar_args={"title": "mm", "vertical": True,
                                                 "position_x": 0.85, "height": 0.7})
        self._heat_mesh = mesh
        self.heat_view.enable_lightkit()
        face_view(self.heat_view, t, "three_quarter", height_mm=170.0)

    # ------------------------------------------------------------------ scatter and visemes
    def _on_axes_change(self, *_args) -> None:
        if self.space is None or self._updating:
            return
        i, j = max(self.axis_x.currentIndex(), 0), max(self.axis_y.currentIndex(), 0)
        self.scatter.set_axes(i, j, (self.space.names[i], self.space.names[j]))

    def _on_scatter_click(self, viseme: str) -> None:
        self.viseme.setCurrentText(viseme)
        self.personal_button.setChecked(True)
        self.show_viseme()

    def viseme_point(self) -> VisemePoint | None:
        name = self.viseme.currentText()
        if self.space is None or not name:
            return None
        if self.copied_button.isChecked():
            return self.visemes.copy_from(self.copy_person.currentText()).get(name)
        return self.personal.get(name)

    def show_viseme(self) -> None:
        p = self.viseme_point()
        if p is None:
            return
        if not self.ica_button.isChecked():
            self.ica_button.setChecked(True)
        self.scatter.selected = self.viseme.currentText()
        self.scatter.update()
        d = self.space.decode(p.mean)
        self.set_coords(p.mean)
        self._show_point(p.mean, deformation=d)      # unclipped, beyond the sliders' range too

    # ------------------------------------------------------------------ building
    def build(self) -> None:
        if self.job is not None and self.job.running:
            return
        from app.views.workers import run_with_progress

        lib = self._lib()
        if self.source.currentText() == TRACKED:
            folder = self.ask_take_folder()
            if not folder:
                return
            self.build_button.setEnabled(False)
            self.job = run_with_progress(self, "Building Viseme Space from tracked takes",
                                         _build_tracked_job, lib, folder,
                                         on_done=self._on_built, on_error=self._on_build_error,
                                         on_cancel=lambda: self.build_button.setEnabled(True))
            return
        self.build_button.setEnabled(False)
        self.job = run_with_progress(self, "Building Viseme Space", _build_job, lib,
                                     self.source.currentText(), on_done=self._on_built,
                                     on_error=self._on_build_error,
                                     on_cancel=lambda: self.build_button.setEnabled(True))

    def ask_take_folder(self) -> str:
        """The folder of tracked takes to learn from ("" when the user cancels)."""
        from PySide6.QtWidgets import QFileDialog

        return QFileDialog.getExistingDirectory(
            self, "Folder of tracked takes (recordings, C3D/CSV marker files with phonemes)")

    def _on_built(self, result) -> None:
        from app.io.project.viseme_space import KEY, viseme_space_entries
        from app.model.common.commands import Macro, SetArray, SetValue
        from app.views.undo import push

        self.build_button.setEnabled(True)
        space, vis, neutrals = result
        value, arrays = viseme_space_entries(space, vis, neutrals)
        project = self.window.project
        cmds = [SetArray(project, k, a, text="Build Viseme Space") for k, a in arrays.items()]
        cmds.append(SetValue(project, KEY, value, text="Build Viseme Space"))
        push(self.window.undo_stack, Macro("Build Viseme Space", cmds))
        self._sync_project()

    def _on_build_error(self, err, _tb: str) -> None:
        self.build_button.setEnabled(True)
        self.window.show_error("Cannot build Viseme Space", str(err))


def _build_job(library, source: str, progress=None):
    """Worker: build the space (+ warp errors when from dots) and the reference neutrals."""
    from app.model.viseme_space.space import build_viseme_space
    from app.model.viseme_space.training import WarpErrors

    werr = WarpErrors() if source == "dots" else None
    space, vis = build_viseme_space(library, source=source, progress=progress, warp_errors=werr,
                                    missing="skip" if library.small else "error")
    if werr is not None:
        space.info["warp"] = {k: round(float(v), 4) for k, v in werr.summary().items()}
    neutrals = np.stack([library.person(p).shape for p in vis.person_ids])
    return space, vis, neutrals


def _build_tracked_job(library, folder: str, progress=None):
    """Worker: Viseme Space from the tracked takes in ``folder`` (reference persons of the
    library; see :func:`app.io.takes.scan_take_folder`)."""
    from app.errors import UserError
    from app.io.takes import scan_take_folder, takes_training_data
    from app.model.common.progress import sub_progress
    from app.model.viseme_space.space import fit_viseme_space, one_blas_thread
    from app.model.viseme_space.training import WarpErrors, person_dot_layout

    def person_data(pid: str):
        try:
            person = library.person(pid)
        except KeyError:
            person = None
        if person is None or not person.is_reference:
            raise UserError(f"{pid} is not a reference person of the project's library")
        return person.shape, person_dot_layout(library, pid)

    werr = WarpErrors()
    reports: list = []
    with one_blas_thread():
        data = takes_training_data(scan_take_folder(folder), person_data, library.template,
                                   warp_errors=werr, reports=reports,
                                   progress=sub_progress(progress, 0.0, 0.8), library=library)
    space, vis = fit_viseme_space(data, library.template, missing="skip",
                                  progress=sub_progress(progress, 0.8, 1.0),
                                  info={"source": "tracked", "sentences": "tracked takes",
                                        "library_seed": int(library.seed),
                                        "template": library.template_name})
    if werr.face:
        space.info["warp"] = {k: round(float(v), 4) for k, v in werr.summary().items()}
    space.info["takes"] = [r.to_info() for r in reports]
    neutrals = np.stack([d.neutral for d in data])
    return space, vis, neutrals
