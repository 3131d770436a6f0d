"""README figures of the animation benchmark (called by ``bench_animate.py --figures DIR``):

* ``animate_components.png``: two Viseme Space coordinates over time for one held-out sentence of
  a left-out person, ground truth (the captured skin projected into Viseme Space) against this
  method, straight interpolation and OpenFaceFX (as the paper's Fig. 13), viseme keys marked;
* ``animate_filmstrip.png``: six frames of the same sentence, ground truth above, synthesis below.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def component_plot(ev, person: str, sid: str, defaults: dict, out: Path, methods: dict,
                   default: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from app.model.studio.library import simulate_performance

    fold = ev.folds[person]
    perf = simulate_performance(ev.lib, person, sid)
    truth = fold.space.encode(perf.skin - fold.neutral[None])
    spread = truth.std(axis=0)
    names = list(fold.space.names)
    first = int(np.argmax(spread))
    lip = [j for j in np.argsort(-spread) if "lip" in names[j] and j != first]
    pick = [first, int(lip[0]) if lip else int(np.argsort(-spread)[1])]
    shown = {"this method " + default[4:]: methods[default](defaults),
             "(b) straight interpolation": methods["(b) linear interpolation"](defaults),
             "(e) OpenFaceFX": methods["(e) OpenFaceFX curves"](defaults)}
    curves = {k: ev.curves(fold, sid, perf.times, st)[0] for k, st in shown.items()}
    _, trn = ev.curves(fold, sid, perf.times, shown[next(iter(shown))])
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    styles = ["-", "--", ":"]
    for ax, j in zip(axes, pick):
        ax.plot(perf.times, truth[:, j], color="k", lw=2.2, label="ground truth")
        for (k, c), ls in zip(curves.items(), styles):
            ax.plot(perf.times, c[:, j], ls, lw=1.6, label=k)
        for v in trn.visemes:
            pt = fold.personal[v.viseme].mean[j]
            ax.plot([v.time], [pt], "o", ms=3.5, color="tab:red", alpha=0.7)
        ax.set_ylabel(f"{names[j]} (SD)")
        ax.grid(alpha=0.3)
    top = axes[0]
    for v in trn.visemes:
        if v.viseme != "neutral":
            top.annotate(v.phoneme.lower() or "-", (v.time, 1.0), xycoords=("data", "axes fraction"),
                         ha="center", va="bottom", fontsize=7)
    axes[0].legend(loc="lower right", fontsize=8, ncol=2)
    axes[1].set_xlabel("time (s); red dots: personalised viseme points at their key times")
    fig.suptitle(f"{person} (left out) reading {sid}: \"{ev.lib.sentence(sid).text}\"",
                 fontsize=10, y=0.995)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def filmstrip(ev, person: str, sid: str, defaults: dict, out: Path, setting, n: int = 6,
              size=(260, 300)) -> Path:
    import pyvista as pv
    from PIL import Image, ImageDraw

    from app.model.animation.animate import bilabial_closure, build_clip, tongue_curves
    from app.model.studio.library import simulate_performance
    from app.render.head import HeadActor, set_view

    fold = ev.folds[person]
    perf = simulate_performance(ev.lib, person, sid)
    curves, trn = ev.curves(fold, sid, perf.times, setting)
    character = ev.lib.person_template(person)
    clip = build_clip(character, fold.space, curves, perf.times, perf.fps,
                      tongue=tongue_curves(trn, perf.times),
                      closure=bilabial_closure(trn.visemes, perf.times) if setting.seal else None)
    speech = [i for i, lab in enumerate(perf.visemes) if lab != "neutral"]
    frames = [speech[int(k)] for k in np.linspace(0, len(speech) - 1, n + 2)[1:-1]]
    rows = []
    pl = pv.Plotter(off_screen=True, window_size=list(size))
    try:
        pl.set_background((1.0, 1.0, 1.0))
        actor = HeadActor(pl, character, show_texture=True)
        pl.enable_lightkit()
        set_view(pl, character, "front", zoom=1.5)
        for source in ("truth", "synth"):
            tiles = []
            for i in frames:
                if source == "truth":
                    actor.update(vertices=perf.skin[i], jaw_angle=float(perf.jaw_angle[i]))
                else:
                    actor.update(vertices=clip.skin(i), jaw_angle=float(clip.jaw_angle[i]))
                pl.render()
                img = Image.fromarray(pl.screenshot(return_img=True))
                ImageDraw.Draw(img).text((6, 4), f"{perf.times[i]:.2f} s {perf.phones[i]}",
                                         fill=(0, 0, 0))
                tiles.append(img)
            rows.append(tiles)
    finally:
        pl.close()
    w, h = size
    sheet = Image.new("RGB", (w * n + 110, h * 2), (255, 255, 255))
    d = ImageDraw.Draw(sheet)
    for r, (label, tiles) in enumerate(zip(("ground\ntruth", "synthesis"), rows)):
        d.text((8, r * h + h // 2 - 10), label, fill=(0, 0, 0))
        for c, tile in enumerate(tiles):
            sheet.paste(tile, (110 + c * w, r * h))
    sheet.save(out)
    return out
