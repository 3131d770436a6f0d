"""README pictures of Face Space: one face at young / old and female / male, and the tab.

Usage (under a virtual X server for the tab)::

    xvfb-run -a -s "-screen 0 1280x1024x24" python scripts/make_face_space_figures.py

writes ``docs/img/face_space_attributes.png`` (the average face of the built-in population moved
along age and gender: shape and texture attributes together, each leaving the other unchanged)
and ``docs/img/face_space_tab.png`` (the main window with the Face Space tab).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

AGES_SD = (-1.5, 0.0, 1.5)
GENDERS = (0.0, 1.0)


def design(space, start: str, gender: float, age_sd: float):
    cs, ct = (space.person_coefficients(start) if start != "average"
              else (np.zeros(space.n_shape), np.zeros(space.n_texture)))
    age = space.shape.attributes["age"].from_sd(age_sd)
    cs = space.with_attribute(space.with_attribute(cs, "gender", gender), "age", age)
    ct = space.with_attribute(space.with_attribute(ct, "gender", gender, texture=True), "age",
                              age, texture=True)
    return cs, ct, age


def attribute_grid(space, out: Path, start: str = "average") -> Path:
    from PIL import Image, ImageDraw

    from app.render.head import render_template_png

    tiles = []
    with tempfile.TemporaryDirectory() as d:
        for gender in GENDERS:
            row = []
            for age_sd in AGES_SD:
                cs, ct, age = design(space, start, gender, age_sd)
                ch = space.character("figure", cs, ct)
                p = render_template_png(ch.template, Path(d) / "t.png", views=("three_quarter",),
                                        size=(420, 460))[0]
                img = Image.open(p).convert("RGB")
                dr = ImageDraw.Draw(img)
                dr.text((12, 10), f"{'female' if gender < 0.5 else 'male'}, age {age:.0f} "
                        f"({age_sd:+.1f} SD)", fill=(20, 20, 20))
                row.append(img)
            tiles.append(row)
    w, h = tiles[0][0].size
    grid = Image.new("RGB", (w * len(AGES_SD), h * len(GENDERS)), (255, 255, 255))
    for r, row in enumerate(tiles):
        for c, img in enumerate(row):
            grid.paste(img, (c * w, r * h))
    out.parent.mkdir(parents=True, exist_ok=True)
    grid.save(out, optimize=True)
    return out


def tab_picture(out: Path) -> Path:
    from PySide6.QtCore import QSettings, QTimer
    from PySide6.QtWidgets import QApplication, QMessageBox

    from app.views.main_window import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    ini = Path(tempfile.mkdtemp()) / "s.ini"
    win = MainWindow(settings=QSettings(str(ini), QSettings.IniFormat))
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.show()
    tab = win.tab_pages["Face Space"]
    win.tabs.setCurrentWidget(tab)

    def _designed() -> None:
        sp = tab.space
        cs, ct, _ = design(sp, "average", 1.0, 1.5)
        tab._push_design(cs, ct, "figure")
        tab.heatmap_check.setChecked(False)
        win.viewer.set_view("three_quarter")
        QTimer.singleShot(800, _shoot)

    def _shoot() -> None:
        app.processEvents()
        out.parent.mkdir(parents=True, exist_ok=True)
        win.grab().save(str(out))
        win.close()
        app.quit()

    tab.space_changed.connect(lambda: QTimer.singleShot(300, _designed))
    QTimer.singleShot(500, lambda: tab.build("builtin"))
    app.exec()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="README pictures of Face Space")
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--no-tab", action="store_true", help="only the attribute grid")
    args = ap.parse_args(argv)
    from app.io import face_space_io as fio

    space = fio.face_space_from_library(fio.open_population_library())
    print(attribute_grid(space, args.out / "face_space_attributes.png"))
    if not args.no_tab:
        print(tab_picture(args.out / "face_space_tab.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
