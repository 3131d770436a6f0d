"""The Animate tab: make a performance, tweak its visemes and emotions on the timeline, play it.

The performance is a project value (``performances/<name>``, a
:class:`~app.model.animation.performance.PerformanceDoc` as JSON); every edit is one undoable
``SetValue`` of it, and the tab redraws from the project whenever that value changes (an edit,
undo, redo, opening a project), napari style. A drag previews live -- the face in the viewer and
the curves follow the pointer -- and pushes one undo step on release; a slider drag pushes
commands that merge into one step.

One :class:`~app.model.animation.playback.Playback` owns the current time; the viewer, the timeline and
the inspector follow it. Playback runs on the wall clock: a timer fires when the next frame is
due, and the frame is drawn there and then (one render, and one window update together with the
timeline's playhead), so a frame is dropped -- the latest one shown instead -- only when drawing
took longer than a frame. ``frames_shown`` (drawn while playing) against ``playback.frames_due``
(the frames the clock passed) counts the dropped ones.

Shortcuts (also in the Shortcuts dialog): Space play/pause, Left/Right one frame, Shift+Left/
Right ten frames, Home/End, L loop the selected visemes, Delete (emotion keys; visemes back to
as generated), Ctrl+C / Ctrl+V copy and paste a viseme's edit, F fit the timeline.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (
    QFileDialog,
    QMessageBox,
    QWidget,
)

from app.errors import UserError
from app.io.project import performances as performance_io  # noqa: F401  (registers the performance value schema)
from app.io.project.performances import PREFIX, list_performances
from app.model.animation import edits as te
from app.model.animation.performance import PerformanceDoc
from app.model.animation.playback import Playback
from app.model.common.commands import SetValue
from app.views.animate_jobs import SHORTCUTS, export_job, generate_job, load_rig_job
from app.views.animate_layout import SLIDER_RANGE, SLIDER_STEPS, build_ui
from app.views.animate_playback import PlaybackDriver
from app.views.animate_sound import SoundFollower
from app.views.undo import push
from app.views.workers import run_with_progress


class AnimateTab(PlaybackDriver, SoundFollower, QWidget):
    """The Animate tab of ``window`` (a MainWindow: ``viewer``, ``project``, ``undo_stack``)."""

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.playback = Playback(0.0, 0.0, 25.0)
        self.rig = None
        self.doc: PerformanceDoc | None = None
        self.clip = None
        self.name: str | None = None
        self._project = None
        self._job = None
        self._audio_cache: dict[str, tuple[np.ndarray, int]] = {}
        self._rigs: dict[str, object] = {}           # loaded rigs by character ("default")
        self._changed_characters: set[str] = set()
        self._characters_timer = QTimer(self)
        self._characters_timer.setSingleShot(True)
        self._characters_timer.setInterval(0)
        self._characters_timer.timeout.connect(self._apply_characters_change)
        self._generated_key = None
        self._generated = None
        self._shown_frame = -1
        self._drag_id = 0
        self._clipboard = None
        self.frame_times_ms: list[float] = []         # draw time per shown frame (benchmarks)
        self._timer = QTimer(self)                   # fires when the next frame is due
        self._timer.setTimerType(Qt.PreciseTimer)
        self._timer.setSingleShot(True)
        self._timer.timeout.connect(self._tick)
        self._redraw = QTimer(self)                  # coalesces redraws of edits and drags
        self._redraw.setSingleShot(True)
        self._redraw.setInterval(0)
        self._redraw.timeout.connect(lambda: self._show_frame(self.playback.frame))
        self.playback.subscribe(self._on_time_change, self._on_play_state)
        build_ui(self)
        self._build_shortcuts()
        QTimer.singleShot(0, self._add_help_entry)             # once the menus exist
        self.setAcceptDrops(True)
        self.attach_project(window.project)

    # ------------------------------------------------------------------------------ layout
    def _build_shortcuts(self) -> None:
        def sc(keys, fn):
            s = QShortcut(QKeySequence(keys), self)
            s.setContext(Qt.WidgetWithChildrenShortcut)
            s.activated.connect(fn)
            return s

        sc(Qt.Key_Space, self.playback.toggle)
        sc(Qt.Key_Left, lambda: self.playback.step(-1))
        sc(Qt.Key_Right, lambda: self.playback.step(1))
        sc("Shift+Left", lambda: self.playback.step(-10))
        sc("Shift+Right", lambda: self.playback.step(10))
        sc(Qt.Key_Home, lambda: self.playback.set_time(self.playback.start))
        sc(Qt.Key_End, lambda: self.playback.set_time(self.playback.last_time))
        sc(Qt.Key_L, self.toggle_loop)
        sc(Qt.Key_F, self.timeline.fit)
        sc(QKeySequence.Delete, self.delete_selected)
        sc(QKeySequence.Copy, self.copy_edit)
        sc(QKeySequence.Paste, self.paste_edit)

    def _enable(self, on: bool) -> None:
        for w in (self.play_button, self.regen_button, self.export_button, self.inspector,
                  self.add_emotion_button, self.artic_slider):
            w.setEnabled(on)

    def _add_help_entry(self) -> None:
        """Help > Animate Shortcuts (the main window's menus are built after the tabs)."""
        for act in self.window.menuBar().actions():
            if act.menu() is not None and act.text().replace("&", "") == "Help":
                act.menu().addAction("Animate &Shortcuts...", self.show_shortcuts)
                return

    def show_shortcuts(self) -> None:
        rows = "".join(f"<tr><td><b>{k}</b></td><td>{v}</td></tr>" for k, v in SHORTCUTS)
        box = QMessageBox(self)
        box.setWindowTitle("Animate shortcuts")
        box.setText(f"<table>{rows}</table>")
        box.open()

    def _say(self, message: str) -> None:
        self.status.setText(message)
        self.window.statusBar().showMessage(message, 8000)

    # ----------------------------------------------------------------------------- project
    def attach_project(self, project) -> None:
        """Follow ``project`` (the main window calls this when it opens another one)."""
        self._project = project
        self.playback.pause()
        self.doc, self.clip, self.name = None, None, None
        # rigs are the project's: its characters, its Viseme Space when it has one
        self._rigs = {}
        self.rig, self._rig_character = None, None
        self._refresh_list()
        self._refresh_characters()
        names = list_performances(project)
        if names:
            self.open_performance(names[0])
        else:
            self._enable(False)
            self.time_label.setText("no performance")

    @property
    def key(self) -> str | None:
        return None if self.name is None else PREFIX + self.name

    def _refresh_list(self) -> None:
        names = list_performances(self._project)
        self.perf_combo.blockSignals(True)
        self.perf_combo.clear()
        self.perf_combo.addItems(names)
        if self.name in names:
            self.perf_combo.setCurrentText(self.name)
        self.perf_combo.blockSignals(False)

    def on_project_change(self, key: str = "") -> None:
        if key.startswith("characters/"):
            self._on_characters_change(key.split("/")[1])
            return
        if not key.startswith(PREFIX):
            return
        name = key[len(PREFIX):].split("/", 1)[0]
        if "/" not in key[len(PREFIX):]:
            self._refresh_list()
        if name != self.name and self._project.get_value(PREFIX + name) is not None:
            # an undo or redo changed another performance: show that one (what Export writes)
            self.open_performance(name)
            return
        if self.key is not None and key == self.key + "/visemes" and self.doc is not None:
            self._show(self.doc)
            return
        if key == self.key:
            value = self._project.get_value(key)
            if value is None:                                   # undo of its creation
                self.doc, self.clip, self.name = None, None, None
                self._enable(False)
                self.timeline.doc = None
                self.timeline.update()
                names = list_performances(self._project)
                if names:
                    self.open_performance(names[0])
                return
            if self.doc is not None and value == self.doc.to_json():
                return
            doc = PerformanceDoc.from_json(value)
            if (doc.character or "default") != self._rig_character:
                self.open_performance(self.name)           # another character speaks it
                return
            self._show(doc)

    def open_performance(self, name: str) -> None:
        value = self._project.get_value(PREFIX + name)
        if value is None:
            return
        doc = PerformanceDoc.from_json(value)
        if name != self.name:                 # the selection belonged to the other one
            self.timeline.selected, self.timeline.selected_keys = [], []
            self.playback.set_loop(None)
        self.name = name
        self._refresh_list()
        who = doc.character or "default"
        if self.rig is None or self._rig_character != who:
            if who in self._rigs:
                self._on_rig(self._rigs[who], doc)
                return
            self._start_job("Loading the character and speech model", load_rig_job,
                            self._project, doc.character,
                            on_done=lambda rig, d=doc: self._on_rig(rig, d))
            return
        self._show(doc, keep_view=False)

    def _name_components(self, names: list[str]) -> None:
        """The inspector's sliders and the curves' legend use the components' names."""
        import re

        self.timeline.component_names = names
        for j, (lab, s) in enumerate(zip(self.slider_labels, self.sliders, strict=True)):
            full = names[j] if j < len(names) else f"component {j + 1}"
            short = re.sub(r" \([^)]*\)$", "", full)          # "jaw opening (ref06)"
            lab.setText(f"{j + 1} {short}")
            tip = (f"Viseme Space component {j + 1}: {full}. Moves this viseme's point along "
                   f"it (unitless, ±{SLIDER_RANGE:g}; 1 = one standard deviation of the "
                   "captured speech); the face follows while dragging")
            lab.setToolTip(tip)
            s.setToolTip(tip)

    # ---------------------------------------------------------------------------- characters
    def _refresh_characters(self) -> None:
        """The chooser: the default face, the project's characters, the library's faces."""
        from app.io.project.characters import list_characters

        combo = self.character_combo
        current = combo.currentData() or "default"
        combo.blockSignals(True)
        combo.clear()
        combo.addItem("default face", "default")
        for n in list_characters(self._project) if self._project is not None else []:
            combo.addItem(f"{n} (project)", n)
        faces = self.rig.library_faces if self.rig is not None else []
        for pid, ref in faces:
            if combo.findData(pid) < 0:
                combo.addItem(f"{pid} (library{', reference' if ref else ''})", pid)
        combo.setCurrentIndex(max(combo.findData(current), 0))
        combo.blockSignals(False)

    def _show_character_choice(self, doc) -> None:
        who = doc.character or "default"
        i = self.character_combo.findData(who)
        if i < 0:
            self.character_combo.addItem(who, who)
            i = self.character_combo.findData(who)
        self.character_combo.blockSignals(True)
        self.character_combo.setCurrentIndex(i)
        self.character_combo.blockSignals(False)

    def chosen_character(self) -> str:
        """The character the chooser shows ("" for the default face): new performances use it."""
        who = self.character_combo.currentData() or "default"
        return "" if who == "default" else str(who)

    def _on_character_chosen(self, index: int) -> None:
        who = self.character_combo.itemData(index) or "default"
        if self.doc is None:
            self._say(f"New performances will be spoken by {self.character_combo.itemText(index)}")
            return
        if who == (self.doc.character or "default"):
            return
        new = te.copy_doc(self.doc)
        new.character = "" if who == "default" else str(who)
        self.commit(new, f"Speak as {self.character_combo.itemText(index)}")

    def _on_characters_change(self, name: str) -> None:
        """A project character was saved, changed or removed (one key of many at a time):
        once the edit is done, the chooser follows and a performance it speaks is loaded
        anew."""
        self._changed_characters.add(name)
        self._characters_timer.start()

    def _apply_characters_change(self) -> None:
        names, self._changed_characters = self._changed_characters, set()
        for name in names:
            self._rigs.pop(name, None)
        self._refresh_characters()
        if self._rig_character in names and self.name is not None:
            self.rig, self._rig_character = None, None
            self.open_performance(self.name)

    def _on_rig(self, rig, doc) -> None:
        self.rig = rig
        self._rig_character = doc.character or "default"
        self._rigs[self._rig_character] = rig
        self._generated_key = None                 # the generated curves are the rig's
        self._refresh_characters()
        self._name_components(list(getattr(rig.space, "names", ()) or ()))
        self.viseme_combo.clear()
        self.viseme_combo.addItems(rig.viseme_names)
        self.visemes_combo.clear()
        self.visemes_combo.addItem("own visemes", "")
        for pid in rig.persons:
            self.visemes_combo.addItem(f"visemes of {pid}", pid)
        self._show(doc, keep_view=False)

    _rig_character = None

    # ------------------------------------------------------------------------------- showing
    def _audio(self, doc) -> tuple[np.ndarray | None, int]:
        if not doc.audio:
            return None, 16000
        if doc.audio not in self._audio_cache:
            from app.io.audio import read_audio

            try:
                a = read_audio(doc.audio, rate=None, check=False)
                self._audio_cache[doc.audio] = (a.samples, a.rate)
            except UserError as err:
                self._say(f"The performance's audio cannot be read: {err}")
                self._audio_cache[doc.audio] = (np.zeros(1, np.float32), 16000)
        return self._audio_cache[doc.audio]

    def _generated_curves(self, doc) -> np.ndarray:
        key = (repr(doc.transcription.to_json()), doc.fps, doc.variant, doc.lam, doc.hold,
               doc.articulation)
        if key != self._generated_key:
            self._generated = self.rig.generated_curves(doc)
            self._generated_key = key
        return self._generated

    def _show(self, doc: PerformanceDoc, *, keep_view: bool = True) -> None:
        """Bake ``doc`` and show it everywhere (the timeline, the viewer, the inspector)."""
        if self.rig is None:
            return
        try:
            source = "" if self.key is None else \
                str(self._project.get_value(self.key + "/visemes", "") or "")
            if source != self.rig.viseme_source:
                self.rig.use_visemes(source)
                self._generated_key = None
            i = self.visemes_combo.findData(source)
            self.visemes_combo.setCurrentIndex(max(i, 0))
            clip = self.rig.bake(doc)
        except UserError as err:
            self._say(f"Cannot show the performance: {err}")
            return
        self.doc, self.clip = doc, clip
        self._show_character_choice(doc)
        audio, rate = self._audio(doc)
        if audio is None:
            self.timeline.clear_audio()
        self.timeline.set_content(doc, self._generated_curves(doc), doc.curves, audio, rate,
                                  keep_view=keep_view and self.timeline.doc is not None)
        self.playback.set_range(doc.start, doc.end, doc.fps)
        self._enable(True)
        self._shown_frame = -1
        self._redraw.start()
        self._update_inspector()
        self._sync_articulation()

    def _preview(self, doc) -> None:
        """A drag in progress: the face and the curves follow without touching the project."""
        try:
            clip = self.rig.bake(doc)
        except UserError:
            return
        self.clip = clip
        self.timeline.edited_curves = doc.curves
        self._shown_frame = -1
        self._redraw.start()

    def _on_snap_change(self, on: bool) -> None:
        self.timeline.snap = on

    # ----------------------------------------------------------------------------- editing
    def commit(self, doc: PerformanceDoc, text: str, merge_id: str | None = None) -> None:
        """One undo step: the performance becomes ``doc``."""
        push(self.window.undo_stack, SetValue(self._project, self.key, doc.to_json(), text=text,
                                              merge_id=merge_id))

    def _on_timeline_edit(self, doc, text: str) -> None:
        self.commit(doc, text)

    def _edit(self, fn, text: str, merge_id: str | None = None) -> bool:
        if self.doc is None:
            return False
        try:
            new = fn(self.doc)
        except UserError as err:
            self._say(str(err))
            self._update_inspector()
            return False
        self.commit(new, text, merge_id)
        return True

    def _current(self) -> int | None:
        sel = self.timeline.selected
        return sel[0] if sel and self.doc is not None else None

    def _on_selection_change(self) -> None:
        self._update_inspector()
        keys = self.timeline.selected_keys
        if keys and self.doc is not None:
            tr, k = keys[0]
            self.intensity_spin.blockSignals(True)
            self.intensity_spin.setValue(self.doc.emotions[tr].keys[k][1])
            self.intensity_spin.blockSignals(False)

    def _update_inspector(self) -> None:
        i = self._current()
        on = i is not None
        for w in [self.viseme_combo, self.weight_spin, self.reset_button] + self.sliders:
            w.setEnabled(on)
        if not on:
            self.inst_label.setText("Click a viseme on the timeline")
            return
        v = self.doc.instances()[i]
        e = te.edit_of(self.doc, i)
        gen = self.doc.generated_instances[i]
        more = f" (+{len(self.timeline.selected) - 1} more selected)" \
            if len(self.timeline.selected) > 1 else ""
        self.inst_label.setText(f"#{i + 1} {v.viseme.replace('_', ' ')} · {v.phoneme or 'pause'}"
                                f" · {v.start:.3f}-{v.end:.3f} s" +
                                (f" (generated {gen.viseme.replace('_', ' ')})"
                                 if e.viseme else "") + more)
        off = e.offset or [0.0] * 16
        for j, s in enumerate(self.sliders):
            s.blockSignals(True)
            s.setValue(int(round(off[j] / SLIDER_RANGE * SLIDER_STEPS)) if j < len(off) else 0)
            s.blockSignals(False)
        self.viseme_combo.blockSignals(True)
        self.viseme_combo.setCurrentText(v.viseme)
        self.viseme_combo.blockSignals(False)
        self.weight_spin.blockSignals(True)
        self.weight_spin.setValue(1.0 if e.weight is None else e.weight)
        self.weight_spin.blockSignals(False)

    def _on_slider_press(self) -> None:
        self._drag_id += 1

    def _on_slider_change(self, j: int, value: int) -> None:
        i = self._current()
        if i is None:
            return
        self.timeline.highlight = j
        dim = self.rig.dim
        self._edit(lambda d: te.set_component(d, i, j, value / SLIDER_STEPS * SLIDER_RANGE, dim),
                   f"Move viseme {i + 1} along component {j + 1}",
                   merge_id=f"vs-offset-{self._drag_id}-{i}-{j}")

    def _on_articulation_change(self, value: int) -> None:
        self.artic_label.setText(f"articulation {value} %")
        if self.doc is None or abs(self.doc.articulation - value / 100.0) < 1e-9:
            return
        # a drag is one undo step (merged while the slider is held), a click or key one each
        held = self.artic_slider.isSliderDown()
        self._edit(lambda d: te.set_articulation(d, value / 100.0),
                   f"Articulation {value} %",
                   merge_id=f"articulation-{self._drag_id}" if held else None)

    def _sync_articulation(self) -> None:
        if self.doc is None:
            return
        v = int(round(self.doc.articulation * 100))
        self.artic_slider.blockSignals(True)
        self.artic_slider.setValue(v)
        self.artic_slider.blockSignals(False)
        self.artic_label.setText(f"articulation {v} %")

    def _on_visemes_source(self, index: int) -> None:
        if self.doc is None:
            return
        pid = self.visemes_combo.itemData(index) or ""
        if pid == self.rig.viseme_source:
            return
        push(self.window.undo_stack, SetValue(
            self._project, self.key + "/visemes", pid,
            text=f"Speak with the visemes of {pid}" if pid else "Speak with the own visemes"))

    def _on_viseme_replace(self, _index: int) -> None:
        i = self._current()
        name = self.viseme_combo.currentText()
        if i is None or not name:
            return
        self._edit(lambda d: te.replace_viseme(d, i, name, set(self.rig.viseme_names)),
                   f"Replace viseme {i + 1} by {name.replace('_', ' ')}")

    def _on_weight_change(self, value: float) -> None:
        i = self._current()
        if i is None:
            return
        self._edit(lambda d: te.set_weight(d, i, value), f"Attraction of viseme {i + 1}",
                   merge_id=f"weight-{i}")

    def _on_intensity_change(self, value: float) -> None:
        keys = list(self.timeline.selected_keys)
        if not keys or self.doc is None:
            return

        def fn(d):
            for tr, k in keys:
                t = d.emotions[tr].keys[k][0]
                d = te.move_key(d, tr, k, t, value)
            return d

        self._edit(fn, "Emotion key intensity", merge_id="emotion-intensity")

    def add_emotion_at_playhead(self) -> None:
        self.add_emotion_at(self.playback.time)

    def add_emotion_at(self, t: float) -> None:
        """The Emotion box's expression rising in from ``t`` s, held one second, easing out
        (one undo step)."""
        if self.doc is None:
            return
        t = float(t)
        end = min(t + 1.0, self.doc.end)
        if end - t < 0.1:
            t, end = max(self.doc.start, end - 1.0), end
        name = self.emotion_combo.currentText()
        self._edit(lambda d: te.add_emotion(d, name, t, end, self.intensity_spin.value()),
                   f"Add {name}")

    def reset_selected(self) -> None:
        sel = list(self.timeline.selected)
        if sel:
            self._edit(lambda d: te.reset_instances(d, sel), "Reset visemes")

    def delete_selected(self) -> None:
        keys = list(self.timeline.selected_keys)
        if keys:
            self.timeline.selected_keys = []
            self._edit(lambda d: te.delete_keys(d, keys), "Delete emotion keys")
        else:
            self.reset_selected()

    def copy_edit(self) -> None:
        i = self._current()
        if i is not None:
            self._clipboard = te.edit_of(self.doc, i)
            self._say(f"Copied the edit of viseme {i + 1}")

    def paste_edit(self) -> None:
        sel = list(self.timeline.selected)
        if self._clipboard is not None and sel:
            src = self._clipboard
            self._edit(lambda d: te.paste_edit(d, src, sel), f"Paste on {len(sel)} visemes")

    def toggle_loop(self) -> None:
        if self.playback.loop is not None or not self.timeline.selected or self.doc is None:
            self.playback.set_loop(None)
        else:
            inst = self.doc.instances()
            a = min(inst[i].start for i in self.timeline.selected)
            b = max(inst[i].end for i in self.timeline.selected)
            try:
                self.playback.set_loop(a, b)
            except ValueError as err:
                self._say(str(err))
        self.timeline.update()

    def regenerate(self) -> None:
        if self.doc is None:
            return
        from app.io.performance_rig import reread_transcription

        try:
            tr = reread_transcription(self.doc)
            new, rep = te.regenerate(self.doc, tr)
        except UserError as err:
            self.window.show_error("Cannot regenerate", str(err))
            return
        self.commit(new, "Regenerate visemes")
        self._say(f"Regenerated: {rep.message()}")

    # ----------------------------------------------------------------------------- new / export
    def _unique_name(self) -> str:
        have = set(list_performances(self._project))
        k = len(have) + 1
        while f"take {k}" in have:
            k += 1
        return f"take {k}"

    def generate_from_text(self, text: str | None = None) -> None:
        text = self.text_edit.text() if not isinstance(text, str) else text
        if not text.strip():
            self._say("Type the text to speak first")
            return
        self.generate(text=text)

    def _ask_phoneme_file(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Phoneme file", "", "Phoneme files (*.TextGrid *.textgrid *.lab *.tsv *.csv "
                                      "*.pho);;All files (*)")
        if path:
            self.generate(phonemes=path)

    def _ask_audio_transcript(self) -> None:
        audio, _ = QFileDialog.getOpenFileName(self, "Speech recording", "",
                                               "Audio (*.wav *.flac *.ogg);;All files (*)")
        if not audio:
            return
        text, _ = QFileDialog.getOpenFileName(
            self, "Transcript of the recording (Cancel: recognise the words from the audio)", "",
            "Text (*.txt);;All files (*)")
        self.generate(audio=audio, transcript=text or None)

    def generate(self, *, text: str | None = None, phonemes: str | None = None,
                 audio: str | None = None, transcript: str | None = None,
                 character: str | None = None, show_dialog: bool = True):
        """Make a new performance in a worker (progress, cancel); returns the job. It is spoken
        by ``character`` (default: the one the chooser shows)."""
        if self._job is not None and self._job.running:
            self._say("Still working on the previous request")
            return None
        character = self.chosen_character() if character is None else character
        rig = self._rigs.get(character or "default")
        name = self._unique_name()
        return self._start_job("New performance", generate_job, text=text, phonemes=phonemes,
                               audio=audio, transcript=transcript, fps=self.fps_spin.value(),
                               name=name,
                               character=character, rig=rig, project=self._project,
                               on_done=self._on_generated, show_dialog=show_dialog)

    def _on_generated(self, result) -> None:
        doc, rig = result
        self.name = doc.name
        if self.rig is not rig:
            self._on_rig(rig, doc)
        self.timeline.selected, self.timeline.selected_keys = [], []
        self.playback.set_loop(None)
        self.playback.set_time(doc.start)
        push(self.window.undo_stack, SetValue(self._project, PREFIX + doc.name, doc.to_json(),
                                              text=f"New performance {doc.name}"))
        self._refresh_list()
        self.timeline.doc = None                    # fit the new one
        self._show(doc, keep_view=False)
        notes = doc.transcription.meta.get("notes") or []
        self._say(f"{doc.name}: {len(doc.transcription.visemes)} visemes, "
                  f"{doc.end - doc.start:.2f} s" + "".join(f"; {n}" for n in notes[:2]))

    def _ask_export(self, suffix: str) -> None:
        if self.doc is None:
            return
        path, _ = QFileDialog.getSaveFileName(self, "Export performance", f"{self.name}{suffix}",
                                              f"*{suffix}")
        if path:
            if not path.lower().endswith(suffix):
                path += suffix
            self.export_to(path)

    def export_to(self, path: str | Path, *, show_dialog: bool = True):
        """Export the edited performance (format from the suffix) in a worker."""
        if self.doc is None or self.rig is None:
            return None
        doc = te.copy_doc(self.doc)
        return self._start_job("Export", export_job, self.rig, doc, Path(path),
                               on_done=lambda p: self._say(f"Exported {p}"),
                               show_dialog=show_dialog)

    def _start_job(self, title, fn, *args, on_done, show_dialog: bool = True, **kwargs):
        def failed(err, tb):
            msg = str(err) if isinstance(err, UserError) else f"{type(err).__name__}: {err}"
            self._say(msg)
            if not isinstance(err, UserError):
                print(tb, file=sys.stderr)
            self.window.show_error(title, msg)

        self._job = run_with_progress(self, title, fn, *args, on_done=on_done, on_error=failed,
                                      on_cancel=lambda: self._say(f"{title}: cancelled"),
                                      show_dialog=show_dialog, **kwargs)
        return self._job

    # ------------------------------------------------------------------------------- drops
    def dragEnterEvent(self, event) -> None:  # noqa: N802 - Qt API
        if event.mimeData().hasUrls():
            event.acceptProposedAction()

    def dropEvent(self, event) -> None:  # noqa: N802 - Qt API
        urls = event.mimeData().urls()
        if urls:
            self.use_audio(urls[0].toLocalFile())

    def use_audio(self, path: str) -> bool:
        """Put the sound file ``path`` under the performance (refused when it is not audio or
        shorter than the phonemes)."""
        if self.doc is None:
            return False
        from app.io.audio import read_audio

        try:
            a = read_audio(path, rate=None, check=False)
        except UserError as err:
            self._say(f"Not used: {err}")
            return False
        if a.duration < self.doc.end - 0.05:
            self._say(f"Not used: {Path(path).name} lasts {a.duration:.2f} s, the performance "
                      f"{self.doc.end:.2f} s")
            return False

        def fn(d):
            out = te.copy_doc(d)
            out.audio = str(path)
            return out

        return self._edit(fn, f"Use audio {Path(path).name}")

    def keyPressEvent(self, event) -> None:  # noqa: N802 - Qt API
        """The transport keys when no shortcut took them (keys a child did not use)."""
        shift = bool(event.modifiers() & Qt.ShiftModifier)
        key = event.key()
        actions = {Qt.Key_Space: self.playback.toggle,
                   Qt.Key_Left: lambda: self.playback.step(-10 if shift else -1),
                   Qt.Key_Right: lambda: self.playback.step(10 if shift else 1),
                   Qt.Key_Home: lambda: self.playback.set_time(self.playback.start),
                   Qt.Key_End: lambda: self.playback.set_time(self.playback.last_time),
                   Qt.Key_Delete: self.delete_selected, Qt.Key_L: self.toggle_loop,
                   Qt.Key_F: self.timeline.fit}
        if key in actions and not event.modifiers() & ~Qt.ShiftModifier:
            actions[key]()
            event.accept()
            return
        super().keyPressEvent(event)

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        self.playback.pause()
        if self.sound is not None:
            self.sound.stop()
        super().closeEvent(event)
