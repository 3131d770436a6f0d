"""The Animate tab's controls and their layout (the behaviour is in :mod:`app.views.animate_tab`).

Rows from the top: the text to speak and New from text; phoneme file, audio + transcript and
frame rate; which performance, spoken by which character with whose visemes; the transport
(play, time, snap); regenerate, export, shortcuts; the timeline; the selected viseme's
inspector; the emotion box; a status line. Narrow enough for the tabs' share of a 1024 px
window; the page scrolls when the window is too short.
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMenu,
    QPushButton,
    QScrollArea,
    QSlider,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from app.model.animation import edits as te
from app.views.animate_controls import build_articulation
from app.views.timeline import TimelineView, component_colour

SLIDER_RANGE = 3.0           # Viseme Space units either side of the viseme's point
SLIDER_STEPS = 300



def build_ui(tab) -> None:
    """Make the controls of ``tab`` (an AnimateTab) as its attributes, wired to its slots."""
    # the page scrolls when the window is too short for it (nothing squeezed over another)
    page = QVBoxLayout(tab)
    page.setContentsMargins(0, 0, 0, 0)
    area = QScrollArea()
    area.setWidgetResizable(True)
    area.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
    page.addWidget(area)
    content = QWidget()
    area.setWidget(content)
    outer = QVBoxLayout(content)
    outer.setContentsMargins(4, 4, 4, 4)

    src = QHBoxLayout()
    tab.text_edit = QLineEdit()
    tab.text_edit.setPlaceholderText("Text to speak, e.g. Hello there, my friend.")
    tab.text_edit.setToolTip("English text: spoken with espeak-ng (its own phone timing), "
                              "turned into visemes (Enter)")
    tab.text_edit.returnPressed.connect(tab.generate_from_text)
    tab.speak_button = QPushButton("New from text")
    tab.speak_button.setToolTip("Make a new performance that speaks the text")
    tab.speak_button.clicked.connect(tab.generate_from_text)
    tab.file_button = QPushButton("Phoneme file...")
    tab.file_button.setToolTip("New performance from a TextGrid, HTK/Festival .lab, "
                                "TSV/CSV (start, end, phone in s) or espeak .pho file")
    tab.file_button.clicked.connect(tab._ask_phoneme_file)
    tab.audio_button = QPushButton("Audio...")
    tab.audio_button.setToolTip("New performance from a recording (WAV/FLAC): with a text "
                                "file of the words spoken in it they are aligned; without "
                                "one (Cancel) the words are recognised from the audio")
    tab.audio_button.clicked.connect(tab._ask_audio_transcript)
    tab.fps_spin = QDoubleSpinBox()
    tab.fps_spin.setRange(1.0, 240.0)
    tab.fps_spin.setValue(25.0)
    tab.fps_spin.setSuffix(" fps")
    tab.fps_spin.setToolTip("Frame rate of new performances (frames per second)")
    tab.text_edit.setMinimumWidth(180)
    src.addWidget(tab.text_edit, 1)
    src.addWidget(tab.speak_button)
    outer.addLayout(src)
    files = QHBoxLayout()
    files.addWidget(tab.file_button)
    files.addWidget(tab.audio_button)
    files.addWidget(tab.fps_spin)
    files.addStretch(1)
    outer.addLayout(files)

    tab.perf_combo = QComboBox()
    tab.perf_combo.setToolTip("The project's performances")
    tab.perf_combo.setMinimumWidth(120)
    tab.perf_combo.activated.connect(lambda i: tab.open_performance(
        tab.perf_combo.itemText(i)))
    tab.visemes_combo = QComboBox()
    # wide enough for "visemes of ref00" however the row is shared
    tab.visemes_combo.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
    tab.visemes_combo.setMinimumContentsLength(16)
    tab.visemes_combo.setToolTip("Whose visemes the face speaks with: its own (personalised "
                                  "from the reference persons) or those captured on one "
                                  "reference person")
    tab.visemes_combo.activated.connect(tab._on_visemes_source)
    tab.character_combo = QComboBox()
    tab.character_combo.setObjectName("characterCombo")
    tab.character_combo.setToolTip("Who speaks this performance: the default face, a character "
                                   "of the project (designed in Face Space or fitted in "
                                   "Remesh) or a face of the reference library; the face speaks "
                                   "with its own visemes, personalised from the reference "
                                   "persons (undoable, saved with the performance)")
    tab.character_combo.setMinimumWidth(140)
    tab.character_combo.activated.connect(tab._on_character_chosen)
    tab.play_button = QPushButton("Play")
    tab.play_button.setToolTip("Play / pause at the performance's frame rate (Space)")
    tab.play_button.clicked.connect(tab.playback.toggle)
    tab.time_label = QLabel("no performance")
    tab.time_label.setMinimumWidth(190)
    tab.time_label.setToolTip("Current time in seconds and frame number")
    tab.snap_button = QToolButton()
    tab.snap_button.setText("Snap")
    tab.snap_button.setCheckable(True)
    tab.snap_button.setChecked(True)
    tab.snap_button.setToolTip("Snap dragged times to frames and to phoneme boundaries")
    tab.snap_button.toggled.connect(tab._on_snap_change)
    tab.regen_button = QPushButton("Regenerate")
    tab.regen_button.setToolTip("Transcribe the phonemes again (a phoneme file is read "
                                 "anew) and keep the edits that still apply")
    tab.regen_button.clicked.connect(tab.regenerate)
    tab.export_button = QToolButton()
    tab.export_button.setText("Export")
    tab.export_button.setPopupMode(QToolButton.InstantPopup)
    tab.export_button.setToolTip("Export the edited performance")
    menu = QMenu(tab.export_button)
    from app.export import FORMATS

    for suffix, desc in FORMATS:
        act = menu.addAction(f"{desc} ({suffix})")
        act.triggered.connect(lambda _c=False, s=suffix: tab._ask_export(s))
    tab.export_button.setMenu(menu)
    tab.help_button = QToolButton()
    tab.help_button.setText("Shortcuts")
    tab.help_button.setToolTip("Keyboard and mouse shortcuts of the timeline")
    tab.help_button.clicked.connect(tab.show_shortcuts)
    which = QGridLayout()
    which.addWidget(QLabel("Performance"), 0, 0)
    which.addWidget(tab.perf_combo, 0, 1)
    which.addWidget(QLabel("Character"), 1, 0)
    which.addWidget(tab.character_combo, 1, 1)
    which.addWidget(tab.visemes_combo, 1, 2)
    which.setColumnStretch(1, 1)
    outer.addLayout(which)
    build_articulation(tab)
    transport = QHBoxLayout()
    for w in (tab.play_button, tab.time_label, tab.snap_button, tab.artic_label,
              tab.artic_slider):
        transport.addWidget(w)
    transport.addStretch(1)
    outer.addLayout(transport)
    tools = QHBoxLayout()
    for w in (tab.regen_button, tab.export_button, tab.help_button):
        tools.addWidget(w)
    tools.addStretch(1)
    outer.addLayout(tools)

    tab.timeline = TimelineView(tab.playback)
    tab.timeline.edited.connect(tab._on_timeline_edit)
    tab.timeline.previewed.connect(tab._preview)
    tab.timeline.failed.connect(tab._say)
    tab.timeline.selection_changed.connect(tab._on_selection_change)
    tab.timeline.add_emotion_requested.connect(tab.add_emotion_at)
    scroll = QScrollArea()
    scroll.setWidgetResizable(True)
    scroll.setWidget(tab.timeline)
    scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
    scroll.setMinimumHeight(230)           # ruler, audio, words, phonemes, visemes, curves
    outer.addWidget(scroll, 3)

    bottom = QVBoxLayout()
    tab.inspector = QGroupBox("Selected viseme")
    grid = QGridLayout(tab.inspector)
    tab.inst_label = QLabel("Click a viseme on the timeline")
    grid.addWidget(tab.inst_label, 0, 0, 1, 8)
    tab.viseme_combo = QComboBox()
    tab.viseme_combo.setToolTip("Show another viseme in this instance's place")
    tab.viseme_combo.activated.connect(tab._on_viseme_replace)
    tab.weight_spin = QDoubleSpinBox()
    tab.weight_spin.setRange(0.05, 20.0)
    tab.weight_spin.setSingleStep(0.25)
    tab.weight_spin.setValue(1.0)
    tab.weight_spin.setPrefix("pull ×")
    tab.weight_spin.setToolTip("Attraction weight: how hard this viseme pulls the "
                                "trajectory (its ellipsoid shrinks by this factor; 1 = as "
                                "generated)")
    tab.weight_spin.valueChanged.connect(tab._on_weight_change)
    tab.reset_button = QPushButton("Reset")
    tab.reset_button.setToolTip("Put the selected visemes back as generated (Delete)")
    tab.reset_button.clicked.connect(tab.reset_selected)
    grid.addWidget(QLabel("Viseme"), 1, 0)
    grid.addWidget(tab.viseme_combo, 1, 1, 1, 3)
    grid.addWidget(tab.weight_spin, 1, 4, 1, 2)
    grid.addWidget(tab.reset_button, 1, 6, 1, 2)
    tab.sliders: list[QSlider] = []
    tab.slider_labels: list[QLabel] = []
    for j in range(16):
        s = QSlider(Qt.Horizontal)
        s.setRange(-SLIDER_STEPS, SLIDER_STEPS)
        s.setToolTip(f"Viseme Space component {j + 1}: offset of this instance's point "
                     f"(unitless, ±{SLIDER_RANGE:g}); the face follows while dragging")
        s.sliderPressed.connect(tab._on_slider_press)
        s.valueChanged.connect(lambda v, j=j: tab._on_slider_change(j, v))
        lab = QLabel(f"{j + 1}")          # named after the rig's components when loaded
        lab.setStyleSheet(f"color: {component_colour(j).name()}")
        tab.slider_labels.append(lab)
        grid.addWidget(lab, 2 + j // 2, 4 * (j % 2), 1, 2)
        grid.addWidget(s, 2 + j // 2, 4 * (j % 2) + 2, 1, 2)
        tab.sliders.append(s)
    bottom.addWidget(tab.inspector)

    emo = QGroupBox("Emotion")
    el = QGridLayout(emo)
    tab.emotion_combo = QComboBox()
    from app.model.animation.emotions import load_emotions

    for e in load_emotions().expressions.values():
        tab.emotion_combo.addItem(e.name)
    tab.emotion_combo.setToolTip("Expression to add")
    tab.intensity_spin = QDoubleSpinBox()
    tab.intensity_spin.setRange(0.0, te.MAX_INTENSITY)
    tab.intensity_spin.setSingleStep(0.1)
    tab.intensity_spin.setValue(0.8)
    tab.intensity_spin.setToolTip("Intensity (0 none, 1 full, up to 1.5); with keys "
                                   "selected it sets theirs")
    tab.intensity_spin.valueChanged.connect(tab._on_intensity_change)
    tab.add_emotion_button = QPushButton("Add at playhead")
    tab.add_emotion_button.setToolTip("A new expression rising in from the playhead, held "
                                       "for one second, easing out")
    tab.add_emotion_button.clicked.connect(tab.add_emotion_at_playhead)
    el.addWidget(tab.emotion_combo, 0, 0, 1, 2)
    el.addWidget(QLabel("Intensity"), 1, 0)
    el.addWidget(tab.intensity_spin, 1, 1)
    el.addWidget(tab.add_emotion_button, 2, 0, 1, 2)
    bottom.addWidget(emo)
    outer.addLayout(bottom)
    tab.status = QLabel("")
    tab.status.setWordWrap(True)
    outer.addWidget(tab.status)
    tab._enable(False)
