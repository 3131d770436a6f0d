"""Save a screenshot of the main window with the built-in head (for the README).

Usage: xvfb-run -a -s "-screen 0 1280x1024x24" python scripts/screenshot_gui.py docs/img/main_window.png
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from PySide6.QtCore import QSettings, QTimer
from PySide6.QtWidgets import QApplication, QMessageBox

from app.views.main_window import MainWindow


def _shoot_window(app: QApplication, out: str, settings_dir: str) -> None:
    # settings (recent files, the window split) in a throw-away folder, never beside the picture
    settings = QSettings(str(Path(settings_dir) / "settings.ini"), QSettings.IniFormat)
    win = MainWindow(settings=settings)
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.show()

    def _shoot() -> None:
        win.viewer.act_fp.setChecked(True)
        win.viewer.act_labels.setChecked(True)
        win.viewer.jaw_slider.setValue(80)
        win.viewer.set_view("three_quarter")
        app.processEvents()
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        win.grab().save(out)
        print(out)
        win.close()
        app.quit()

    QTimer.singleShot(1500, _shoot)
    app.exec()
    win.settings = None  # the window may outlive this call; its settings must not


def main(out: str) -> int:
    app = QApplication(sys.argv[:1])
    with tempfile.TemporaryDirectory(prefix="viseme-shot-") as settings_dir:
        _shoot_window(app, out, settings_dir)  # its settings object is gone before the cleanup
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "main_window.png"))
