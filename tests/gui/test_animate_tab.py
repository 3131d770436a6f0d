"""The Animate tab driven as an animator would: a performance from a sentence, a viseme dragged
on the timeline (the curve changes, undo restores it), one component of an instance edited with
its slider, an emotion added, undo/redo of each, a second of playback on the wall clock with the
face following the playhead, a GLB export, screenshots.

The speech model is the synthetic one of the engine tests (built in milliseconds, so the test
does not depend on the minute-long build of the default model on a fresh machine)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt


@pytest.fixture
def window(make_window, tmp_path, monkeypatch):
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    win = make_window(size=(1400, 900))
    win.tabs.setCurrentWidget(win.tab_pages["Animate"])
    return win


def _drag(qtbot, widget, start: QPoint, end: QPoint) -> None:
    qtbot.mousePress(widget, Qt.LeftButton, pos=start)
    for k in range(1, 5):
        qtbot.mouseMove(widget, start + (end - start) * (k / 4))
    qtbot.mouseRelease(widget, Qt.LeftButton, pos=end)


def test_animator_session(window, qtbot, synthetic_model, tmp_path, screenshot_dir):
    from app.model.speech.align import espeak_available

    if not espeak_available():
        pytest.skip("espeak-ng is not installed (scripts/setup.sh installs it)")
    tab = window.tab_pages["Animate"]
    stack = window.undo_stack
    tab.text_edit.setText("Hello, my friend.")
    tab.generate_from_text()
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=60_000)
    assert not window.errors
    assert tab.perf_combo.currentText() == "take 1" and stack.count() == 1
    doc0 = tab.doc
    curves0 = np.array(doc0.curves)
    assert curves0.shape == (tab.playback.n_frames, 16)

    # retime a viseme by dragging its clip (a vowel with touching neighbours)
    inst = doc0.instances()
    i = next(k for k in range(1, len(inst) - 1) if inst[k].viseme.startswith("vowel")
             and inst[k].duration > 0.06)
    tl = tab.timeline
    tl.zoom(2.0, tl.x_of(inst[i].time))
    c = tl.viseme_centre(i).toPoint()
    _drag(qtbot, tl, c, c + QPoint(int(0.04 * tl.pps), 0))
    moved = tab.doc.instances()[i]
    assert moved.start > inst[i].start + 0.02 and abs(moved.duration - inst[i].duration) < 1e-6
    assert abs(tab.doc.instances()[i - 1].end - moved.start) < 1e-9       # neighbour follows
    assert stack.count() == 2 and "Retime" in stack.undoText()
    assert np.abs(tab.doc.curves - curves0).max() > 1e-3, "the curve did not change"
    stack.undo()
    assert tab.doc.instances()[i] == inst[i]
    np.testing.assert_allclose(tab.doc.curves, curves0, atol=1e-12)
    stack.redo()
    assert tab.doc.instances()[i] == moved

    # edit one component of the selected instance: the face follows, one undo step per drag
    assert tl.selected == [i]
    frame = tab.playback.frame_of(moved.time)
    tab.playback.set_time(moved.time)
    skin_before = tab.clip.skin(frame)
    tab.sliders[0].sliderPressed.emit()
    for v in (30, 60, 90):
        tab.sliders[0].setValue(v)
    assert stack.count() == 3
    assert abs(tab.doc.offsets()[i][0] - 90 / 300 * 3.0) < 1e-9
    assert np.abs(tab.clip.skin(frame) - skin_before).max() > 0.05        # mm
    qtbot.waitUntil(lambda: tab._shown_frame == frame, timeout=5000)     # the face redrawn
    stack.undo()
    assert i not in tab.doc.offsets() and tab.sliders[0].value() == 0
    stack.redo()
    assert tab.sliders[0].value() == 90

    # replace the viseme and pull harder, then an emotion at the playhead
    tab.viseme_combo.setCurrentText("neutral")
    tab.viseme_combo.activated.emit(tab.viseme_combo.currentIndex())
    assert tab.doc.instances()[i].viseme == "neutral"
    tab.weight_spin.setValue(4.0)
    assert tab.doc.weights() == {i: 4.0}
    n = stack.count()
    tab.playback.set_time(0.2)
    tab.emotion_combo.setCurrentText("joy")
    tab.add_emotion_at_playhead()
    assert stack.count() == n + 1 and tab.doc.emotions[0].name == "joy"
    # move its peak key by dragging it on the emotion lane (once the new lane is laid out)
    qtbot.waitUntil(lambda: tl.height() >= tl.minimumHeight())
    qtbot.wait(50)
    lane = tl.emotion_rect(0)
    t_key, v_key = tab.doc.emotions[0].keys[1]
    p0 = tl._key_point(lane, t_key, v_key).toPoint()
    _drag(qtbot, tl, p0, p0 + QPoint(int(0.08 * tl.pps), 6))
    t_new, v_new = tab.doc.emotions[0].keys[1]
    assert t_new > t_key + 0.04 and v_new < v_key
    stack.undo()
    assert tab.doc.emotions[0].keys[1] == (t_key, v_key)
    stack.undo()
    assert tab.doc.emotions == []
    stack.redo()
    stack.redo()
    assert tab.doc.emotions[0].keys[1] == (t_new, v_new)

    # speak with the visemes captured on a reference person, then back (one undo step)
    before = np.array(tab.doc.curves)
    tab.visemes_combo.setCurrentIndex(tab.visemes_combo.findData("ref00"))
    tab.visemes_combo.activated.emit(tab.visemes_combo.currentIndex())
    assert tab.rig.viseme_source == "ref00" and np.abs(tab.doc.curves - before).max() > 0.05
    stack.undo()
    assert tab.rig.viseme_source == "" and np.allclose(tab.doc.curves, before)

    # refusals: a bad audio file, say so and change nothing
    bad = tmp_path / "notes.wav"
    bad.write_text("not a sound")
    n = stack.count()
    assert not tab.use_audio(str(bad)) and stack.count() == n and "Not used" in tab.status.text()

    # play one second on the wall clock: the playhead and the face move together
    tab.playback.set_time(0.0)
    tab.frame_times_ms.clear()
    shown = []
    tab.playback.subscribe(lambda t, f: shown.append((f, tab._shown_frame)))
    import time

    t_play = time.perf_counter()           # the clock starts at the key (its first frame is
    qtbot.keyClick(tl, Qt.Key_Space)       # drawn before the key press returns)
    assert tab.playback.playing
    qtbot.wait(1000)
    tab.playback.tick()
    elapsed = time.perf_counter() - t_play
    frame = tab.playback.frame
    if tab.playback.playing:
        qtbot.keyClick(tl, Qt.Key_Space)
    assert not tab.playback.playing
    frames = [f for f, _ in shown]
    assert frames and all(f == s for f, s in shown), "the face lagged behind the playhead"
    expected = min(int(elapsed * 25), tab.playback.n_frames - 1)     # the wall clock's frame
    assert expected - 2 <= frame <= expected + 1, (frame, elapsed)
    assert frame >= 20                                 # a second of playback went by
    assert frames == sorted(frames)
    qtbot.keyClick(tl, Qt.Key_Right)
    assert tab._shown_frame == tab.playback.frame

    # screenshots for the README, then a GLB of the edited performance
    tab.playback.set_time(moved.time)
    qtbot.wait(50)
    window.grab().save(str(screenshot_dir / "animate_tab.png"))
    tab.grab().save(str(screenshot_dir / "animate_timeline.png"))
    assert (screenshot_dir / "animate_tab.png").stat().st_size > 20_000
    out = tmp_path / "out" / "take.glb"
    job = tab.export_to(out, show_dialog=False)
    qtbot.waitUntil(lambda: not job.running, timeout=60_000)
    assert not window.errors, window.errors
    assert out.read_bytes()[:4] == b"glTF"


def test_phoneme_file_regenerate_and_bad_input(window, qtbot, synthetic_model, tmp_path):
    tab = window.tab_pages["Animate"]
    helps = [a.text() for act in window.menuBar().actions() if act.menu() is not None
             for a in act.menu().actions()]
    assert "Animate &Shortcuts..." in helps
    bad = tmp_path / "broken.tsv"
    bad.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.3\toops\tM\n")
    job = tab.generate(phonemes=str(bad), show_dialog=False)
    qtbot.waitUntil(lambda: not job.running, timeout=30_000)
    assert window.errors and "broken.tsv" in window.errors[-1][1]
    assert tab.doc is None and window.undo_stack.count() == 0      # nothing added

    tsv = tmp_path / "ma.tsv"
    tsv.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
                   "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
    job = tab.generate(phonemes=str(tsv), show_dialog=False)
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=30_000)
    aa = next(k for k, v in enumerate(tab.doc.instances()) if v.phoneme == "AA")
    iy = next(k for k, v in enumerate(tab.doc.instances()) if v.phoneme == "IY")
    tab.timeline.selected = [aa]
    tab._update_inspector()
    tab.sliders[2].setValue(100)
    tab.timeline.selected = [iy]
    tab._update_inspector()
    tab.sliders[2].setValue(-100)
    assert set(tab.doc.offsets()) == {aa, iy}
    # a refused edit: an emotion key outside 0..1.5 is refused with a reason, nothing changes
    n = window.undo_stack.count()
    tab._edit(lambda d: __import__("app.model.animation.edits", fromlist=["x"]).add_emotion(
        d, "joy", 0.1, 0.5, 3.0), "bad")
    assert window.undo_stack.count() == n and "intensity" in tab.status.text()
    # the phoneme file is corrected (IY becomes UW): regenerating keeps the AA edit only
    tsv.write_text(tsv.read_text().replace("IY", "UW"))
    tab.regenerate()
    assert "dropped 1" in tab.status.text() and "IY" in tab.status.text()
    aa2 = next(k for k, v in enumerate(tab.doc.instances()) if v.phoneme == "AA")
    assert list(tab.doc.offsets()) == [aa2]
    window.undo_stack.undo()
    assert set(tab.doc.offsets()) == {aa, iy}


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng not installed")
def test_audio_button_without_a_transcript_recognises_the_words(window, qtbot, synthetic_model,
                                                               tmp_path, monkeypatch):
    from PySide6.QtWidgets import QFileDialog

    from app.model.speech.align import synthesize

    tab = window.tab_pages["Animate"]
    wav = synthesize("Bob bought blue balloons.", tmp_path / "bob.wav")
    answers = iter([(str(wav), ""), ("", "")])            # the recording; the transcript: Cancel
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: next(answers))
    tab._ask_audio_transcript()
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=120_000)
    assert tab.doc.source["kind"] == "audio" and tab.doc.source["recognition"] in (
        "words", "words+phones", "phones")
    assert tab.doc.audio == str(wav) and len(tab.doc.transcription.visemes) > 3
    assert "audio only:" in tab.status.text()


def test_articulation_slider_is_one_undo_step_per_change(window, qtbot, synthetic_model,
                                                         tmp_path):
    """Issue 20: the articulation strength of the performance, 50-150 %, stored in the
    document; a click is one undo step, a drag one step in all; the motion scales."""
    tab = window.tab_pages["Animate"]
    stack = window.undo_stack
    tsv = tmp_path / "ma.tsv"
    tsv.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
                   "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
    tab.generate(phonemes=str(tsv), show_dialog=False)
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=30_000)
    assert tab.artic_slider.value() == 100 and tab.artic_slider.isEnabled()
    assert "natural" in tab.artic_slider.toolTip() and "undo" in tab.artic_slider.toolTip()
    n = stack.count()
    rest = tab.clip.character.vertices
    motion0 = np.abs(tab.clip.skins() - rest).max()
    tab.artic_slider.setValue(140)                              # a click: one step
    assert tab.doc.articulation == pytest.approx(1.4) and stack.count() == n + 1
    assert "Articulation 140 %" in stack.undoText()
    assert np.abs(tab.clip.skins() - rest).max() > 1.2 * motion0
    tab.artic_slider.sliderPressed.emit()                        # a drag: one step in all
    tab.artic_slider.setSliderDown(True)
    for v in (120, 90, 70):
        tab.artic_slider.setValue(v)
    tab.artic_slider.setSliderDown(False)
    assert stack.count() == n + 2 and tab.doc.articulation == pytest.approx(0.7)
    stack.undo()
    assert tab.doc.articulation == pytest.approx(1.4) and tab.artic_slider.value() == 140
    stack.undo()
    assert tab.doc.articulation == 1.0 and tab.artic_slider.value() == 100
    assert "articulation 100 %" in tab.artic_label.text()
