"""Regenerate the built-in generic head template: ``resources/template/generic_head.npz``.

Deterministic: running it twice gives byte-identical files (a test checks this).

    python scripts/build_template.py [--out PATH] [--texture-size 512]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.io.template_io import builtin_template_path, save_template  # noqa: E402
from app.model.head.generate import build_generic_head  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=builtin_template_path())
    ap.add_argument("--texture-size", type=int, default=512)
    args = ap.parse_args(argv)
    t = build_generic_head(texture_size=args.texture_size)
    save_template(t, args.out)
    print(f"{args.out}: {t.n_vertices} skin vertices, {len(t.faces)} faces, "
          f"{len(t.feature_points)} feature points, {len(t.parts)} parts, "
          f"{args.out.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
