"""README picture of the emotions: the default face with a row of expressions.

    python scripts/make_emotion_figure.py [--out docs/img/emotions.png] [--names a,b,...]

Each tile is the built-in default face (the library's first non-reference face) with one
expression of ``resources/emotions/emotions.json`` at full weight, rendered off screen.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT = ("joy_strong", "sadness_strong", "anger_strong", "fear_strong", "disgust_strong",
           "surprise_strong", "joy_laugh", "joy_slight", "fear_surprise")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/img/emotions.png"))
    ap.add_argument("--names", default=",".join(DEFAULT))
    args = ap.parse_args(argv)
    import numpy as np
    import pyvista as pv
    from PIL import Image, ImageDraw

    from app.io.speech_model import default_character, default_library
    from app.model.animation.animate import jaw_angles
    from app.model.animation.emotions import expression_fields
    from app.render.head import HeadActor, set_view

    names = ["neutral"] + [n.strip() for n in args.names.split(",") if n.strip()]
    t = default_character(default_library()).template
    fields = expression_fields(t, names[1:])
    size = (300, 330)
    cols = 5
    pl = pv.Plotter(off_screen=True, window_size=list(size))
    tiles = []
    try:
        pl.set_background((1.0, 1.0, 1.0))
        actor = HeadActor(pl, t, show_texture=True)
        pl.enable_lightkit()
        set_view(pl, t, "front", zoom=1.9)
        pl.camera.focal_point = tuple(np.asarray(pl.camera.focal_point) + [0.0, -12.0, 0.0])
        pl.camera.position = tuple(np.asarray(pl.camera.position) + [0.0, -12.0, 0.0])
        chin = t.feature_points["2.10"]
        for n in names:
            skin = t.vertices + (fields[n] if n in fields else 0.0)
            jaw = float(jaw_angles(t, skin[chin][None])[0])
            actor.update(vertices=skin, jaw_angle=jaw)
            pl.render()
            img = Image.fromarray(pl.screenshot(return_img=True))
            ImageDraw.Draw(img).text((6, 4), n, fill=(0, 0, 0))
            tiles.append(img)
    finally:
        pl.close()
    rows = -(-len(tiles) // cols)
    sheet = Image.new("RGB", (size[0] * cols, size[1] * rows), (255, 255, 255))
    for k, tile in enumerate(tiles):
        sheet.paste(tile, ((k % cols) * size[0], (k // cols) * size[1]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.out)
    print(args.out, f"({len(tiles)} tiles; mean field {np.mean([np.abs(f).max() for f in fields.values()]):.1f} mm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
