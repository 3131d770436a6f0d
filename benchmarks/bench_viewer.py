"""Viewer redraw speed: the in-place viewer against the old rebuild-everything viewer, same run.

Run under a virtual X server (software OpenGL, the CI set-up):

    xvfb-run -a -s "-screen 0 1280x1024x24" python benchmarks/bench_viewer.py [--repeat 20]

Each case times one user-visible change, from the call until the new frame is drawn: the change,
its render and the Qt paint that shows it (``processEvents``). Both viewers are 800 x 700 pixels,
show the built-in head with feature points and labels on (the heaviest set-up), and are measured
alternately in the same process. Prints median and 90th percentile milliseconds per case and the
ratio old / new, plus the load average. Targets: a shape change under 40 ms, a toggle under
100 ms.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

TARGETS_MS = {"shape": 40.0, "toggle": 100.0}


def _time(app, viewer, action, repeat: int, new: bool) -> tuple[list[float], list[float]]:
    """Wall and CPU (all threads of the process: llvmpipe renders in threads) ms per change."""
    wall, cpu = [], []
    for i in range(repeat):
        app.processEvents()
        t0, c0 = time.perf_counter(), time.process_time()
        action(i)
        if new:
            viewer.flush()
        app.processEvents()
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    return wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15, help="timed repeats per case (default 15)")
    ap.add_argument("--size", type=int, nargs=2, default=(800, 700), metavar=("W", "H"))
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("needs an X display: run under xvfb-run -a -s '-screen 0 1280x1024x24'")
        return 2

    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication(sys.argv[:1])
    from _baseline_viewer import OldHeadViewer

    from app.datasets import dataset
    from app.io.template_io import load_builtin_template
    from app.views.viewer import HeadViewer

    t = load_builtin_template()
    other = None
    ict = dataset("ict-facekit")
    if ict is not None:
        from app.io.ict import load_ict_template

        other = load_ict_template(ict / "ict_face_model_light.npz")

    rng = np.random.default_rng(0)
    bumps = [t.vertices + rng.normal(0.0, 0.3, (1, 3)) * np.sin(t.vertices / (8.0 + k))
             for k in range(8)]
    frames = [t.posed(np.deg2rad(2.0 * k)) for k in range(8)]

    viewers = {}
    for name, cls in (("old", OldHeadViewer), ("new", HeadViewer)):
        v = cls()
        v.resize(*args.size)
        v.show()
        app.processEvents()
        v.set_template(t)
        v.act_fp.setChecked(True)
        v.act_labels.setChecked(True)
        v.set_view("three_quarter")
        app.processEvents()
        viewers[name] = v

    def cases(v, new):
        c = {
            "shape: set_skin (deformed skin)": ("shape", lambda i: v.set_skin(bumps[i % 8])),
            "shape: jaw slider step": ("shape", lambda i: v.jaw_slider.setValue(
                20 + 10 * (i % 10))),
            "toggle: wireframe": ("toggle", lambda i: v.act_wire.toggle()),
            "toggle: texture": ("toggle", lambda i: v.act_texture.toggle()),
            "toggle: labels": ("toggle", lambda i: v.act_labels.toggle()),
            "toggle: feature points": ("toggle", lambda i: v.act_fp.toggle()),
            "toggle: a part (tongue)": ("toggle", lambda i: v._part_actions["tongue"].toggle()),
        }
        if new:
            c["shape: set_frame (skin + parts)"] = ("shape", lambda i: v.set_frame(frames[i % 8]))
        if other is not None:
            c["template switch (built-in <-> ICT)"] = (
                "switch", lambda i: v.set_template(other if i % 2 == 0 else t))
        return c

    cold = {}
    if other is not None:  # the first time a template is shown (built, nothing cached)
        for name, v in viewers.items():
            w, c = _time(app, v, lambda i, v=v: v.set_template(other), 1, name == "new")
            cold[name] = (w[0], c[0])
            v.set_template(t)
            app.processEvents()
    for v in viewers.values():  # warm up: shaders, label fonts, the ICT template's first build
        for _, action in cases(v, v is viewers["new"]).values():
            for i in range(2):
                action(i)
                app.processEvents()
        v.set_template(t)
        v.act_fp.setChecked(True)
        v.act_labels.setChecked(True)
        v.act_wire.setChecked(False)
        v.act_texture.setChecked(True)
        app.processEvents()

    print(f"viewer redraw, {args.size[0]} x {args.size[1]} px, built-in head "
          f"({t.n_vertices} skin vertices, {len(t.parts)} parts, {len(t.feature_points)} FPs "
          f"with labels), {args.repeat} repeats; load average before: {os.getloadavg()[0]:.2f}")
    print(f"{'case':38s} {'old ms med/p90':>15s} {'new ms med/p90':>15s} {'old/new':>7s} "
          f"{'CPU ms old/new':>15s}  target")
    worst = {}
    new_cases = cases(viewers["new"], True)
    old_cases = cases(viewers["old"], False)
    for label, (kind, action) in new_cases.items():
        res, cpu = {}, {}
        for name, v in viewers.items():
            if name == "old" and label not in old_cases:
                continue
            act = action if name == "new" else old_cases[label][1]
            if kind == "toggle":  # even count: the state ends where it started
                n = args.repeat + (args.repeat % 2)
            else:
                n = args.repeat
            # the old viewer re-renders 5 times a second by itself: not while the new one is timed
            old_timer = viewers["old"].plotter.render_timer
            if name == "new":
                old_timer.stop()
            w, c = _time(app, v, act, n, name == "new")
            if name == "new":
                old_timer.start()
            res[name], cpu[name] = np.asarray(w), np.asarray(c)
        new_med = float(np.median(res["new"]))
        cell = {k: f"{np.median(r):6.1f}/{np.percentile(r, 90):6.1f}" for k, r in res.items()}
        ratio = f"{np.median(res['old']) / new_med:6.1f}x" if "old" in res else "    --"
        cpu_cell = "/".join(f"{np.median(cpu[k]):.1f}" for k in ("old", "new") if k in cpu)
        target = TARGETS_MS.get(kind)
        verdict = "" if target is None else (f"< {target:.0f} ms " +
                                             ("met" if new_med < target else "MISSED"))
        print(f"{label:38s} {cell.get('old', '--'):>15s} {cell['new']:>15s} {ratio:>7s} "
              f"{cpu_cell:>15s}  {verdict}")
        if target is not None:
            worst[kind] = max(worst.get(kind, 0.0), new_med)
    if cold:
        (wo, co), (wn, cn) = cold["old"], cold["new"]
        print(f"{'first show of the ICT template (cold)':38s} {wo:15.1f} {wn:15.1f} "
              f"{wo / wn:6.1f}x {co:7.1f}/{cn:.1f}")
    rc = viewers["new"].render_count
    print(f"load average after: {os.getloadavg()[0]:.2f}; new viewer renders made: {rc}")
    for v in viewers.values():
        v.close()
    return 0 if all(worst[k] < TARGETS_MS[k] for k in worst) else 1


if __name__ == "__main__":
    sys.exit(main())
