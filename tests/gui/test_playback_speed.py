"""Playback in the Animate tab: the shown frame follows the clock, a late frame is skipped for the
latest one (and counted), and a frame's update is cheap next to its render.

The clock test drives the playback with a fake clock, so it is exact. The cost test plays two
seconds on the wall clock with feature points and labels on, in the default 1280 x 800 window, and
compares the CPU time the frame update takes besides the render (posing the frame, moving the
arrays, the labels, the timeline's paint) with the render's: CPU time, not wall time, so the
ratio hardly moves with the machine's load. Measured with ``frame_costs`` below at load 11-15:
0.40-0.41 on commit 857544a (the timeline redrew all its lanes for every frame: 6 ms of the
9 ms), 0.15-0.17 now.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

#: the update may cost at most this share of the render's CPU (0.15-0.17 now, 0.40 before)
MAX_UPDATE_SHARE = 0.3


def _phonemes(path, seconds: float):
    """A phoneme table ``seconds`` long (M, AA, P said over and over between two silences)."""
    rows, t, k = ["start\tend\tphone", "0.000\t0.100\tSIL"], 0.1, 0
    while t + 0.1 < seconds - 0.1:
        rows.append(f"{t:.3f}\t{t + 0.1:.3f}\t{('M', 'AA', 'P')[k % 3]}")
        t, k = t + 0.1, k + 1
    rows.append(f"{t:.3f}\t{seconds:.3f}\tSIL")
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def tab(make_window, synthetic_model, tmp_path, qtbot):
    win = make_window(size=(1280, 800))
    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    tab.generate(phonemes=str(_phonemes(tmp_path / "s.tsv", 3.0)), show_dialog=False)
    qtbot.waitUntil(lambda: tab.doc is not None, timeout=60_000)
    tab.timeline.fit()                                   # the playhead never scrolls it
    qtbot.waitUntil(lambda: tab._shown_frame == tab.playback.frame, timeout=10_000)
    assert not win.errors
    return tab


def _drawn_skin(tab) -> np.ndarray:
    return np.asarray(tab.window.viewer.head.skin.points)


def test_shown_frame_follows_the_clock(tab):
    now = [100.0]
    pb = tab.playback
    pb._clock = lambda: now[0]
    clip = tab.clip
    pb.set_time(pb.start)
    pb.play()                                             # frame 0 drawn at once
    assert (tab.frames_shown, pb.frames_due, tab._shown_frame) == (1, 1, 0)
    # the timer waits for the next frame's start (40 ms at 25 frames/s)
    assert 38 <= tab._timer.interval() <= 41 or tab._timer.interval() == 0

    now[0] += 0.041                                       # frame 1 is due: drawn
    tab._tick()
    assert tab._shown_frame == 1 and tab.frames_shown == 2 and pb.frames_due == 2
    np.testing.assert_allclose(_drawn_skin(tab), clip.skin(1), atol=1e-3)
    assert 37 <= tab._timer.interval() <= 40               # the rest of frame 1, then frame 2

    now[0] += 0.010                                       # still frame 1: nothing drawn
    renders = tab.window.viewer.render_count
    tab._tick()
    assert tab.frames_shown == 2 and tab.window.viewer.render_count == renders

    now[0] += 0.200                                       # drawing was late by five frames:
    tab._tick()                                           # the latest one is shown, the four
    assert tab._shown_frame == 6                          # before it are dropped and counted
    assert pb.frames_due == 7 and tab.frames_shown == 3
    np.testing.assert_allclose(_drawn_skin(tab), clip.skin(6), atol=1e-3)

    now[0] += 10.0                                        # past the end: the last frame, stop
    tab._tick()
    assert not pb.playing and tab._shown_frame == pb.n_frames - 1
    assert pb.frames_due == pb.n_frames and tab.frames_shown == 4
    assert not tab._timer.isActive()


def frame_costs(app, tab, seconds: float = 2.0) -> dict:
    """Play ``seconds`` on the wall clock and return CPU milliseconds per shown frame: the
    render's (the viewer's render call, all threads: llvmpipe rasterises in its own) and the
    update's besides it (the tab's frame handler without the render, plus the timeline's paint;
    this thread's CPU). CPU time does not count the time the machine gave to others, so the two
    hardly move with the load. Uses only what the tab had before this version, so that it can
    measure the older code too."""
    viewer = tab.window.viewer
    plotter, timeline = viewer.plotter, tab.timeline
    cost = {"render": 0.0, "handler": 0.0, "inside": 0.0, "paint": 0.0}
    inside = [False]
    real_render, real_show = plotter._render, tab._show_frame

    def timed_render(*args, **kwargs):
        c0, t0 = time.process_time(), time.thread_time()
        try:
            return real_render(*args, **kwargs)
        finally:
            cost["render"] += time.process_time() - c0
            if inside[0]:
                cost["inside"] += time.thread_time() - t0

    def timed_show(frame):
        t0 = time.thread_time()
        inside[0] = True
        try:
            real_show(frame)
        finally:
            inside[0] = False
        cost["handler"] += time.thread_time() - t0

    def timed_paint(event):
        t0 = time.thread_time()
        type(timeline).paintEvent(timeline, event)
        cost["paint"] += time.thread_time() - t0

    # instance attributes: the tab and the viewer call these through ``self``, and Qt calls an
    # instance's own paintEvent (a class attribute changed later is not seen)
    plotter._render, tab._show_frame, timeline.paintEvent = timed_render, timed_show, timed_paint
    props = plotter.renderer.GetViewProps().GetNumberOfItems()
    renders = viewer.render_count
    try:
        pb = tab.playback
        pb.set_time(pb.start)
        pb.play()
        t0 = time.perf_counter()
        while pb.playing and time.perf_counter() - t0 < seconds:
            app.processEvents()
            time.sleep(0.001)
        pb.pause()
        app.processEvents()
    finally:
        del plotter._render, tab._show_frame, timeline.paintEvent
    n = max(viewer.render_count - renders, 1)
    return {"renders": viewer.render_count - renders,
            "render_cpu_ms": 1000.0 * cost["render"] / n,
            "update_cpu_ms": 1000.0 * (cost["handler"] - cost["inside"] + cost["paint"]) / n,
            "paint_cpu_ms": 1000.0 * cost["paint"] / n,
            "props_added": plotter.renderer.GetViewProps().GetNumberOfItems() - props}


def test_frame_update_is_cheap_next_to_the_render(tab, qtbot):
    from PySide6.QtWidgets import QApplication

    viewer = tab.window.viewer
    viewer.act_fp.setChecked(True)
    viewer.act_labels.setChecked(True)
    lanes = tab.timeline.lane_paints
    costs = frame_costs(QApplication.instance(), tab)
    print(f"frame costs: {costs}")
    assert costs["renders"] >= 5, costs                  # it played (even on a busy machine)
    share = costs["update_cpu_ms"] / costs["render_cpu_ms"]
    assert share < MAX_UPDATE_SHARE, costs
    assert costs["props_added"] == 0, "a frame created actors"
    assert tab.frames_shown == costs["renders"], "a frame was set but never rendered"
    assert tab.frames_shown <= tab.playback.frames_due
    # the timeline's lanes are drawn once at most (the playhead strip comes from the picture)
    assert tab.timeline.lane_paints - lanes <= 1
