"""Animate tab benchmark (run under Xvfb): playback frame rate in the 3D viewer, time from a
slider edit to the redrawn face, time to open a 60 s performance.

    xvfb-run -a -s "-screen 0 1600x1200x24" python benchmarks/bench_timeline.py [--synthetic]

``--synthetic`` uses the small synthetic speech model of the tests instead of the cached
default one (built once, about a minute, on first use). The ICT Face Model playback (its
skin driven by its own expression shapes, since the speech model lives on the built-in
template) is measured when ``../shared/data/ict-facekit`` is there. Prints the load (uptime):
on a shared machine software OpenGL is what limits the frame rate.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SENTENCE = ("start\tend\tphone\n0.00\t0.10\tSIL\n0.10\t0.18\tHH\n0.18\t0.30\tAH\n0.30\t0.38\tL\n"
            "0.38\t0.55\tOW\n0.55\t0.62\tM\n0.62\t0.75\tAY\n0.75\t0.83\tF\n0.83\t0.93\tR\n"
            "0.93\t1.05\tEH\n1.05\t1.12\tN\n1.12\t1.18\tD\n1.18\t1.40\tSIL\n")


def _load() -> str:
    return os.popen("uptime").read().strip().split("load average:")[-1].strip()


def _long_tsv(path: Path, seconds: float) -> Path:
    rows = [r.split("\t") for r in SENTENCE.strip().splitlines()[1:]]
    out, t = ["start\tend\tphone"], 0.0
    while t + 1.4 <= seconds:
        for a, b, ph in rows:
            if ph == "SIL" and out[-1].endswith("SIL"):
                s, _, _ = out.pop().split("\t")
                out.append(f"{float(s):.3f}\t{t + float(b):.3f}\tSIL")
                continue
            out.append(f"{t + float(a):.3f}\t{t + float(b):.3f}\t{ph}")
        t += 1.4
    path.write_text("\n".join(out) + "\n")
    return path


def _patch_synthetic() -> None:
    from tests.synthetic_speech import install_synthetic_model

    install_synthetic_model()


def _wait(app, cond, timeout=900.0) -> None:
    t0 = time.perf_counter()
    while not cond():
        app.processEvents()
        time.sleep(0.002)
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError("timed out")


def _play(app, tab, seconds: float) -> dict:
    pb = tab.playback
    pb.set_time(pb.start)
    shown: list[int] = []
    errors: list[float] = []
    tab.frame_times_ms.clear()
    t0 = time.perf_counter()

    def on_time(t, f):                 # the playhead against the wall clock when a frame starts
        shown.append(f)
        errors.append(abs((time.perf_counter() - t0) - (t - pb.start)))

    pb._time_listeners.insert(0, on_time)       # before the tab draws the frame
    viewer = tab.window.viewer
    renders = viewer.render_count
    t0 = time.perf_counter()
    pb.play()
    _wait(app, lambda: not pb.playing or time.perf_counter() - t0 > seconds)
    elapsed = time.perf_counter() - t0
    pb.pause()
    pb.unsubscribe(on_time)
    # frames on screen: the viewer's renders (a frame set but not rendered before the next one
    # came was never seen)
    distinct = min(len(set(shown)), viewer.render_count - renders)
    expected = int(elapsed * pb.fps) + 1
    draw = np.array(tab.frame_times_ms) if tab.frame_times_ms else np.zeros(1)
    return {"shown": distinct, "expected": min(expected, pb.n_frames), "elapsed": elapsed,
            "fps": distinct / elapsed, "draw_ms": float(np.median(draw)),
            "drift_ms": 1000 * max(errors[1:], default=0.0)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--synthetic", action="store_true", help="synthetic speech model (fast)")
    ap.add_argument("--seconds", type=float, default=3.0, help="playback to time (s)")
    ap.add_argument("--size", default="1280x800", help="window size (default 1280x800)")
    args = ap.parse_args(argv)
    if args.synthetic:
        _patch_synthetic()
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    from app.views.main_window import MainWindow

    win = MainWindow()
    w, h = (int(x) for x in args.size.split("x"))
    win.resize(w, h)
    win.show()
    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    app.processEvents()
    tmp = Path(tempfile.mkdtemp(prefix="bench-timeline-"))
    print(f"load before: {_load()}  (2 cores shared; software OpenGL under Xvfb)")

    # a short performance: playback and slider edits
    t0 = time.perf_counter()
    job = tab.generate(phonemes=str(_long_tsv(tmp / "s.tsv", 4.2)), show_dialog=False)
    _wait(app, lambda: not job.running)
    _wait(app, lambda: tab.doc is not None)
    print(f"new 4.2 s performance (incl. loading the speech model): "
          f"{time.perf_counter() - t0:.2f} s")
    r = _play(app, tab, args.seconds)
    print(f"playback, built-in template, viewer {win.viewer.width()}x{win.viewer.height()}: "
          f"{r['fps']:.1f} frames/s shown of {tab.playback.fps:g} ({r['shown']} of "
          f"{r['expected']} frames in {r['elapsed']:.2f} s, {r['expected'] - r['shown']} dropped), "
          f"draw {r['draw_ms']:.0f} ms/frame median, playhead vs wall clock within {r['drift_ms']:.1f} ms")

    i = len(tab.doc.instances()) // 2
    tab.timeline.selected = [i]
    tab._update_inspector()
    tab.playback.set_time(tab.doc.instances()[i].time)
    _wait(app, lambda: tab._shown_frame == tab.playback.frame)
    lat = []
    for k in range(8):
        tab.sliders[0].sliderPressed.emit()
        t0 = time.perf_counter()
        tab.sliders[0].setValue(20 * (k + 1) * (-1) ** k)
        _wait(app, lambda: tab._shown_frame == tab.playback.frame)
        lat.append(1000 * (time.perf_counter() - t0))
    print(f"slider edit -> redrawn face: {np.median(lat):.0f} ms median "
          f"({min(lat):.0f}-{max(lat):.0f} ms over {len(lat)} edits; target < 50 ms)")

    # a 60 s performance: generate, then time opening it in the tab
    job = tab.generate(phonemes=str(_long_tsv(tmp / "long.tsv", 60.0)), show_dialog=False)
    _wait(app, lambda: not job.running)
    name = tab.name
    tab.open_performance("take 1")                 # away from it, then back
    _wait(app, lambda: tab._shown_frame == tab.playback.frame)
    t0 = time.perf_counter()
    tab.open_performance(name)
    _wait(app, lambda: tab._shown_frame == tab.playback.frame and tab.name == name)
    app.processEvents()
    print(f"open a {tab.doc.end:.0f} s performance ({len(tab.doc.instances())} visemes, "
          f"{tab.playback.n_frames} frames) in the tab: {time.perf_counter() - t0:.2f} s")

    from app.datasets import dataset

    ict = dataset("ict-facekit")
    if ict is not None and (ict / "ict_face_model_light.npz").exists():
        from app.io.ict import load_ict_template

        tpl = load_ict_template(ict / "ict_face_model_light.npz")
        win.viewer.set_template(tpl)
        app.processEvents()
        n = int(args.seconds * 25)
        ts = np.arange(n) / 25.0
        v = tpl.vertices
        low = np.exp(-((v[:, 1] - v[:, 1].min()) / (0.3 * np.ptp(v[:, 1]))) ** 2)
        field = np.zeros_like(v)
        field[:, 1] = -0.05 * np.ptp(v[:, 1]) * low      # a smooth jaw-like drop (the viewer's
        frames = [v + np.sin(np.pi * t) ** 2 * field for t in ts]   # cost ignores the shape)
        t0 = time.perf_counter()
        shown = 0
        while True:                                # wall clock, dropping late frames
            k = int((time.perf_counter() - t0) * 25)
            if k >= n:
                break
            win.viewer.set_skin(frames[k])
            shown += 1
            app.processEvents()
        el = time.perf_counter() - t0
        print(f"playback, ICT Face Model ({tpl.n_vertices} vertices): {shown / el:.1f} frames/s "
              f"shown of 25 ({shown} of {n} frames)")
    else:
        print("ICT Face Model not found (../shared/data/ict-facekit): not measured")
    print(f"load after: {_load()}")
    from PySide6.QtWidgets import QMessageBox

    win.ask_save_changes = lambda: QMessageBox.Discard
    win.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
