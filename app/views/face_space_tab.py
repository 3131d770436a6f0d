"""The Face Space tab: design a face with PCA and attribute sliders, see its projection onto the
reference persons, save it as a character and export it.

The design (shape and texture coefficients, which population, where it started) is one project
value, ``face_space/design``; the tab follows it (napari style): every change of that value, by a
slider release, a button, undo or redo, redraws the sliders, the head and the projection. While
a slider is dragged the head previews live without touching the project; the release pushes one
undoable command (MakeHuman's drag = one undo step). Keyboard steps on a slider merge into one
undo step per slider.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QRectF, Qt, Signal
from PySide6.QtGui import QColor, QKeySequence, QPainter, QShortcut
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QScrollArea,
    QSlider,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from app.errors import UserError
from app.model.common.commands import DeleteKey, Macro, SetArray, SetValue
from app.views.undo import push

DESIGN_KEY = "face_space/design"
N_SHAPE_SLIDERS = 10
N_TEXTURE_SLIDERS = 6
TICKS_PER_SD = 100
COMPONENT_RANGE_SD = 3.0
POPULATIONS = {"builtin": "Built-in library (40 faces)",
               "ict": "ICT Face Model population (40 faces)",
               "project": "Library stored in the project"}


def build_space(source: str, project, progress=None):
    """The Face Space of a population ("builtin", "ict", "project"), built in a worker."""
    from app.io import face_space_io as fio

    if source == "project":
        from app.io.library_io import PROJECT_KEY

        if project.get_value(PROJECT_KEY) is None:
            raise UserError("this project holds no reference library (build one with "
                            "'viseme-studio library build --project')")
        lib = fio.open_population_library(project=project)
    else:
        lib = fio.open_population_library(ict=source == "ict")
    return fio.face_space_from_library(lib, progress=progress)


# ------------------------------------------------------------------------------------ widgets
class WeightBars(QWidget):
    """Horizontal bars of the projection weights (one per reference person, sum one)."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.weights: dict[str, float] = {}
        self.setMinimumHeight(60)
        self.setToolTip("Weights w_1..w_N of the best affine combination of the reference "
                        "persons (they sum to one; they drive the personalised visemes)")

    def set_weights(self, weights: dict[str, float]) -> None:
        self.weights = dict(weights)
        self.setMinimumHeight(16 * max(1, len(self.weights)) + 4)
        self.update()

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        w = self.width()
        label_w, value_w = 60, 56
        zero = label_w + 0.3 * (w - label_w - value_w)
        span = 0.7 * (w - label_w - value_w)
        for i, (k, v) in enumerate(self.weights.items()):
            y = 2 + 16 * i
            p.setPen(self.palette().text().color())
            p.drawText(QRectF(0, y, label_w - 4, 14), Qt.AlignRight | Qt.AlignVCenter, k)
            x0, x1 = zero, zero + span * float(np.clip(v, -0.43, 1.0))
            p.fillRect(QRectF(min(x0, x1), y + 2, abs(x1 - x0), 10),
                       QColor(70, 140, 220) if v >= 0 else QColor(220, 110, 70))
            p.drawText(QRectF(w - value_w, y, value_w, 14), Qt.AlignRight | Qt.AlignVCenter,
                       f"{v:+.3f}")
        p.setPen(QColor(150, 150, 150))
        p.drawLine(int(zero), 0, int(zero), self.height())
        p.end()


class SdSlider(QWidget):
    """A slider in standard deviations (0.01 SD steps) from ``low_sd`` to ``high_sd`` with its
    value text.

    Signals: ``pressed()``, ``moved(float)`` while dragging, ``released(float)``, and
    ``stepped(float)`` for keyboard / wheel changes (not a drag).
    """

    pressed = Signal()
    moved = Signal(float)
    released = Signal(float)
    stepped = Signal(float)

    def __init__(self, title: str, low_sd: float, high_sd: float, tooltip: str, parent=None):
        super().__init__(parent)
        self.slider = QSlider(Qt.Horizontal)
        #: the exact ends (SD): the end ticks stand for them, not for their rounded values
        self.ends = (float(low_sd), float(high_sd))
        self.slider.setRange(int(round(low_sd * TICKS_PER_SD)),
                             int(round(high_sd * TICKS_PER_SD)))
        self.slider.setPageStep(TICKS_PER_SD // 4)
        self.slider.setSingleStep(5)
        self.slider.setToolTip(tooltip)
        self.title = QLabel(title)
        self.title.setMinimumWidth(70)
        self.value_label = QLabel("")
        self.value_label.setMinimumWidth(130)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.slider, 1)
        lay.addWidget(self.value_label)
        self.slider.sliderPressed.connect(self.pressed.emit)
        self.slider.sliderReleased.connect(lambda: self.released.emit(self.sd()))
        self.slider.valueChanged.connect(self._on_value_change)
        self._quiet = False
        self._tip = tooltip
        #: (low, high) SD the population spans: a value outside is beyond the data, marked
        self.data_range: tuple[float, float] | None = None

    def set_data_range(self, low: float, high: float, text: str | None = None) -> None:
        """The span of the population along this slider (SD); ``text``: the tooltip's sentence
        about it (default: the span in SD)."""
        self.data_range = (float(low), float(high))
        self.slider.setToolTip(f"{self._tip}. " + (text or (
            f"The faces it was learned from span {low:+.2f} to {high:+.2f} SD; beyond that "
            "the face is extrapolated (marked amber)")))

    def beyond_data(self, sd: float | None = None) -> bool:
        """Whether ``sd`` (default: the slider's value) is outside what the population spans."""
        sd = self.sd() if sd is None else sd
        r = self.data_range
        return r is not None and not (r[0] - 1e-9 <= sd <= r[1] + 1e-9)

    def show_value(self, text: str, sd: float) -> None:
        """The value text, amber and marked when it is beyond the data."""
        beyond = self.beyond_data(sd)
        self.value_label.setText(text + (" · beyond the data" if beyond else ""))
        self.value_label.setStyleSheet("color: #d08a00; font-weight: bold" if beyond else "")
        self.value_label.setToolTip("Extrapolated: no face of the population is this far along "
                                    "this slider" if beyond else "")

    def sd(self) -> float:
        v = self.slider.value()
        if v == self.slider.minimum():
            return self.ends[0]
        if v == self.slider.maximum():
            return self.ends[1]
        return v / TICKS_PER_SD

    def set_sd(self, value: float) -> None:
        """Show ``value`` SD without emitting anything (the model drives the slider)."""
        self._quiet = True
        try:
            lo, hi = self.slider.minimum(), self.slider.maximum()
            self.slider.setValue(int(np.clip(round(value * TICKS_PER_SD), lo, hi)))
        finally:
            self._quiet = False

    def _on_value_change(self, _v: int) -> None:
        if self._quiet:
            return
        if self.slider.isSliderDown():
            self.moved.emit(self.sd())
        else:
            self.stepped.emit(self.sd())


# ------------------------------------------------------------------------------------ the tab
class FaceSpaceTab(QWidget):
    """The Face Space tab of :class:`~app.views.main_window.MainWindow`."""

    space_changed = Signal()

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.space = None
        self.source = "builtin"
        self._cs: np.ndarray | None = None
        self._ct: np.ndarray | None = None
        self._shown_texture: np.ndarray | None = None
        self._shown_cs: np.ndarray | None = None
        self._shown_template = None
        self._press_value = None
        self._project = None
        self._job = None
        self.last_projection = None
        self._build_ui()
        self.attach_project(window.project)

    # ------------------------------------------------------------------ layout
    def _build_ui(self) -> None:
        outer = QVBoxLayout(self)
        outer.setContentsMargins(0, 0, 0, 0)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        outer.addWidget(scroll)
        body = QWidget()
        scroll.setWidget(body)
        lay = QVBoxLayout(body)

        pop = QGroupBox("Population")
        pl = QHBoxLayout(pop)
        self.population_combo = QComboBox()
        for key, text in POPULATIONS.items():
            self.population_combo.addItem(text, key)
        self.population_combo.setToolTip("Which registered faces the Face Space is learned from")
        self.build_button = QPushButton("Build Face Space")
        self.build_button.setToolTip("PCA of the population's shapes and textures, attribute "
                                     "directions from their labels (Ctrl+B)")
        self.build_button.clicked.connect(self.build)
        QShortcut(QKeySequence("Ctrl+B"), self, activated=self.build)
        pl.addWidget(self.population_combo, 1)
        pl.addWidget(self.build_button)
        lay.addWidget(pop)
        self.summary_label = QLabel("Build the Face Space to start designing faces.")
        self.summary_label.setWordWrap(True)
        lay.addWidget(self.summary_label)

        start = QGroupBox("Start")
        sl = QVBoxLayout(start)
        row = QHBoxLayout()
        self.start_combo = QComboBox()
        self.start_combo.setToolTip("A person of the population or a character of the project")
        self.start_button = QPushButton("Start from")
        self.start_button.setToolTip("Load this face's coordinates into the sliders")
        self.start_button.clicked.connect(self.start_from_selected)
        row.addWidget(self.start_combo, 1)
        row.addWidget(self.start_button)
        sl.addLayout(row)
        row = QHBoxLayout()
        self.average_button = QPushButton("Average face")
        self.average_button.setToolTip("All coefficients at 0: the mean of the population "
                                       "(Ctrl+0)")
        self.average_button.clicked.connect(self.average_face)
        QShortcut(QKeySequence("Ctrl+0"), self, activated=self.average_face)
        self.random_button = QPushButton("Random face")
        self.random_button.setToolTip("Every coefficient drawn from a normal distribution "
                                      "(seed beside; Ctrl+Shift+R)")
        self.random_button.clicked.connect(self.random_face)
        QShortcut(QKeySequence("Ctrl+Shift+R"), self, activated=self.random_face)
        self.seed_spin = QSpinBox()
        self.seed_spin.setRange(0, 1_000_000)
        self.seed_spin.setToolTip("Random seed of the next random face")
        self.reset_button = QPushButton("Reset")
        self.reset_button.setToolTip("Back to the face the design started from")
        self.reset_button.clicked.connect(self.reset_face)
        for w in (self.average_button, self.random_button, self.seed_spin, self.reset_button):
            row.addWidget(w)
        sl.addLayout(row)
        lay.addWidget(start)

        self.shape_box = QGroupBox("Shape")
        self.shape_form = QFormLayout(self.shape_box)
        lay.addWidget(self.shape_box)
        self.link_check = QCheckBox("Texture follows the shape's gender, age and roundness")
        self.link_check.setToolTip("Moving a shape attribute moves the texture attribute of the "
                                   "same name to the same value (off: shape and texture are "
                                   "designed independently)")
        lay.addWidget(self.link_check)
        self.texture_box = QGroupBox("Texture")
        self.texture_form = QFormLayout(self.texture_box)
        lay.addWidget(self.texture_box)
        self.shape_sliders: dict[str, SdSlider] = {}
        self.texture_sliders: dict[str, SdSlider] = {}

        proj = QGroupBox("Projection onto the reference persons")
        pj = QVBoxLayout(proj)
        self.weight_bars = WeightBars()
        pj.addWidget(self.weight_bars)
        self.residual_label = QLabel("")
        self.residual_label.setWordWrap(True)
        pj.addWidget(self.residual_label)
        self.heatmap_check = QCheckBox("Residual heat map on the head (mm)")
        self.heatmap_check.setToolTip("Colour the skin by the distance of each vertex to the "
                                      "projection (H)")
        self.heatmap_check.setShortcut(QKeySequence("H"))
        self.heatmap_check.toggled.connect(lambda _on: self._show_heatmap())
        pj.addWidget(self.heatmap_check)
        lay.addWidget(proj)

        save = QGroupBox("Character")
        sv = QHBoxLayout(save)
        self.name_edit = QLineEdit("designed")
        self.name_edit.setToolTip("Name of the character in the project (letters, digits, "
                                  "space, _ . -)")
        self.save_button = QPushButton("Save as character")
        self.save_button.setToolTip("Store this face (with its weights) in the project; "
                                    "undoable (Ctrl+Alt+S)")
        self.save_button.clicked.connect(self.save_character)
        QShortcut(QKeySequence("Ctrl+Alt+S"), self, activated=self.save_character)
        self.export_button = QPushButton("Export...")
        self.export_button.setToolTip("Write the head as glTF binary (.glb) or OBJ with its "
                                      "texture PNG (Ctrl+E)")
        self.export_button.clicked.connect(self.export_dialog)
        QShortcut(QKeySequence("Ctrl+E"), self, activated=self.export_dialog)
        sv.addWidget(self.name_edit, 1)
        sv.addWidget(self.save_button)
        sv.addWidget(self.export_button)
        lay.addWidget(save)
        lay.addStretch(1)
        self._set_enabled(False)

    def _set_enabled(self, on: bool) -> None:
        for w in (self.start_combo, self.start_button, self.average_button, self.random_button,
                  self.seed_spin, self.reset_button, self.shape_box, self.texture_box,
                  self.link_check,
                  self.save_button, self.export_button, self.heatmap_check, self.name_edit):
            w.setEnabled(on)

    # ------------------------------------------------------------------ project
    def attach_project(self, project) -> None:
        """Follow ``project`` (called by the main window whenever it opens another one)."""
        self._project = project
        self._refresh_start_list()
        if self.space is not None:
            self._apply_design(project.get_value(DESIGN_KEY))

    @property
    def project(self):
        return self._project

    def on_project_change(self, key: str = "") -> None:
        if key == DESIGN_KEY:
            self._apply_design(self._project.get_value(DESIGN_KEY))
        elif key.startswith("characters/") and key.endswith("/meta"):
            self._refresh_start_list()

    # ------------------------------------------------------------------ building
    def build(self, source: str | None = None) -> None:
        """Build the Face Space of the chosen population in a worker (progress, cancel)."""
        from app.views.workers import run_with_progress

        if self._job is not None and self._job.running:
            return
        if source is not None:
            i = self.population_combo.findData(source)
            if i >= 0:
                self.population_combo.setCurrentIndex(i)
        source = self.population_combo.currentData()
        self.build_button.setEnabled(False)
        self.summary_label.setText("Building the Face Space...")
        self._job = run_with_progress(
            self, "Building the Face Space", build_space, source, self._project,
            on_done=lambda space: self._on_built(source, space), on_error=self._on_build_error,
            on_cancel=self._on_build_cancel)

    def _on_built(self, source: str, space) -> None:
        self.build_button.setEnabled(True)
        self.set_space(space, source)

    def _on_build_error(self, err, _tb: str) -> None:
        self.build_button.setEnabled(True)
        self.summary_label.setText(f"Could not build the Face Space: {err}")
        self.window.show_error("Cannot build the Face Space", str(err))

    def _on_build_cancel(self) -> None:
        self.build_button.setEnabled(True)
        self.summary_label.setText("Building cancelled.")

    def set_space(self, space, source: str = "builtin") -> None:
        """Use ``space`` (a :class:`~app.model.face_space.space.FaceSpace`) for the sliders."""
        self.space = space
        self.source = source
        self._shown_template = None
        s = space.summary()
        text = (f"{s['faces']} faces ({s['reference_persons']} reference persons), "
                f"{s['skin_vertices']} skin vertices. Shape: {s['shape_components']} "
                f"components, {s['shape_components_98']} keep 98 % of the variance.")
        if space.texture is not None:
            text += (f" Texture ({s['texture_size'][0]} px): {s['texture_components']} "
                     f"components, {s['texture_components_98']} keep 98 %.")
        self.summary_label.setText(text)
        self._make_sliders()
        self._refresh_start_list()
        self._set_enabled(True)
        self.texture_box.setEnabled(space.texture is not None)
        self._apply_design(self._project.get_value(DESIGN_KEY))
        self.space_changed.emit()

    def _make_sliders(self) -> None:
        for form, sliders in ((self.shape_form, self.shape_sliders),
                              (self.texture_form, self.texture_sliders)):
            while form.rowCount():
                form.removeRow(0)
            sliders.clear()
        sp = self.space
        for texture, form, sliders, n in (
                (False, self.shape_form, self.shape_sliders, min(N_SHAPE_SLIDERS, sp.n_shape)),
                (True, self.texture_form, self.texture_sliders,
                 min(N_TEXTURE_SLIDERS, sp.n_texture))):
            space = sp.texture if texture else sp.shape
            if space is None:
                continue
            for name, a in space.attributes.items():
                span = sp.label_range(name)
                if span is None:                # no labels stored: 3 SD either side
                    span = (a.from_sd(-COMPONENT_RANGE_SD), a.from_sd(COMPONENT_RANGE_SD))
                self._add_slider(form, sliders, name, a.spec.label, a.to_sd(span[0]),
                                 a.to_sd(span[1]), _attribute_tip(a, span, len(sp.ids)),
                                 texture, span_text=_attribute_span_text(a, span))
            for k in range(n):
                share = 100 * space.explained[k]
                tip = (f"Principal component {k + 1} ({share:.1f} % of the variance), in "
                       "standard deviations")
                self._add_slider(form, sliders, f"pc{k}", f"PC {k + 1}", -COMPONENT_RANGE_SD,
                                 COMPONENT_RANGE_SD, tip, texture)

    def _add_slider(self, form, sliders, key, title, low_sd, high_sd, tip, texture, *,
                    span_text: str | None = None) -> None:
        s = SdSlider(title, low_sd, high_sd, tip)
        s.pressed.connect(lambda: self._on_press())
        s.moved.connect(lambda v, k=key, t=texture: self._on_slider(k, t, v, live=True))
        s.released.connect(lambda v, k=key, t=texture, tt=title: self._on_release(k, t, v, tt))
        s.stepped.connect(lambda v, k=key, t=texture, tt=title: self._on_step(k, t, v, tt))
        span = self._data_span(key, texture)
        if span is not None:
            s.set_data_range(*span, text=span_text)
        sliders[key] = s
        form.addRow(s)

    def _data_span(self, key: str, texture: bool) -> tuple[float, float] | None:
        """(low, high) SD the population spans along slider ``key``: its faces' coefficients
        for a component, their labels for an attribute."""
        sp = self.space
        space = sp.texture if texture else sp.shape
        coef = sp.texture_coefficients if texture else sp.coefficients
        if key.startswith("pc"):
            if coef is None or coef.shape[1] <= int(key[2:]):
                return None
            col = np.asarray(coef)[:, int(key[2:])]
            return float(col.min()), float(col.max())
        a = space.attributes.get(key)
        span = sp.label_range(key)
        if a is None or span is None:
            return None
        return a.to_sd(span[0]), a.to_sd(span[1])

    # ------------------------------------------------------------------ design state
    def design_value(self) -> dict:
        return {"population": self.source, "shape": [float(x) for x in self._cs],
                "texture": None if self._ct is None else [float(x) for x in self._ct],
                "start": getattr(self, "_start", "average")}

    def _apply_design(self, value) -> None:
        """Show the design ``value`` (the project's, or None: the average face)."""
        sp = self.space
        if sp is None:
            return
        ok = (isinstance(value, dict) and value.get("population") == self.source
              and len(value.get("shape") or []) == sp.n_shape
              and (sp.texture is None or len(value.get("texture") or []) == sp.n_texture))
        if ok:
            self._cs = np.array(value["shape"], dtype=float)
            self._ct = None if sp.texture is None else np.array(value["texture"], dtype=float)
            self._start = str(value.get("start", "average"))
        else:
            self._cs = np.zeros(sp.n_shape)
            self._ct = None if sp.texture is None else np.zeros(sp.n_texture)
            self._start = "average"
        self._sync_sliders()
        self._show(live=False)

    def _push_design(self, cs, ct, text: str, *, merge_id: str | None = None, old=None) -> None:
        self._cs = np.asarray(cs, dtype=float)
        self._ct = None if ct is None else np.asarray(ct, dtype=float)
        kwargs = {} if old is None else {"old": old}
        push(self.window.undo_stack, SetValue(self._project, DESIGN_KEY, self.design_value(),
                                              text=text, merge_id=merge_id, **kwargs))

    def _coefficients_with(self, key: str, texture: bool, sd: float):
        """(shape, texture) coefficients with slider ``key`` at ``sd``."""
        sp = self.space
        cs = self._cs.copy()
        ct = None if self._ct is None else self._ct.copy()
        c = ct if texture else cs
        if key.startswith("pc"):
            c[int(key[2:])] = sd
        else:
            attr = (sp.texture if texture else sp.shape).attributes[key]
            value = attr.from_sd(sd)
            c = sp.with_attribute(c, key, value, texture=texture)
            if (not texture and ct is not None and self.link_check.isChecked()
                    and key in sp.texture.attributes):
                ct = sp.with_attribute(ct, key, value, texture=True)
        return (cs, c) if texture else (c, ct)

    # ------------------------------------------------------------------ slider events
    def _on_press(self) -> None:
        self._press_value = self._project.get_value(DESIGN_KEY)
        if self._press_value is None:
            from app.model.common.commands import ABSENT

            self._press_value = ABSENT

    def _on_slider(self, key: str, texture: bool, sd: float, *, live: bool) -> None:
        self._cs, self._ct = self._coefficients_with(key, texture, sd)
        self._sync_sliders(skip=(key, texture))
        self._show(live=live)

    def _on_release(self, key: str, texture: bool, sd: float, title: str) -> None:
        self._on_slider(key, texture, sd, live=True)
        old = self._press_value
        self._press_value = None
        if isinstance(old, dict) and old == self.design_value():
            return                                   # a click that moved nothing
        what = "texture " if texture else ""
        self._push_design(self._cs, self._ct, f"Face Space: {what}{title}", old=old)

    def _on_step(self, key: str, texture: bool, sd: float, title: str) -> None:
        cs, ct = self._coefficients_with(key, texture, sd)
        what = "texture " if texture else ""
        self._push_design(cs, ct, f"Face Space: {what}{title}",
                          merge_id=f"face-space-{'t' if texture else 's'}-{key}")

    def _sync_sliders(self, skip=None) -> None:
        sp = self.space
        for texture, sliders, c in ((False, self.shape_sliders, self._cs),
                                    (True, self.texture_sliders, self._ct)):
            if c is None:
                continue
            space = sp.texture if texture else sp.shape
            for key, s in sliders.items():
                if key.startswith("pc"):
                    v = float(c[int(key[2:])])
                    s.show_value(f"{v:+.2f} SD", v)
                else:
                    a = space.attributes[key]
                    value = a.predict(c)
                    v = a.to_sd(value)
                    s.show_value(_attribute_text(a, value, v), v)
                if skip != (key, texture):
                    s.set_sd(v)

    # ------------------------------------------------------------------ buttons
    def average_face(self) -> None:
        if self.space is None:
            return
        self._start = "average"
        sp = self.space
        self._push_design(np.zeros(sp.n_shape), None if sp.texture is None else
                          np.zeros(sp.n_texture), "Face Space: average face")

    def random_face(self) -> None:
        if self.space is None:
            return
        seed = self.seed_spin.value()
        cs, ct = self.space.random(seed)
        self._start = f"random:{seed}"
        self.seed_spin.setValue(seed + 1)
        self._push_design(cs, ct, f"Face Space: random face {seed}")

    def reset_face(self) -> None:
        if self.space is None:
            return
        start = getattr(self, "_start", "average")
        if start.startswith("random:"):
            cs, ct = self.space.random(int(start.split(":", 1)[1]))
        elif start == "average":
            cs, ct = np.zeros(self.space.n_shape), (None if self.space.texture is None
                                                    else np.zeros(self.space.n_texture))
        else:
            cs, ct = self._coefficients_of(start)
        self._push_design(cs, ct, "Face Space: reset")

    def _refresh_start_list(self) -> None:
        from app.io.project.characters import list_characters

        current = self.start_combo.currentData()
        self.start_combo.clear()
        if self.space is not None:
            labels = self.space.labels
            for i, pid in enumerate(self.space.ids):
                g = labels.get("gender")
                a = labels.get("age")
                desc = "" if g is None or a is None else (
                    f" - {'male' if g[i] >= 0.5 else 'female'}, {a[i]:.0f} years")
                ref = " (reference)" if pid in self.space.reference_ids else ""
                self.start_combo.addItem(f"{pid}{ref}{desc}", f"person:{pid}")
        if self._project is not None:
            for name in list_characters(self._project):
                self.start_combo.addItem(f"character: {name}", f"character:{name}")
        i = self.start_combo.findData(current)
        if i >= 0:
            self.start_combo.setCurrentIndex(i)

    def _coefficients_of(self, start: str):
        kind, _, name = start.partition(":")
        if kind == "person":
            return self.space.person_coefficients(name)
        from app.io.project.characters import load_character

        ch = load_character(self._project, name, self.space.template)
        return self.space.encode(ch.template)

    def start_from(self, start: str) -> bool:
        """Load ``"person:<id>"`` or ``"character:<name>"`` into the sliders (undoable)."""
        if self.space is None:
            return False
        try:
            cs, ct = self._coefficients_of(start)
        except (UserError, KeyError, ValueError) as err:
            self.window.show_error("Cannot start from this face", str(err))
            return False
        self._start = start
        self._push_design(cs, ct, f"Face Space: start from {start.partition(':')[2]}")
        return True

    def start_from_selected(self) -> None:
        data = self.start_combo.currentData()
        if data:
            self.start_from(str(data))

    # ------------------------------------------------------------------ showing
    def current_blocks(self) -> dict[str, np.ndarray]:
        """The decoded shape of the design: skin, parts and jaw pivots (mm)."""
        return self.space.shape_parts(self._cs)

    def _show(self, *, live: bool) -> None:
        """Put the design on the head, in place (skin, parts and texture follow a drag live);
        when not dragging the projection is recomputed too."""
        sp = self.space
        viewer = self.window.viewer
        if not self.window.owns_view(self):     # drawn when this tab is shown (enter_view)
            self._shown_template = None
            return
        blocks = sp.live_blocks(self._cs) if live else self.current_blocks()
        frame = {k: v for k, v in blocks.items() if k != "jaw_pivots"}
        fresh = self._shown_template is None or viewer.template is not self._shown_template
        if not fresh and np.array_equal(self._shown_cs, self._cs) and (
                self._ct is None or np.array_equal(self._shown_texture, self._ct)):
            if not live:                         # e.g. the push after a drag: already shown
                self._update_projection(blocks["skin"])
            return
        if fresh:
            self._show_template(blocks)
        elif sp.texture is not None and not np.array_equal(self._shown_texture, self._ct):
            if _replace_texture(viewer, sp.texture_image(self._ct)):
                self._shown_texture = self._ct.copy()
            elif not live:
                self._show_template(blocks)
        _show_frame(viewer, frame)
        self._shown_cs = self._cs.copy()
        if not live:
            self._update_projection(blocks["skin"])

    def enter_view(self) -> None:
        """This tab became current: the design comes back into the view."""
        if self.space is not None:
            self._shown_template = None
            self._show(live=False)

    def _show_template(self, blocks) -> None:
        from app.model.face_space.character import template_with_skin

        sp = self.space
        viewer = self.window.viewer
        tex = sp.texture_image(self._ct) if sp.texture is not None else None
        parts = {n: blocks[n] for n, _ in sp.layout[1:-1]}
        t = template_with_skin(sp.template, blocks["skin"], texture=tex, parts=parts,
                               jaw_pivots=blocks["jaw_pivots"], name=f"{sp.template.name}:design")
        camera = viewer.plotter.camera_position if viewer.template is not None else None
        same_topology = (viewer.template is not None
                         and viewer.template.n_vertices == t.n_vertices)
        viewer.set_template(t)
        if camera is not None and same_topology:
            viewer.plotter.camera_position = camera
        self._shown_template = t
        self._shown_texture = None if self._ct is None else self._ct.copy()

    def _update_projection(self, skin: np.ndarray) -> None:
        weights, proj = self.space.project(skin)
        self.last_projection = (weights, proj)
        self.weight_bars.set_weights(weights)
        r = proj.residual
        self.residual_label.setText(
            f"Residual per vertex: RMS {proj.rms:.2f} mm, 95th percentile "
            f"{np.percentile(r, 95):.2f} mm, max {r.max():.2f} mm (hull dimension {proj.rank}).")
        self._show_heatmap()

    def _show_heatmap(self) -> None:
        viewer = self.window.viewer
        if not hasattr(viewer, "set_skin_scalars") or self.last_projection is None \
                or not self.window.owns_view(self):
            return
        if self.heatmap_check.isChecked():
            r = self.last_projection[1].residual
            viewer.set_skin_scalars(r, cmap="inferno", clim=(0.0, max(float(r.max()), 0.5)),
                                    title="mm")
        else:
            viewer.set_skin_scalars(None)

    # ------------------------------------------------------------------ characters
    def current_character(self, name: str | None = None):
        """The design as a :class:`~app.model.face_space.character.Character`."""
        name = name if name is not None else self.name_edit.text().strip()
        return self.space.character(name, self._cs, self._ct,
                                    source=f"designed in Face Space ({self.space.source})")

    def save_character(self) -> bool:
        """Store the design as a character of the project: one undo step."""
        from app.io.project.characters import character_entries, character_keys

        if self.space is None:
            return False
        try:
            ch = self.current_character()
        except (UserError, ValueError) as err:
            self.window.show_error("Cannot save the character", str(err))
            return False
        entries = character_entries(ch)
        cmds = [DeleteKey(self._project, k) for k in character_keys(self._project, ch.name)
                if k not in entries]
        for k, (kind, v) in entries.items():
            cmds.append(SetValue(self._project, k, v) if kind == "value"
                        else SetArray(self._project, k, v))
        push(self.window.undo_stack, Macro(f"Save character {ch.name}", cmds))
        self.window.statusBar().showMessage(f"Saved character {ch.name} in the project", 5000)
        return True

    def export_to(self, path: str | Path) -> list[Path]:
        """Write the design's head to ``path`` (.glb, or .obj with .mtl and a texture PNG)."""
        from app.export.character import export_character

        ch = self.current_character(self.name_edit.text().strip() or "designed")
        return export_character(ch.template, path, name=ch.name)

    def export_dialog(self) -> None:
        if self.space is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, "Export head", f"{self.name_edit.text()}.glb",
                                              "glTF binary (*.glb);;OBJ with texture (*.obj)")
        if not path:
            return
        try:
            written = self.export_to(path)
        except (UserError, OSError, ValueError) as err:
            self.window.show_error("Cannot export", str(err))
            return
        self.window.statusBar().showMessage(f"Exported {', '.join(p.name for p in written)}",
                                            5000)


def _show_frame(viewer, frame: dict[str, np.ndarray]) -> None:
    """Show skin and parts ``{"skin": (n, 3), part: (k, 3)}`` mm in the viewer, in place."""
    if hasattr(viewer, "set_frame"):
        viewer.set_frame(frame)
        return
    meshes = getattr(viewer.head, "part_meshes", None) or {}
    for name, mesh in meshes.items():            # a viewer without set_frame: move the parts
        if name in frame and mesh.n_points == len(frame[name]):
            mesh.points = np.asarray(frame[name], dtype=float)
    viewer.set_skin(frame["skin"])


def _replace_texture(viewer, image: np.ndarray) -> bool:
    """Swap the skin texture of the head shown in ``viewer`` in place (no rebuild, so it can
    follow a slider live). False when the viewer's head does not allow it."""
    import pyvista as pv

    head = getattr(viewer, "head", None)
    actor = getattr(head, "skin_actor", None)
    if head is None or actor is None or getattr(head, "_texture", None) is None:
        return False
    tex = pv.Texture(np.ascontiguousarray(image))
    tex.interpolate = True
    head._texture = tex
    if actor.GetTexture() is not None:
        actor.SetTexture(tex)
    if hasattr(viewer, "_request_render"):
        viewer._request_render()
    else:
        viewer.plotter.render()
    return True


def _attribute_text(a, value: float, sd: float) -> str:
    """The value beside an attribute slider: in the label's unit first (years), then in SD."""
    if a.spec.unit:
        return f"{value:.0f} {a.spec.unit}  ({sd:+.2f} SD)"
    if a.name == "gender":
        return f"{value:.2f} (0 {a.spec.low}, 1 {a.spec.high})  ({sd:+.2f} SD)"
    return f"{value:+.2f}  ({sd:+.2f} SD)"


def _label(value: float, unit: str) -> str:
    return f"{value:.1f}".rstrip("0").rstrip(".") + (f" {unit}" if unit else "")


def _attribute_span_text(a, span: tuple[float, float]) -> str:
    """The tooltip's sentence about the span of an attribute slider (label units)."""
    return (f"The slider spans the faces it was learned from: {_label(span[0], a.spec.unit)} "
            f"({a.spec.low}) to {_label(span[1], a.spec.unit)} ({a.spec.high}); a face the "
            "model puts outside that is extrapolated (marked amber)")


def _attribute_tip(a, span: tuple[float, float], n_faces: int) -> str:
    """The tooltip of an attribute slider: what it is, in its unit, and the population's mean
    and SD."""
    unit = f" in {a.spec.unit}" if a.spec.unit else ""
    return (f"{a.spec.label}{unit}, {a.spec.low} to {a.spec.high}, learned from the labels of "
            f"{n_faces} faces (mean {_label(a.mean, a.spec.unit)}, 1 SD = "
            f"{_label(a.sd, a.spec.unit)}); the other attributes stay as they are")
