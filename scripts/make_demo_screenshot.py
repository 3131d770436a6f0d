"""Screenshot of the demo report in headless Chromium (Debian package ``chromium``) for the
README: ``docs/img/demo_report.png`` (the top of the page) and ``docs/img/demo_report_full.png``
(the whole page).

Usage: ``python scripts/make_demo_screenshot.py --demo DIR [--quick]`` runs ``viseme-studio
demo --out DIR`` first when DIR has no report (a finished run is reused), then opens
``DIR/report.html`` from the file system with the network off. Fails when Chromium is missing or
writes no picture.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--no-first-run", "--hide-scrollbars",
         "--disable-features=Translate,MediaRouter", "--mute-audio"]


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise SystemExit("chromium not found: apt-get install chromium (scripts/setup.sh does)")


def screenshot(html: Path, png: Path, size: tuple[int, int]) -> Path:
    png.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        cmd = [chromium(), *FLAGS, f"--user-data-dir={profile}",
               f"--window-size={size[0]},{size[1]}", f"--screenshot={png}",
               html.resolve().as_uri()]
        subprocess.run(cmd, check=True, capture_output=True, timeout=180)
    if not png.exists() or png.stat().st_size < 10_000:
        raise SystemExit(f"chromium wrote no screenshot to {png}")
    return png


def trim(png: Path) -> None:
    """Cut the blank page below the report's end."""
    import numpy as np
    from PIL import Image

    im = np.asarray(Image.open(png).convert("L"))
    rows = np.flatnonzero((im < 250).any(axis=1))
    if rows.size:
        Image.open(png).crop((0, 0, im.shape[1], min(im.shape[0], rows[-1] + 24))).save(png)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demo", type=Path, required=True, help="demo output folder")
    ap.add_argument("--quick", action="store_true", help="run the quick demo when needed")
    ap.add_argument("--img", type=Path, default=REPO / "docs" / "img")
    args = ap.parse_args(argv)
    html = args.demo / "report.html"
    if not html.exists():
        from app.cli.main import main as cli

        rc = cli(["demo", "--out", str(args.demo)] + (["--quick"] if args.quick else []))
        if rc:
            return rc
    top = screenshot(html, args.img / "demo_report.png", (1100, 2300))
    full = screenshot(html, args.img / "demo_report_full.png", (1100, 16000))
    trim(full)
    print(f"{top}\n{full}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
