"""Make the README pictures of the reference library (part A).

    python scripts/make_library_figures.py [--out docs/img] [--seed 0] [--articulation-only]

writes
* ``library_faces.png``: a grid of faces from the population (front and three-quarter views,
  textured), labelled
  with id, gender and age; the first row(s) are the reference persons;
* ``library_articulation.png``: jaw opening, lip aperture, upper-lip protrusion and mouth
  width over time (100 frames/s line, 25 frames/s dots) for one
  reference person reading one prompt, with the phone labels; bilabials (p b m) shaded red,
  rounded sounds (o u w) blue, open vowels (a) green, so a reader can check that the lips close,
  round and open where they should.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


BILABIAL = {"P", "B", "M"}
ROUNDED = {"UW", "UH", "OW", "W", "AO", "OY"}
OPEN = {"AA", "AE", "AH", "AW", "AY"}


def _render_tile(t, view: str, size):
    import pyvista as pv
    from PIL import Image

    from app.render.head import HeadActor, set_view

    pl = pv.Plotter(off_screen=True, window_size=list(size))
    try:
        pl.set_background((1.0, 1.0, 1.0))
        HeadActor(pl, t, show_texture=True)
        pl.enable_lightkit()
        set_view(pl, t, view, zoom=1.3)
        pl.render()
        return Image.fromarray(pl.screenshot(return_img=True))
    finally:
        pl.close()


def faces_grid(lib, out: Path, n: int = 16, cols: int = 8, size=(300, 340),
               views=("front", "three_quarter")) -> Path:
    """Each face as a column of tiles (one per view); reference persons framed in red."""
    from PIL import Image, ImageDraw

    blocks = []
    for person in lib.persons[:n]:
        t = lib.person_template(person.id)
        tiles = [_render_tile(t, v, size) for v in views]
        block = Image.new("RGB", (size[0], size[1] * len(tiles)), (255, 255, 255))
        for k, tile in enumerate(tiles):
            block.paste(tile, (0, k * size[1]))
        d = ImageDraw.Draw(block)
        d.text((8, 6), f"{person.id} {person.gender_label[0].upper()} {person.age:.0f}y",
               fill=(20, 20, 20))
        if person.is_reference:
            d.rectangle([0, 0, block.width - 1, block.height - 1], outline=(200, 60, 40), width=3)
        blocks.append(block)
    bw, bh = blocks[0].size
    rows = (len(blocks) + cols - 1) // cols
    grid = Image.new("RGB", (cols * bw, rows * bh), (255, 255, 255))
    for i, block in enumerate(blocks):
        grid.paste(block, ((i % cols) * bw, (i // cols) * bh))
    grid = grid.resize((grid.width * 3 // 5, grid.height * 3 // 5), Image.Resampling.LANCZOS)
    out.parent.mkdir(parents=True, exist_ok=True)
    grid.quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                  dither=Image.Dither.FLOYDSTEINBERG).save(out, optimize=True)
    return out


def articulation_plot(lib, out: Path, person_id: str, sentence_id: str) -> Path:
    """Jaw opening, lip aperture, upper-lip protrusion and mouth width: the 100 frames/s motion
    (line) and the 25 frames/s frames a take records (dots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from app.model.studio.actions import mouth_measures
    from app.model.studio.dynamics import track_of
    from app.model.studio.library import simulate_performance

    person = lib.person(person_id)
    sent = lib.sentence(sentence_id)
    runs = {}
    for fps in (100.0, 25.0):
        perf = simulate_performance(lib, person_id, sentence_id, fps=fps)
        tr = track_of(perf, lib)
        m = mouth_measures(perf.skin, lib.template, person.shape)
        runs[fps] = (perf.times, [tr.jaw, tr.inner, tr.upper_protrusion, m["width"]])
    labels = ["jaw opening (mm)", "lip aperture (mm)", "upper-lip\nprotrusion (mm)",
              "mouth width (mm)"]
    fig, axes = plt.subplots(4, 1, figsize=(11, 7.6), sharex=True)
    for k, (ax, label) in enumerate(zip(axes, labels)):
        for lab, s, e in sent.phones:
            c = ("#f4b6b0" if lab in BILABIAL else "#b9d3f2" if lab in ROUNDED
                 else "#c9e8c0" if lab in OPEN else None)
            if c:
                ax.axvspan(s, e, color=c, lw=0)
        ax.plot(runs[100.0][0], runs[100.0][1][k], "-", lw=1.3, color="#222222",
                label="100 frames/s")
        ax.plot(runs[25.0][0], runs[25.0][1][k], "o", ms=3.0, color="#c0392b",
                label="25 frames/s")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    ax = axes[-1]
    lo = ax.get_ylim()[0]
    for lab, s, e in sent.phones:
        if lab != "SIL":
            ax.text(0.5 * (s + e), lo, lab, ha="center", va="top", fontsize=7,
                    transform=ax.transData, clip_on=False)
    ax.set_xlabel("time (s)   [red: p b m  blue: rounded o u w  green: open a]", labelpad=14)
    fig.suptitle(f'{person_id} ({person.gender_label}, {person.age:.0f}) reads {sentence_id}: '
                 f'"{sent.text}"', fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="README pictures of the reference library")
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--person", default="ref00")
    ap.add_argument("--sentence", default="p04")
    ap.add_argument("--articulation-only", action="store_true",
                    help="only the articulation plot (the faces grid takes minutes to render)")
    args = ap.parse_args(argv)
    from app.io.library_io import build_default_library

    lib = build_default_library(seed=args.seed)
    if not args.articulation_only:
        print(faces_grid(lib, args.out / "library_faces.png"))
    print(articulation_plot(lib, args.out / "library_articulation.png", args.person,
                            args.sentence))
    return 0


if __name__ == "__main__":
    sys.exit(main())
