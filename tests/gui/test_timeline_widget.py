"""The timeline widget alone (no 3D viewer): zoom about the pointer, pan, snapping to frames
and phoneme boundaries, scrubbing through the one time path, rubber-band selection."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt

from app.io.phoneme_files import read_table
from app.model.animation.performance import PerformanceDoc
from app.model.animation.playback import Playback
from app.model.speech.transcription import transcribe
from app.views.timeline import TimelineView


@pytest.fixture
def view(qtbot, tmp_path):
    p = tmp_path / "ma.tsv"
    p.write_text("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
                 "0.6\t0.8\tIY\n0.8\t1.0\tSIL\n")
    doc = PerformanceDoc("take", {"kind": "tsv", "path": str(p)}, transcribe(read_table(p)))
    pb = Playback(doc.start, doc.end, doc.fps)
    v = TimelineView(pb)
    qtbot.addWidget(v)
    v.resize(900, 500)
    v.show()
    qtbot.waitExposed(v)
    curves = np.zeros((pb.n_frames, 16))
    v.set_content(doc, curves, curves, np.sin(np.arange(16000) / 10.0).astype(np.float32), 16000,
                  keep_view=False)
    return v


def test_zoom_pan_snap_scrub(view, qtbot):
    pps = view.pps
    x = view.x_of(0.5)
    view.zoom(2.0, x)
    assert view.pps == pytest.approx(2 * pps) and view.x_of(0.5) == pytest.approx(x)
    t0 = view.t0
    qtbot.mousePress(view, Qt.MiddleButton, pos=QPoint(400, 300))
    qtbot.mouseMove(view, QPoint(300, 300))
    qtbot.mouseRelease(view, Qt.MiddleButton, pos=QPoint(300, 300))
    assert view.t0 == pytest.approx(t0 + 100 / view.pps)
    assert view.snap_time(0.3 + 2 / view.pps) == pytest.approx(0.3)        # phoneme boundary
    assert view.snap_time(0.415) == pytest.approx(0.4)                     # frame grid (25 fps)
    view.snap = False
    assert view.snap_time(0.415) == pytest.approx(0.415)
    view.fit()
    seen = []
    view.playback.subscribe(lambda t, f: seen.append(f))
    qtbot.mouseClick(view, Qt.LeftButton, pos=QPoint(int(view.x_of(0.62)), 10))   # the ruler
    assert view.playback.frame == 15 and seen[-1] == 15


def test_rubber_band_and_shift_select(view, qtbot):
    inst = view.doc.instances()
    y = int(view.lane_rect("visemes").center().y())
    qtbot.mouseClick(view, Qt.LeftButton, pos=view.viseme_centre(1).toPoint())
    assert view.selected == [1]
    qtbot.mouseClick(view, Qt.LeftButton, Qt.ShiftModifier, pos=view.viseme_centre(3).toPoint())
    assert view.selected == [1, 3]
    view.pps = 400.0 / (view.doc.end - view.doc.start)      # the performance ends at x = 492
    view.t0 = view.doc.start
    empty = int(view.x_of(view.doc.end) + 40)
    assert view.viseme_at(empty) is None
    qtbot.mousePress(view, Qt.LeftButton, pos=QPoint(empty, y))         # a band from empty room
    qtbot.mouseMove(view, QPoint(int(view.x_of(inst[-2].time)), y))
    qtbot.mouseRelease(view, Qt.LeftButton, pos=QPoint(int(view.x_of(inst[-2].time)), y))
    assert view.selected == [len(inst) - 2, len(inst) - 1]
    assert view.lane_at(QPointF(0, 5).y()) == "ruler"
