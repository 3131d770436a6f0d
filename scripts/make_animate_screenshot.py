"""The README picture of the Animate tab: the default face speaking a sentence, one viseme
edited, a smile keyed in (the cached default speech model; run under Xvfb).

    xvfb-run -a -s "-screen 0 1280x1024x24" python scripts/make_animate_screenshot.py \
        docs/img/animate_tab.png
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _wait(app, cond, timeout: float = 900.0) -> None:
    t0 = time.perf_counter()
    while not cond():
        app.processEvents()
        time.sleep(0.005)
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError("timed out")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else ROOT / "docs" / "img" / "animate_tab.png")
    from PySide6.QtWidgets import QApplication, QMessageBox

    app = QApplication.instance() or QApplication([])
    from app.model.animation import edits as te
    from app.views.main_window import MainWindow

    win = MainWindow()
    win.resize(1280, 800)              # the default window size
    win.show()
    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    tab.text_edit.setText("Maybe we should paint the boat blue.")
    job = tab.generate_from_text()
    _wait(app, lambda: tab.doc is not None and not (job and job.running))
    inst = tab.doc.instances()
    i = next(k for k, v in enumerate(inst) if v.phoneme == "OW")
    tab.commit(te.move(tab.doc, i, 0.03), "Retime")
    tab.commit(te.set_component(tab.doc, i, 1, 1.2, tab.rig.dim), "Offset")
    tab.commit(te.add_emotion(tab.doc, "joy", 0.3, tab.doc.end - 0.2, 0.7), "Add joy")
    tab.timeline.selected = [i]
    tab.timeline.highlight = 1
    tab._update_inspector()
    tab.playback.set_time(tab.doc.instances()[i].time)
    tab.timeline.fit()
    for _ in range(20):
        app.processEvents()
        time.sleep(0.02)
    out.parent.mkdir(parents=True, exist_ok=True)
    win.grab().save(str(out))
    print(f"wrote {out}")
    win.ask_save_changes = lambda: QMessageBox.Discard
    win.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
