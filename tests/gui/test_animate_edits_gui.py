"""The Animate tab's timeline as an animator uses it (issue 25, items 7, 8, 10, 11): undo and
redo show the performance they change; Regenerate on unchanged phonemes keeps retimes; a click
in the middle of any clip, short ones too, selects that clip; the "+ emotion" lane adds an
emotion where it is clicked."""

from __future__ import annotations

import pytest
from PySide6.QtCore import QPoint, Qt

#: a sentence-like phoneme table with short consonants (30-40 ms) between vowels
PHONES = [("SIL", 0.25), ("HH", 0.05), ("AH", 0.09), ("L", 0.035), ("OW", 0.16), ("M", 0.04),
          ("AY", 0.14), ("F", 0.03), ("R", 0.04), ("EH", 0.1), ("N", 0.03), ("D", 0.035),
          ("IY", 0.12), ("T", 0.03), ("S", 0.04), ("AA", 0.12), ("P", 0.035), ("UW", 0.15),
          ("K", 0.03), ("SIL", 0.25)]


def _tsv(path, phones=PHONES):
    t, rows = 0.0, ["start\tend\tphone"]
    for ph, d in phones:
        rows.append(f"{t:.3f}\t{t + d:.3f}\t{ph}")
        t += d
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def tab(make_window, qtbot, tmp_path, monkeypatch, synthetic_model):
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    win = make_window(size=(1280, 800))
    t = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(t)
    return t


def _new(qtbot, tab, path):
    n = tab.window.undo_stack.count()
    job = tab.generate(phonemes=str(path), show_dialog=False)
    qtbot.waitUntil(lambda: not job.running and tab.window.undo_stack.count() == n + 1,
                    timeout=30_000)
    assert not tab.window.errors, tab.window.errors
    return tab.name


def _drag(qtbot, widget, start: QPoint, end: QPoint) -> None:
    qtbot.mousePress(widget, Qt.LeftButton, pos=start)
    for k in range(1, 5):
        qtbot.mouseMove(widget, start + (end - start) * (k / 4))
    qtbot.mouseRelease(widget, Qt.LeftButton, pos=end)


def test_undo_and_redo_show_the_performance_they_change(tab, qtbot, tmp_path):
    stack = tab.window.undo_stack
    a = _new(qtbot, tab, _tsv(tmp_path / "one.tsv"))
    b = _new(qtbot, tab, _tsv(tmp_path / "two.tsv", PHONES[:8] + [("SIL", 0.2)]))
    assert (a, b) == ("take 1", "take 2") and tab.name == b
    tab.emotion_combo.setCurrentText("joy")
    tab.playback.set_time(0.3)
    tab.add_emotion_button.click()
    assert tab.doc.emotions[0].name == "joy"
    stack.undo()                                   # the emotion
    stack.undo()                                   # take 2 itself: take 1 is shown
    assert tab.name == a and tab.perf_combo.currentText() == a
    stack.redo()                                   # take 2 comes back: shown
    assert tab.name == b and tab.perf_combo.currentText() == b
    stack.redo()                                   # its emotion: shown on it
    assert tab.name == b and [e.name for e in tab.doc.emotions] == ["joy"]
    # go to take 1, then undo the emotion: the tab shows take 2 again, without it
    tab.open_performance(a)
    assert tab.name == a
    stack.undo()
    assert tab.name == b and tab.doc.emotions == []
    assert tab.perf_combo.currentText() == b
    # what Export writes is what is shown
    out = tmp_path / "b.glb"
    job = tab.export_to(out, show_dialog=False)
    qtbot.waitUntil(lambda: not job.running, timeout=60_000)
    assert out.exists() and "take 2" not in str(tab.window.errors)


def test_regenerate_on_unchanged_phonemes_keeps_retimes(tab, qtbot, tmp_path):
    _new(qtbot, tab, _tsv(tmp_path / "one.tsv"))
    tl = tab.timeline
    tab.snap_button.setChecked(False)
    inst = tab.doc.instances()
    vowels = [k for k in range(1, len(inst) - 1) if inst[k].viseme.startswith("vowel")
              and inst[k].duration > 0.08]
    picked = (vowels[0], vowels[-1])                      # two vowels, dragged later
    for i in picked:
        c = QPoint(int(tl.x_of(0.5 * (inst[i].start + inst[i].end))),
                   int(tl.lane_rect("visemes").center().y()))
        _drag(qtbot, tl, c, c + QPoint(max(6, int(0.02 * tl.pps)), 0))
    moved = tab.doc.instances()
    assert all(moved[i].start > inst[i].start + 0.01 for i in picked)
    assert tab.window.undo_stack.count() == 3
    n = tab.window.undo_stack.count()
    tab.regen_button.click()
    assert "kept all" in tab.status.text(), tab.status.text()
    assert tab.doc.instances() == moved
    assert tab.window.undo_stack.count() == n + 1


def test_a_click_in_the_middle_of_a_clip_selects_it(tab, qtbot, tmp_path):
    from app.views.timeline import EDGE_PX

    _new(qtbot, tab, _tsv(tmp_path / "one.tsv"))
    tl = tab.timeline
    tl.fit()
    y = int(tl.lane_rect("visemes").center().y())
    inst = tab.doc.instances()
    widths = [tl.x_of(v.end) - tl.x_of(v.start) for v in inst]
    assert min(widths) <= 3 * EDGE_PX, "no short clip to test"
    wrong = []
    for i, v in enumerate(inst):
        x = int(round(tl.x_of(0.5 * (v.start + v.end))))
        qtbot.mouseClick(tl, Qt.LeftButton, pos=QPoint(x, y))
        if tl.selected != [i]:
            wrong.append((i, v.viseme, round(widths[i], 1), tl.selected))
    assert wrong == []
    assert tab.window.undo_stack.count() == 1              # clicks are no edits


def test_the_add_emotion_lane_adds_an_emotion_where_clicked(tab, qtbot, tmp_path):
    _new(qtbot, tab, _tsv(tmp_path / "one.tsv"))
    tl = tab.timeline
    tab.emotion_combo.setCurrentText("surprise")
    lane = tl.emotion_rect(0)                              # no emotion yet: the "+ emotion" lane
    x = int(tl.x_of(0.6))
    qtbot.mouseClick(tl, Qt.LeftButton, pos=QPoint(x, int(lane.center().y())))
    assert [e.name for e in tab.doc.emotions] == ["surprise"]
    assert tab.doc.emotions[0].keys[0][0] == pytest.approx(0.6, abs=0.05)
    assert "Add surprise" in tab.window.undo_stack.undoText()
    # its title adds at the playhead, on a lane of its own below the first
    qtbot.waitUntil(lambda: tl.height() >= tl.minimumHeight())
    tab.playback.set_time(1.0)
    tab.emotion_combo.setCurrentText("joy")
    lane = tl.emotion_rect(1)
    qtbot.mouseClick(tl, Qt.LeftButton, pos=QPoint(20, int(lane.center().y())))
    assert [e.name for e in tab.doc.emotions] == ["surprise", "joy"]
    assert tab.doc.emotions[1].keys[0][0] == pytest.approx(1.0, abs=0.05)
    tab.window.undo_stack.undo()
    assert [e.name for e in tab.doc.emotions] == ["surprise"]


def test_components_are_named_in_the_inspector_and_the_legend(tab, qtbot, tmp_path):
    """Issue 25, item 12: the sliders and curves carry the components' names, not c1-c16."""
    _new(qtbot, tab, _tsv(tmp_path / "one.tsv"))
    names = list(tab.rig.space.names)
    assert [lab.text() for lab in tab.slider_labels] == [f"{j + 1} {n}"
                                                        for j, n in enumerate(names)]
    assert names[3] in tab.sliders[3].toolTip() and "±3" in tab.sliders[3].toolTip()
    legend = tab.timeline.curves_legend()
    assert all(n in legend for n in names)
    assert not any(lab.text().startswith("c") for lab in tab.slider_labels)
