"""The project's template reference: stored relative to the project, checked by `project info`."""

from __future__ import annotations

import shutil
from pathlib import Path

from app.cli import main
from app.io.project.document import Project
from app.io.project.template_ref import resolve_template, stored_template, template_problem


def test_relative_paths_resolve_against_the_project(tmp_path):
    project = tmp_path / "work" / "demo.vsproj"
    head = tmp_path / "assets" / "head.npz"
    assert stored_template(str(head), None, project) == "../../assets/head.npz"
    assert resolve_template("../../assets/head.npz", project) == str(head)
    # moving to another folder keeps pointing at the same file
    other = tmp_path / "deep" / "er" / "demo.vsproj"
    assert resolve_template(stored_template("../../assets/head.npz", project, other),
                            other) == str(head)
    assert stored_template("builtin", project, other) == "builtin"
    assert resolve_template(str(head), project) == str(head)  # absolute stays absolute


def test_project_info_reports_a_missing_template(tmp_path, capsys):
    head = tmp_path / "assets" / "head.npz"
    head.parent.mkdir()
    head.write_bytes(b"placeholder: only its existence is checked here")
    p = Project.new("demo")
    folder = tmp_path / "work" / "demo.vsproj"
    p.set_value("template", stored_template(str(head), None, folder))
    p.save(folder)
    assert template_problem(Project.load(folder)) is None
    assert main(["project", "info", str(folder)]) == 0
    assert "valid: yes" in capsys.readouterr().out
    shutil.move(str(head), str(tmp_path / "gone.npz"))
    assert main(["project", "info", str(folder)]) == 1
    out = capsys.readouterr().out
    assert "valid: yes" not in out
    line = [s for s in out.splitlines() if s.startswith("valid:")][0]
    assert "does not exist" in line and str(Path("assets") / "head.npz") in line
