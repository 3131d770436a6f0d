"""Widgets of the Animate tab built outside :mod:`app.views.animate_tab` (to keep it short):
the row that makes new performances and the articulation strength slider (issue 20)."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QDoubleSpinBox, QHBoxLayout, QLabel, QLineEdit, QPushButton, QSlider


def build_source_row(tab) -> QHBoxLayout:
    """Text field, "New from text", "Phoneme file...", "Audio..." and the frame
    rate of new performances, as attributes of ``tab``; returns the row."""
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
    src.addWidget(tab.text_edit, 1)
    src.addWidget(tab.speak_button)
    src.addWidget(tab.file_button)
    src.addWidget(tab.audio_button)
    src.addWidget(tab.fps_spin)
    return src


def build_articulation(tab) -> None:
    """``tab.artic_slider`` (50-150 %) and ``tab.artic_label``: the performance's articulation
    strength; a click or a drag is one undo step (``tab._on_articulation_change``)."""
    tab.artic_slider = QSlider(Qt.Horizontal)
    tab.artic_slider.setRange(50, 150)
    tab.artic_slider.setValue(100)
    tab.artic_slider.setMaximumWidth(140)
    tab.artic_slider.setToolTip(
        "Articulation strength of this performance: how far the jaw drops and the lips "
        "open, round and close, as a share of the natural amplitude measured on the "
        "reference speakers (50-150 %, 100 % = natural; on top of the character's own). "
        "One undo step per change")
    tab.artic_slider.sliderPressed.connect(tab._on_slider_press)
    tab.artic_slider.valueChanged.connect(tab._on_articulation_change)
    tab.artic_label = QLabel("articulation 100 %")
