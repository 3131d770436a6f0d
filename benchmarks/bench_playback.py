"""Playback and jaw-step speed of the Animate tab: this tree against an older commit, same run.

Run under a virtual X server (software OpenGL, the CI set-up):

    xvfb-run -a -s "-screen 0 1280x1024x24" python benchmarks/bench_playback.py [--rounds 2]

The older code (``--baseline``, default main before the playback work) is taken out of git
into a temporary folder; each round runs it and this tree in turn, each in a fresh process on the
same X server, so both meet the same machine and load. Each process measures:

* playback of a 242-frame performance (9.64 s at 25 frames/s; synthetic speech model) in the
  1280 x 800 main window, once plain and once with feature points and labels on: frames shown
  (renders of the viewer while playing) of the frames due (those the clock passed), CPU ms per
  shown frame (all threads: llvmpipe renders in two) and the largest lag of a drawn frame
  behind the clock's frame at the moment it was drawn;
* the viewer's jaw-slider step with feature points and labels on (800 x 700 px, three-quarter
  view, as ``bench_viewer.py``): from the slider move until the frame is on screen, wall and CPU;
  once rendered by an explicit ``flush()`` (as ``bench_viewer.py``), once left to the event loop
  (three turns of it, as in a slider drag).

Prints the median of the rounds per figure and variant, old / new ratios and the load average.
Targets: no dropped frame at low load, a jaw step under 40 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: main just before the playback work (issue 25, item 14) was merged: the same mouth shading,
#: the older playback and viewer update (the work began on 857544a)
BASELINE = "340b825"
SENTENCE = [(0.00, 0.10, "SIL"), (0.10, 0.18, "HH"), (0.18, 0.30, "AH"), (0.30, 0.38, "L"),
            (0.38, 0.55, "OW"), (0.55, 0.62, "M"), (0.62, 0.75, "AY"), (0.75, 0.83, "F"),
            (0.83, 0.93, "R"), (0.93, 1.05, "EH"), (1.05, 1.12, "N"), (1.12, 1.18, "D"),
            (1.18, 1.40, "SIL")]


def _phonemes(path: Path, seconds: float = 9.64) -> Path:
    """A phoneme table of the sentence said over and over, ``seconds`` long."""
    reps = int(np.ceil(seconds / 1.4))
    scale = seconds / (1.4 * reps)
    rows = []
    for r in range(reps):
        for a, b, ph in SENTENCE:
            a, b = (1.4 * r + a) * scale, (1.4 * r + b) * scale
            if ph == "SIL" and rows and rows[-1][2] == "SIL":
                rows[-1] = (rows[-1][0], b, "SIL")
            else:
                rows.append((a, b, ph))
    path.write_text("start\tend\tphone\n" + "".join(f"{a:.4f}\t{b:.4f}\t{p}\n" for a, b, p in rows))
    return path


def _wait(app, cond, timeout=600.0) -> None:
    t0 = time.perf_counter()
    while not cond():
        app.processEvents()
        time.sleep(0.001)
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError("timed out")


def _play(app, tab, viewer) -> dict:
    """Play the whole performance once; what was drawn against what the clock asked for."""
    pb = tab.playback
    pb.set_time(pb.start)
    _wait(app, lambda: tab._shown_frame == pb.frame)
    for _ in range(5):
        app.processEvents()
    lags = []
    t_play = [0.0]

    def drawn(*_args):                  # each render while playing: the frame it shows
        if pb.playing:
            clock = pb.frame_of(pb.start + time.perf_counter() - t_play[0])
            lags.append(clock - tab._shown_frame)

    rw = viewer.plotter.render_window
    tag = rw.AddObserver("EndEvent", drawn)
    r0, c0 = viewer.render_count, time.process_time()
    t_play[0] = time.perf_counter()
    pb.play()
    _wait(app, lambda: not pb.playing)
    elapsed = time.perf_counter() - t_play[0]
    cpu = time.process_time() - c0
    rw.RemoveObserver(tag)
    shown = viewer.render_count - r0
    due = min(pb.n_frames, int(elapsed * pb.fps) + 1)
    return {"frames": pb.n_frames, "due": due, "shown": shown, "elapsed_s": elapsed,
            "cpu_ms_per_frame": 1000.0 * cpu / max(shown, 1),
            "max_lag_frames": int(max(lags, default=0))}


def _jaw_steps(app, repeat: int) -> dict:
    from app.io.template_io import load_builtin_template
    from app.views.viewer import HeadViewer

    v = HeadViewer()
    v.resize(800, 700)
    v.show()
    app.processEvents()
    v.set_template(load_builtin_template())
    v.act_fp.setChecked(True)
    v.act_labels.setChecked(True)
    v.set_view("three_quarter")
    for i in range(6):                                   # warm up (shaders, label atlas)
        v.jaw_slider.setValue(20 + 10 * i)
        v.flush()
        app.processEvents()
    wall, cpu = [], []
    for i in range(repeat):
        app.processEvents()
        t0, c0 = time.perf_counter(), time.process_time()
        v.jaw_slider.setValue(20 + 10 * (i % 10))
        v.flush()
        app.processEvents()
        wall.append(1000.0 * (time.perf_counter() - t0))
        cpu.append(1000.0 * (time.process_time() - c0))
    loop_wall, loop_cpu = [], []          # as a slider drag runs: the event loop renders
    for i in range(repeat):
        app.processEvents()
        t0, c0 = time.perf_counter(), time.process_time()
        v.jaw_slider.setValue(20 + 10 * (i % 10))
        for _ in range(3):
            app.processEvents()
        loop_wall.append(1000.0 * (time.perf_counter() - t0))
        loop_cpu.append(1000.0 * (time.process_time() - c0))
    v.close()
    return {"jaw_wall_ms": float(np.median(wall)), "jaw_cpu_ms": float(np.median(cpu)),
            "jaw_loop_wall_ms": float(np.median(loop_wall)),
            "jaw_loop_cpu_ms": float(np.median(loop_cpu))}


def child(repeat: int) -> dict:
    """One variant's measurements (this process's ``app`` is the tree on ``sys.path``)."""
    from tests.synthetic_speech import install_synthetic_model

    install_synthetic_model()
    from PySide6.QtWidgets import QApplication, QMessageBox

    app = QApplication.instance() or QApplication([])
    from app.views.main_window import MainWindow

    out = {"load_before": os.getloadavg()[0]}
    win = MainWindow()
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.resize(1280, 800)
    win.show()
    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    app.processEvents()
    tmp = Path(tempfile.mkdtemp(prefix="bench-playback-"))
    job = tab.generate(phonemes=str(_phonemes(tmp / "s.tsv")), show_dialog=False)
    _wait(app, lambda: not job.running)
    _wait(app, lambda: tab.doc is not None)
    viewer = win.viewer
    _play(app, tab, viewer)                               # warm up
    out["plain"] = _play(app, tab, viewer)
    viewer.act_fp.setChecked(True)
    viewer.act_labels.setChecked(True)
    out["points"] = _play(app, tab, viewer)
    win.close()
    out.update(_jaw_steps(app, repeat))
    out["load_after"] = os.getloadavg()[0]
    return out


def _tree(rev: str, into: Path) -> Path:
    """The ``app``, ``tests`` and ``resources`` folders of commit ``rev`` under ``into``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "app", "tests", "resources"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def _run(tree: Path, repeat: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), VISEME_STUDIO_NO_SOUND="1")
    r = subprocess.run([sys.executable, __file__, "--child", "--repeat", str(repeat)],
                       cwd=str(tree), env=env, capture_output=True, text=True, timeout=900)
    line = [s for s in r.stdout.splitlines() if s.startswith("{")]
    if r.returncode != 0 or not line:
        raise RuntimeError(f"benchmark process failed ({tree}):\n{r.stdout}\n{r.stderr[-3000:]}")
    return json.loads(line[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="old/new pairs to run (default 2)")
    ap.add_argument("--repeat", type=int, default=20, help="jaw steps timed (default 20)")
    ap.add_argument("--baseline", default=BASELINE, help=f"older commit (default {BASELINE})")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("needs an X display: run under xvfb-run -a -s '-screen 0 1280x1024x24'")
        return 2
    if args.child:
        print(json.dumps(child(args.repeat)))
        return 0
    results: dict[str, list[dict]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="bench-playback-old-") as tmp:
        trees = {"old": _tree(args.baseline, Path(tmp)), "new": ROOT}
        print(f"baseline {args.baseline} against this tree; {args.rounds} rounds; load average "
              f"at the start {os.getloadavg()[0]:.2f} (2 cores shared; llvmpipe under Xvfb)")
        for k in range(args.rounds):
            for name in ("old", "new"):
                r = _run(trees[name], args.repeat)
                results[name].append(r)
                print(f"  round {k + 1} {name}: load {r['load_before']:.1f}-{r['load_after']:.1f}; "
                      f"plain {r['plain']['shown']}/{r['plain']['due']} shown, "
                      f"{r['plain']['cpu_ms_per_frame']:.1f} CPU ms/frame; with points "
                      f"{r['points']['shown']}/{r['points']['due']}, "
                      f"{r['points']['cpu_ms_per_frame']:.1f}; jaw step {r['jaw_wall_ms']:.1f} ms "
                      f"({r['jaw_cpu_ms']:.1f} CPU)", flush=True)

    def med(name, *path):
        vals = []
        for r in results[name]:
            for p in path:
                r = r[p]
            vals.append(r)
        return float(np.median(vals))

    rows = [("playback: frames shown of 242 due", ("plain", "shown"), "{:.0f}", False),
            ("playback: CPU ms per shown frame", ("plain", "cpu_ms_per_frame"), "{:.1f}", True),
            ("playback: largest lag behind the clock (frames)", ("plain", "max_lag_frames"),
             "{:.0f}", False),
            ("with points + labels: frames shown of 242", ("points", "shown"), "{:.0f}", False),
            ("with points + labels: CPU ms per shown frame", ("points", "cpu_ms_per_frame"),
             "{:.1f}", True),
            ("jaw step, points + labels: wall ms", ("jaw_wall_ms",), "{:.1f}", True),
            ("jaw step, points + labels: CPU ms", ("jaw_cpu_ms",), "{:.1f}", True),
            ("jaw step through the event loop: wall ms", ("jaw_loop_wall_ms",), "{:.1f}", True),
            ("jaw step through the event loop: CPU ms", ("jaw_loop_cpu_ms",), "{:.1f}", True)]
    print(f"\n{'median of the rounds':50s} {'old':>8s} {'new':>8s} {'old/new':>8s}")
    for label, path, fmt, ratio in rows:
        o, n = med("old", *path), med("new", *path)
        cell = f"{o / n:7.2f}x" if ratio and n > 0 else ""
        print(f"{label:50s} {fmt.format(o):>8s} {fmt.format(n):>8s} {cell:>8s}")
    loads = [r[k] for v in results.values() for r in v for k in ("load_before", "load_after")]
    print(f"load average during the runs: {min(loads):.1f}-{max(loads):.1f}")
    new_jaw = med("new", "jaw_wall_ms")
    shown, due = med("new", "plain", "shown"), med("new", "plain", "due")
    print(f"targets: jaw step < 40 ms {'met' if new_jaw < 40 else 'MISSED'} ({new_jaw:.1f} ms); "
          f"no dropped frame {'met' if shown >= due else 'MISSED'} ({shown:.0f} of {due:.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
