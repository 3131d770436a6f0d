"""Widgets of the Animate tab built outside :mod:`app.views.animate_tab` (to keep it short):
the articulation strength slider (issue 20); the rest of the layout is
:mod:`app.views.animate_layout`."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel, QSlider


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
