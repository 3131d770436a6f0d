"""``viseme-studio demo --quick`` end to end: the report, the project, the rerun."""

from __future__ import annotations

import json
import re

import pytest

from tests.demo.quick_run import quick_demo

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return quick_demo(tmp_path_factory)


def test_every_stage_ran_and_the_outputs_are_there(demo):
    out, summary, _ = demo
    names = [s["name"] for s in summary["stages"]]
    assert names == ["scan", "remesh", "face_space", "takes", "viseme_space", "personalise",
                     "speech", "animate", "evaluate", "pictures", "project", "report"]
    assert all(s["state"] == "ran" for s in summary["stages"]), summary["stages"]
    assert summary["failed"] is None
    for name in ("report.html", "report.md", "demo.mp4", "demo.glb", "run.json"):
        assert (out / name).stat().st_size > 1000, name
    assert (out / "demo.vsproj" / "project.json").exists()
    assert not list(out.rglob(".*.part*")), "a temporary file was left behind"


def test_report_is_self_contained_with_every_picture(demo):
    out, summary, _ = demo
    html = (out / "report.html").read_text(encoding="utf-8")
    # nothing loaded from elsewhere: every src is inline data
    srcs = re.findall(r"""src=['"]([^'"]{0,40})""", html)
    assert srcs and all(s.startswith("data:") for s in srcs), srcs[:5]
    assert not re.search(r"(href|src)=['\"]https?:", html)
    pngs = html.count("data:image/png;base64,")
    assert pngs == 8, pngs   # filmstrip (at a glance), scan, fit x2, tracked frame, modes, 2 filmstrips
    assert html.count("<svg") == 4  # variance, ellipses, realism bars, component curve
    assert html.count("data:video/mp4;base64,") == 1
    for heading in ("Remesh", "Face Space", "Capture", "Viseme Space", "Personalised",
                    "Speech", "Animation", "Realism"):
        assert heading in html
    # the figures in the report are the stage figures of run.json's stage folders
    ev = json.loads(next((out / "stages").glob("evaluate-*/done.json")).read_text())
    lip = ev["figures"]["methods"][ev["figures"]["default"]]["lip_mm"]
    assert f"{lip:.2f} mm" in html
    md = (out / "report.md").read_text(encoding="utf-8")
    assert f"{lip:.2f} mm" in md
    for link in re.findall(r"\]\((report-files/[^)]+)\)", md):
        assert (out / link).exists(), link


def test_figures_are_measurements_not_placeholders(demo):
    out, _, _ = demo
    fig = {p.parent.name.split("-")[0]: json.loads(p.read_text())["figures"]
           for p in (out / "stages").glob("*/done.json")}
    rem = fig["remesh"]["errors"]
    assert 0.1 < rem["mean_mm"] < 15
    vs = fig["viseme_space"]["tracked"]
    assert 0.5 < vs["variance_explained"] <= 1.0
    assert len(vs["modes"]) == 16
    ev = fig["evaluate"]["methods"]
    assert len({round(v["lip_mm"], 6) for v in ev.values()}) == len(ev)   # methods differ
    assert all(0.05 < v["lip_mm"] < 30 for v in ev.values())
    takes = [v for k, v in fig.items() if k.startswith("take_")]
    assert takes and all(t["assigned"] >= 100 for t in takes)


def test_rerun_reuses_every_stage(demo, capsys):
    out, _, _ = demo
    from app.demo.run import run_demo

    s = run_demo(out, quick=True, log=lambda m: None)
    cached = [x for x in s["stages"] if x["name"] not in ("project", "report")]
    assert all(x["state"] == "reused" for x in cached), cached
    assert s["total_s"] < 60
