"""Library takes for the Track tab: a technician tries tracking without the command line.

:func:`library_takes` lists what the reference library can record (each speaking person reading
each prompt sentence) and which of these are rendered already (in the cache folder);
:func:`render_library_take` renders one (in a worker: frames, depth, dots, ground truth, as
``viseme-studio library render``) or returns the rendered folder. :class:`LibraryTakeDialog`
lets the user choose one.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import (
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFormLayout,
    QLabel,
    QSpinBox,
    QVBoxLayout,
)


def takes_folder() -> Path:
    """Where rendered library takes are kept (beside the speech model cache)."""
    from app.io.speech_model import cache_dir

    return cache_dir() / "takes"


def take_path(person: str, sentence: str, frames: int | None, small: bool = False) -> Path:
    size = "small-" if small else ""
    return takes_folder() / f"{size}{person}-{sentence}-{frames or 'all'}"


def library_takes(small: bool = False) -> list[dict]:
    """Every take the library can record: {person, sentence, text, seconds, rendered: path of
    a rendered one or None}; reference persons (who speak) first."""
    from app.io.library_io import build_default_library

    lib = build_default_library(small=small)
    out = []
    for p in lib.references:
        for s in lib.sentences:
            done = sorted(takes_folder().glob(f"{'small-' if small else ''}{p.id}-{s.id}-*"))
            done = [d for d in done if (d / "camera.json").exists()]
            out.append({"person": p.id, "sentence": s.id, "text": s.text,
                        "seconds": s.duration, "rendered": done[0] if done else None})
    return out


def render_library_take(person: str, sentence: str, frames: int | None = None, *,
                        small: bool = False, progress=None) -> Path:
    """Render (once) the library's ``person`` reading ``sentence``, the first ``frames`` frames
    (None: all); returns the recording folder."""
    from app.io.library_io import build_default_library
    from app.model.studio.library import simulate_performance
    from app.render.capture_sim import render_capture

    out = take_path(person, sentence, frames, small)
    if (out / "camera.json").exists():
        return out
    lib = build_default_library(small=small)
    perf = simulate_performance(lib, person, sentence, seed=0)
    tmpl = lib.person_template(person)
    render_capture(perf, tmpl, tmpl.texture, out, seed=0, n_frames=frames, overwrite=True,
                   meta={"library_seed": lib.seed, "take": 0}, progress=progress)
    return out


class LibraryTakeDialog(QDialog):
    """Choose a person and a sentence of the reference library, and how many frames."""

    def __init__(self, parent=None, takes: list[dict] | None = None):
        super().__init__(parent)
        self.setWindowTitle("Library take")
        self.takes = takes if takes is not None else library_takes()
        self.person = QComboBox()
        self.person.setToolTip("Who reads: a reference person of the built-in library")
        for p in dict.fromkeys(t["person"] for t in self.takes):
            self.person.addItem(p)
        self.sentence = QComboBox()
        self.sentence.setToolTip("What they read; (rendered) takes open at once")
        self.frames = QSpinBox()
        self.frames.setRange(0, 10_000)
        self.frames.setValue(50)
        self.frames.setSpecialValueText("all")
        self.frames.setSuffix(" frames")
        self.frames.setToolTip("Render only the first frames (25 per second); 0: the whole "
                               "sentence. Rendering takes about a second per frame.")
        self.note = QLabel("")
        self.note.setWordWrap(True)
        self.person.currentTextChanged.connect(self._fill_sentences)
        form = QFormLayout()
        form.addRow("Person", self.person)
        form.addRow("Sentence", self.sentence)
        form.addRow("Length", self.frames)
        buttons = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        buttons.button(QDialogButtonBox.Ok).setText("Open")
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("A simulated RGB-D recording of the reference library, with its "
                             "painted dots and ground truth (rendered once, then kept)."))
        lay.addLayout(form)
        lay.addWidget(self.note)
        lay.addWidget(buttons)
        self._fill_sentences(self.person.currentText())

    def _fill_sentences(self, person: str) -> None:
        self.sentence.clear()
        for t in self.takes:
            if t["person"] == person:
                mark = " (rendered)" if t["rendered"] is not None else ""
                self.sentence.addItem(f"{t['sentence']}: {t['text'][:48]} "
                                      f"({t['seconds']:.1f} s){mark}", t["sentence"])

    def choice(self) -> tuple[str, str, int | None]:
        """(person, sentence, frames or None for all)."""
        return (self.person.currentText(), str(self.sentence.currentData()),
                self.frames.value() or None)
