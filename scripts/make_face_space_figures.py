"""README pictures of Face Space: one face at young / old and female / male, and the tab.

Usage (under a virtual X server for the tab)::

    xvfb-run -a -s "-screen 0 1280x1024x24" python scripts/make_face_space_figures.py

drives the Face Space tab on the built-in population and writes
``docs/img/face_space_attributes.png`` (the tab's viewer showing the average face moved along age,
from the youngest face of the population through its mean to the oldest, and gender, shape and
texture attributes together, each leaving the other unchanged) and
``docs/img/face_space_tab.png`` (the main window with the tab, residual heat map on when the
viewer has one).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GENDERS = (0.0, 1.0)


def ages(space) -> tuple[float, float, float]:
    """The youngest, mean and oldest age of the population (the age slider's ends and middle)."""
    lo, hi = space.label_range("age")
    return lo, space.shape.attributes["age"].mean, hi


def design(space, start: str, gender: float, age: float):
    cs, ct = (space.person_coefficients(start) if start != "average"
              else (np.zeros(space.n_shape), np.zeros(space.n_texture)))
    age_sd = space.shape.attributes["age"].to_sd(age)
    cs = space.with_attribute(space.with_attribute(cs, "gender", gender), "age", age)
    ct = space.with_attribute(space.with_attribute(ct, "gender", gender, texture=True), "age",
                              age, texture=True)
    return cs, ct, age_sd


def _grid(tiles: list[list], out: Path) -> Path:
    from PIL import Image

    w, h = tiles[0][0].size
    grid = Image.new("RGB", (w * len(tiles[0]), h * len(tiles)), (255, 255, 255))
    for r, row in enumerate(tiles):
        for c, img in enumerate(row):
            grid.paste(img, (c * w, r * h))
    out.parent.mkdir(parents=True, exist_ok=True)
    grid.save(out, optimize=True)
    return out


def tab_pictures(out_dir: Path) -> list[Path]:
    """Drive the Face Space tab: build the built-in population, set gender and age with the
    tab's own attribute moves, grab the viewer at each (the attribute grid) and the window."""
    from PIL import Image, ImageDraw
    from PySide6.QtCore import QSettings, QTimer
    from PySide6.QtWidgets import QApplication, QMessageBox

    from app.views.main_window import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    ini = Path(tempfile.mkdtemp()) / "s.ini"
    win = MainWindow(settings=QSettings(str(ini), QSettings.IniFormat))
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.resize(1280, 800)
    win.show()
    tab = win.tab_pages["Face Space"]
    win.tabs.setCurrentWidget(tab)
    written: list[Path] = []

    def _shoot_all() -> None:
        sp = tab.space
        tiles = []
        with tempfile.TemporaryDirectory() as d:
            for gender in GENDERS:
                row = []
                for age in ages(sp):
                    cs, ct, age_sd = design(sp, "average", gender, age)
                    tab._push_design(cs, ct, "figure")
                    win.viewer.set_view("three_quarter")
                    app.processEvents()
                    p = Path(d) / "v.png"
                    win.viewer.screenshot(p)
                    img = Image.open(p).convert("RGB")
                    img = img.crop(_square(img.size)).resize((380, 380),
                                                             Image.Resampling.LANCZOS)
                    ImageDraw.Draw(img).text(
                        (10, 8), f"{'female' if gender < 0.5 else 'male'}, age {age:.3g} "
                        f"({age_sd:+.1f} SD)", fill=(240, 240, 240))
                    row.append(img)
                tiles.append(row)
        written.append(_grid(tiles, out_dir / "face_space_attributes.png"))
        cs, ct, _ = design(sp, "average", 1.0, ages(sp)[2])
        tab._push_design(cs, ct, "figure")
        tab.heatmap_check.setChecked(True)
        win.viewer.set_view("three_quarter")
        QTimer.singleShot(600, _shoot_window)

    def _shoot_window() -> None:
        app.processEvents()
        p = out_dir / "face_space_tab.png"
        win.grab().save(str(p))
        written.append(p)
        win.close()
        app.quit()

    tab.space_changed.connect(lambda: QTimer.singleShot(300, _shoot_all))
    QTimer.singleShot(500, lambda: tab.build("builtin"))
    app.exec()
    return written


def _square(size: tuple[int, int]) -> tuple[int, int, int, int]:
    w, h = size
    s = min(w, h)
    return ((w - s) // 2, (h - s) // 2, (w - s) // 2 + s, (h - s) // 2 + s)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="README pictures of Face Space")
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    args = ap.parse_args(argv)
    for p in tab_pictures(args.out):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
