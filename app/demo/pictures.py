"""The demo report's pictures, rendered off screen (pyvista ``Plotter(off_screen=True)`` through
:mod:`app.render.viseme_render`, OpenCV for the camera frames) and its SVG charts."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from app.demo import svgplot

#: Colours (BGR) of the tracker's sample states in the tracked-frame picture.
STATE_BGR = {"tracked": (60, 180, 60), "predicted": (0, 160, 255), "filled": (230, 120, 30),
             "missing": (40, 40, 230)}


def scan_picture(scan, out: Path) -> Path:
    from app.io.scans.cylindrical import save_scan_preview

    return save_scan_preview(scan, out)


def fit_pictures(template, fit: dict, character, out_dir: Path, px: int) -> dict[str, Path]:
    """The fitted head with its texture and the per-vertex error against the true head."""
    from app.render.viseme_render import render_faces_png

    skin = character.template.vertices
    a = render_faces_png(character.template, [skin], out_dir / "fit_textured.png",
                         panel=(px, px),
                         view="three_quarter", height_mm=230.0)
    b = render_faces_png(character.template, [skin], out_dir / "fit_error.png",
                         heats=[np.clip(fit["error_mm"], 0, 6)], clim=(0.0, 6.0),
                         panel=(px, px), view="three_quarter", height_mm=230.0)
    return {"fit_textured": a, "fit_error": b}


def tracked_frame_picture(take_folder: Path, out: Path) -> tuple[Path, int, dict]:
    """The frame of a take with the most dots not tracked, its dots coloured by state."""
    from app.capture.recording import open_recording
    from app.capture.track import FLAG_NAMES

    rec = open_recording(take_folder / "take")
    with np.load(take_folder / "tracks2d.npz") as z:
        pos, flags, start = z["positions"], z["flags"], int(z["start"])
    names = {k: FLAG_NAMES[k] for k in FLAG_NAMES}
    tracked = [k for k, v in names.items() if v == "tracked"][0]
    i = int(np.argmax((flags != tracked).sum(axis=1)))
    img = cv2.cvtColor(rec.color(start + i), cv2.COLOR_RGB2BGR)
    counts: dict[str, int] = {}
    for (u, v), f in zip(pos[i], flags[i]):
        state = names.get(int(f), "missing")
        counts[state] = counts.get(state, 0) + 1
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(img, (int(round(u)), int(round(v))), 5, STATE_BGR.get(state, (0, 0, 0)),
                       2, cv2.LINE_AA)
    ok = np.isfinite(pos[i]).all(axis=1)
    c = np.median(pos[i][ok], axis=0) if ok.any() else np.array(img.shape[1::-1]) / 2
    h, w = img.shape[:2]
    ch, cw = int(h * 0.8), int(h * 0.7)
    y0 = int(np.clip(c[1] - ch / 2, 0, h - ch))
    x0 = int(np.clip(c[0] - cw / 2, 0, w - cw))
    tile = img[y0:y0 + ch, x0:x0 + cw].copy()
    y = 18
    cv2.rectangle(tile, (2, 4), (112, 8 + 16 * len(STATE_BGR)), (255, 255, 255), -1)
    for state, bgr in STATE_BGR.items():
        cv2.putText(tile, f"{state} {counts.get(state, 0)}", (6, y), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, bgr, 1, cv2.LINE_AA)
        y += 16
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), tile)
    return out, start + i, counts


def modes_picture(space, template, out: Path, px: int) -> Path:
    """The 16 ICA modes (+3 SD on the generic head, heat map of the displacement), as
    bench_viseme_space's ``mode_pictures``."""
    from app.render.viseme_render import render_faces_png

    skins, heats, titles = [], [], []
    for k in range(space.n_components):
        d = space.mean + 3.0 * space.components[k]
        skins.append(template.vertices + d)
        heats.append(np.linalg.norm(3.0 * space.components[k], axis=1))
        name = space.names[k]
        titles.append(f"{k + 1}. {name if len(name) <= 22 else name[:21] + '.'}")
    return render_faces_png(template, skins, out, titles=titles, heats=heats, cols=4,
                            panel=(px, px), view="three_quarter", height_mm=150.0)


def filmstrip(character, skins: np.ndarray, times: np.ndarray, visemes, out: Path, px: int,
              n: int = 6) -> Path:
    """``n`` frames of the performance, spread over its speech (not its silences)."""
    from app.render.viseme_render import render_faces_png

    starts = np.array([v.start for v in visemes])
    speech = [k for k, t in enumerate(times)
              if visemes[int(np.clip(np.searchsorted(starts, t, "right") - 1, 0,
                                     len(visemes) - 1))].viseme != "neutral"]
    frames = [speech[int(x)] for x in np.linspace(0, len(speech) - 1, n + 2)[1:-1]]
    titles = []
    for i in frames:
        k = int(np.clip(np.searchsorted(starts, times[i], "right") - 1, 0, len(visemes) - 1))
        titles.append(f"{times[i]:.2f} s {visemes[k].phoneme.lower()}")
    t = character.template
    return render_faces_png(t, [skins[i].astype(np.float64) for i in frames], out,
                            titles=titles, neutral=t.vertices, cols=n,
                            panel=(px, int(px * 1.1)), height_mm=140.0)


# -------------------------------------------------------------------------------- SVG charts
def viseme_ellipses_svg(vis, personal: dict, space, highlight: str = "new face") -> str:
    """Viseme points of every reference person and the new face's personalised ones, in the two
    Viseme Space coordinates that separate the visemes most."""
    names = [v for v in vis.viseme_names() if v in personal]
    means = np.array([personal[v].mean for v in names])
    j = np.argsort(-means.std(axis=0))[:2]
    shown = [v for v in ("neutral", "bilabial_widened", "vowel_open", "vowel_close_rounded",
                         "labiodental_widened", "vowel_close_front", "lingual_widened")
             if v in personal] or names[:6]
    pts: dict = {}
    for v in shown:
        who = {p: (vis.persons[p][v].mean[j], vis.persons[p][v].cov[np.ix_(j, j)])
               for p in vis.person_ids if v in vis.persons[p]}
        who[highlight] = (personal[v].mean[j], personal[v].cov[np.ix_(j, j)])
        pts[v] = who
    return svgplot.ellipse_chart(
        pts, highlight, title="visemes in Viseme Space: the new face (ellipse: 1 SD) and the "
        "reference persons (dots)", xlabel=f"component {j[0] + 1}: {space.names[j[0]]}",
        ylabel=f"component {j[1] + 1}: {space.names[j[1]]}")


def component_curve_svg(curves: dict, space, visemes, sentence: str) -> str:
    """The Viseme Space coordinate that moves most, ground truth against the methods."""
    truth = curves["truth"]
    j = int(np.argmax(truth.std(axis=0)))
    series = {"ground truth (the new face's true skin, encoded)": truth[:, j]}
    for name, c in curves["methods"].items():
        series[name] = c[:, j]
    marks = [(0.5 * (p.start + p.end), p.label.lower()) for p in visemes if p.label != "SIL"]
    return svgplot.line_chart(curves["times"], series, title=f"component {j + 1} "
                              f"({space.names[j]}) over {sentence}", xlabel="time (s)",
                              ylabel="coordinate (SD)", marks=marks)


def realism_svg(table: dict) -> str:
    names = list(table)
    return svgplot.bar_chart(["lip vertex error", "face vertex error"],
                             {n: [table[n]["lip_mm"], table[n]["face_mm"]] for n in names},
                             title="the new face against its ground truth (mm, lower is better)",
                             ylabel="mm", h=300)


def variance_svg(explained: list[float]) -> str:
    c = np.cumsum(explained) * 100
    return svgplot.line_chart(np.arange(1, len(c) + 1), {"cumulative variance explained (%)": c},
                              title="Viseme Space: variance explained by the components",
                              xlabel="components", ylabel="%", w=420, h=220)
