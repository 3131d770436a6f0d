"""Render the built-in head's pictures for the README and docs/template.md.

    xvfb-run -a -s "-screen 0 1280x1024x24" python scripts/make_template_figures.py [--out docs/img]

Writes template_front/_three_quarter/_side/_below/_below_front.png (at rest), template_jaw_open.png (front,
jaw opened 18 degrees), template_jaw_open_30.png (three-quarter, 30 degrees) and
template_fps.png (front, feature points and labels).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.io.template_io import load_builtin_template  # noqa: E402
from app.render.head import render_template_png  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    args = ap.parse_args(argv)
    t = load_builtin_template()
    out = args.out
    written = render_template_png(t, out / "template.png",
                                  views=("front", "three_quarter", "side", "below", "below_front"),
                                  size=(800, 800))
    written += render_template_png(t, out / "template_jaw_open.png", views=("front",),
                                   jaw_angle=math.radians(18.0), size=(800, 800))
    written += render_template_png(t, out / "template_jaw_open_30.png", views=("three_quarter",),
                                   jaw_angle=math.radians(30.0), size=(800, 800))
    written += render_template_png(t, out / "template_fps.png", views=("front",), size=(1000, 1000),
                                   feature_points=True, labels=True)
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
