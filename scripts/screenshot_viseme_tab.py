"""Save a screenshot of the Viseme Space tab on a project built by ``viseme-space build``.

Usage (for the README)::

    viseme-studio viseme-space build --project vs.vsproj
    xvfb-run -a -s "-screen 0 1400x1100x24" python scripts/screenshot_viseme_tab.py vs.vsproj \\
        docs/img/viseme_space_tab.png

It opens the project, picks the character face12, shows its personalised viseme
vowel_close_rounded, puts the first lip-rounding component against the first component in the
scatter, and saves the window.
"""

from __future__ import annotations

import sys
from pathlib import Path

from PySide6.QtCore import QSettings, QTimer
from PySide6.QtWidgets import QApplication, QMessageBox

from app.views.main_window import MainWindow


def main(project: str, out: str) -> int:
    app = QApplication(sys.argv[:1])
    settings = QSettings(str(Path(out).with_suffix(".ini")), QSettings.IniFormat)
    win = MainWindow(settings=settings)
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.resize(1400, 1000)
    win.show()
    win.open_project(Path(project), check_recovery=False)
    tab = win.tab_pages["Viseme Space"]
    win.tabs.setCurrentWidget(tab)

    def _shoot() -> None:
        tab.character.setCurrentText("face12")
        names = tab.space.names
        rounding = next((k for k, n in enumerate(names) if "round" in n), 1)
        tab.axis_x.setCurrentIndex(0)
        tab.axis_y.setCurrentIndex(rounding)
        tab.viseme.setCurrentText("vowel_close_rounded")
        tab.personal_button.setChecked(True)
        tab.show_viseme()
        win.viewer.set_view("three_quarter")
        app.processEvents()
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        win.grab().save(out)
        print(out)
        win.close()
        app.quit()

    QTimer.singleShot(2500, _shoot)
    app.exec()
    Path(out).with_suffix(".ini").unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "viseme_space_tab.png"))
