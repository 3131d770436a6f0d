"""The demo's project opens in the main window with every tab populated (issue 23)."""

from __future__ import annotations

import pytest

from tests.demo.quick_run import quick_demo

pytestmark = [pytest.mark.gui, pytest.mark.slow]


def test_demo_project_opens_with_every_tab_populated(make_window, qtbot, tmp_path_factory,
                                                     screenshot_dir):
    out, _, _ = quick_demo(tmp_path_factory)
    win = make_window(size=(1400, 900))
    assert win.open_project(out / "demo.vsproj"), win.errors
    assert not win.errors
    tabs = {win.tabs.tabText(i): win.tabs.widget(i) for i in range(win.tabs.count())}
    titles = " ".join(tabs)
    for t in ("Remesh", "Track", "Face Space", "Viseme Space", "Animate"):
        assert t in titles, titles

    def tab(name):
        """The tab, shown (as a click on it would)."""
        w = next(w for k, w in tabs.items() if name in k)
        win.tabs.setCurrentWidget(w)
        qtbot.wait(50)
        return w

    # Face Space: the new face is a character of the project
    fs = tab("Face Space")
    items = [fs.start_combo.itemText(i) for i in range(fs.start_combo.count())]
    assert "character: new face" in items, items
    # Viseme Space: built (from the tracked takes), with visemes of the reference persons
    vs = tab("Viseme Space")
    qtbot.waitUntil(lambda: vs.space is not None, timeout=20000)
    assert vs.space.n_components == 16 and len(vs.visemes.person_ids) == 2
    # Animate: the performance on the timeline
    an = tab("Animate")
    qtbot.waitUntil(lambda: an.doc is not None, timeout=30000)
    assert an.name == "demo" and len(an.doc.instances()) > 10
    # Remesh and Track: the project stores the scan and the take with its tracks
    p = win.project
    assert p.get_value("remesh/scan")["relative"] == "../demo-files/new-face.scan.npz"
    assert p.get_array("track/positions", None).shape[2] == 2
    rem, trk = tab("Remesh"), tab("Track")
    qtbot.waitUntil(lambda: getattr(rem, "result", None) is not None, timeout=60000)
    qtbot.waitUntil(lambda: getattr(trk, "tracks", None) is not None, timeout=30000)
    tab("Animate")
    win.grab().save(str(screenshot_dir / "demo_project.png"))
