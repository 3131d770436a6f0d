"""The demo's stage cache: keyed by the inputs, atomic, a failing stage named."""

from __future__ import annotations

import pytest

from app.demo.cache import StageCache, StageFailed, input_key


def _write(value):
    def make(tmp):
        (tmp / "out.txt").write_text(value)
        return {"value": value}
    return make


def test_a_stage_runs_once_and_is_reused(tmp_path):
    c = StageCache(tmp_path)
    a = c.run("s", "input a", {"x": 1}, _write("one"))
    b = StageCache(tmp_path).run("s", "input a", {"x": 1}, _write("two"))
    assert not a.reused and b.reused
    assert (b.folder / "out.txt").read_text() == "one"
    assert b.figures == {"value": "one"}


def test_other_inputs_or_code_make_another_folder(tmp_path):
    assert input_key({"x": 1}) != input_key({"x": 2})
    assert input_key({"x": 1}) != input_key({"x": 1}, ("app/demo/cache.py",))
    c = StageCache(tmp_path)
    assert c.run("s", "a", {"x": 1}, _write("1")).folder != c.run("s", "b", {"x": 2},
                                                                   _write("2")).folder


def test_a_failing_stage_names_itself_and_leaves_nothing(tmp_path):
    def broken(tmp):
        (tmp / "half.txt").write_text("half")
        raise ValueError("bad value in the scan")

    c = StageCache(tmp_path)
    with pytest.raises(StageFailed) as e:
        c.run("remesh", "the scan of face10", {"x": 1}, broken)
    assert "remesh" in str(e.value) and "face10" in str(e.value) and "bad value" in str(e.value)
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_leaves_no_half_written_stage_and_the_rerun_resumes(tmp_path):
    def interrupted(tmp):
        (tmp / "out.txt").write_text("half")
        raise KeyboardInterrupt

    c = StageCache(tmp_path)
    c.run("scan", "a", {"k": 0}, _write("done"))
    with pytest.raises(KeyboardInterrupt):
        c.run("remesh", "b", {"k": 1}, interrupted)
    assert sorted(p.name.split("-")[0] for p in tmp_path.iterdir()) == ["scan"]
    c2 = StageCache(tmp_path)
    assert c2.run("scan", "a", {"k": 0}, _write("again")).reused
    assert not c2.run("remesh", "b", {"k": 1}, _write("done")).reused


def test_a_hard_kill_leftover_is_removed(tmp_path):
    (tmp_path / ".remesh-0123.part-999").mkdir()
    (tmp_path / ".remesh-0123.part-999" / "x").write_text("half")
    StageCache(tmp_path)
    assert not list(tmp_path.iterdir())


def test_the_report_says_which_stage_failed(tmp_path, monkeypatch):
    import app.demo.run as run

    def broken(ctx):
        raise ValueError("no usable landmarks")

    monkeypatch.setattr(run, "stage_remesh", lambda ctx: run._named("remesh", "the scan",
                                                                     broken, ctx))
    with pytest.raises(StageFailed, match="remesh.*no usable landmarks"):
        run.run_demo(tmp_path, quick=True, log=lambda m: None)
    html = (tmp_path / "report.html").read_text()
    assert "FAILED" in html and "no usable landmarks" in html
    assert "This stage did not run" in html
    import json

    s = json.loads((tmp_path / "run.json").read_text())
    assert [x["state"] for x in s["stages"]][:2] == ["ran", "failed"]
