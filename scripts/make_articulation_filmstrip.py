"""Filmstrip of the default face speaking, one frame per phone (issue 20: "top shelf" before and
after).

Render one row (the code of the checkout it runs in):
  python scripts/make_articulation_filmstrip.py render --phones TRACK.json --words top shelf
      --out row.png [--label "after"]
Stack rows into one picture:
  python scripts/make_articulation_filmstrip.py stack row_before.png row_after.png
      --out docs/img/articulation_filmstrip.png

``TRACK.json`` is a phoneme track (``PhonemeTrack.to_json``), so that every row speaks with the
same timing; without it the text is spoken with espeak-ng. Off-screen VTK rendering (pyvista),
the renderer the exporters use.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

TEXT = "Please put the blue book back on the top shelf."


def render(args) -> Path:
    import pyvista as pv
    from PIL import Image, ImageDraw

    from app.io.speech_model import default_character, default_library, default_speech_model
    from app.model.animation.animate import animate_performance
    from app.model.animation.performance import PerformanceDoc
    from app.model.animation.trajectory import animation_defaults
    from app.model.speech.phonemes import PhonemeTrack
    from app.model.speech.transcription import transcribe
    from app.render.head import HeadActor

    if args.phones:
        track = PhonemeTrack.from_json(json.loads(Path(args.phones).read_text()))
    else:
        from app.io.speech_input import text_track

        track, _ = text_track(args.text, Path(args.out).with_suffix(".wav"))
    lib = default_library()
    ch = default_character(lib)
    space, vis = default_speech_model(lib)
    trn = transcribe(track, min_pause=animation_defaults()["min_pause"])
    doc = PerformanceDoc(name="strip", source={"kind": "text", "text": args.text},
                         transcription=trn)
    clip = animate_performance(doc, ch.template, space, vis.personalise(ch.weights))
    words = [w for w in track.words if w.text.lower().strip(".,!?") in
             [x.lower() for x in args.words]]
    lo, hi = (words[0].start, words[-1].end) if words else (track.start, track.end)
    phones = [p for p in track.phones if p.label != "SIL" and lo - 1e-6 <= p.start < hi]
    size = (args.width, args.height)
    pl = pv.Plotter(off_screen=True, window_size=list(size))
    tiles = []
    try:
        pl.set_background((1.0, 1.0, 1.0))
        actor = HeadActor(pl, ch.template, show_texture=True)
        pl.enable_lightkit()
        fp = ch.template.feature_points
        mouth = 0.5 * (ch.template.vertices[fp["2.2"]] + ch.template.vertices[fp["2.3"]])
        focus = mouth + np.array([0.0, -12.0, 0.0])         # mouth and chin in the picture
        pl.camera_position = [tuple(focus + np.array([0.0, 10.0, args.distance])),
                              tuple(focus), (0.0, 1.0, 0.0)]
        pl.camera.view_angle = 30.0
        for p in phones:
            i = int(np.argmin(np.abs(clip.times - 0.5 * (p.start + p.end))))
            actor.update(vertices=clip.skin(i), jaw_angle=float(clip.jaw_angle[i]))
            pl.render()
            img = Image.fromarray(pl.screenshot(return_img=True))
            ImageDraw.Draw(img).text((6, 4), f"{clip.times[i]:.2f} s  {p.label}", fill=(0, 0, 0))
            tiles.append(img)
    finally:
        pl.close()
    w, h = size
    row = Image.new("RGB", (w * len(tiles), h), (255, 255, 255))
    for c, tile in enumerate(tiles):
        row.paste(tile, (c * w, 0))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    row.save(out)
    return out


def stack(args) -> Path:
    from PIL import Image, ImageDraw

    rows = [Image.open(p).convert("RGB") for p in args.rows]
    labels = args.labels or [Path(p).stem for p in args.rows]
    pad = 120
    w = max(r.width for r in rows) + pad
    sheet = Image.new("RGB", (w, sum(r.height for r in rows)), (255, 255, 255))
    d = ImageDraw.Draw(sheet)
    y = 0
    for r, lab in zip(rows, labels):
        d.text((8, y + r.height // 2 - 10), lab.replace("\\n", "\n"), fill=(0, 0, 0))
        sheet.paste(r, (pad, y))
        y += r.height
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render")
    r.add_argument("--text", default=TEXT)
    r.add_argument("--phones", type=Path, help="phoneme track JSON (same timing for every row)")
    r.add_argument("--words", nargs="*", default=["top", "shelf"])
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--width", type=int, default=220)
    r.add_argument("--height", type=int, default=240)
    r.add_argument("--distance", type=float, default=230.0, help="camera to mouth, mm")
    s = sub.add_parser("stack")
    s.add_argument("rows", nargs="+", type=Path)
    s.add_argument("--labels", nargs="*")
    s.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    print(render(args) if args.cmd == "render" else stack(args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
