"""viseme-studio remesh: scan in, character or template file out, figures printed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main


@pytest.fixture(scope="module")
def scan_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("scan") / "ref00.scan.npz"
    assert main(["library", "export-scan", "--small", "--out", str(out)]) == 0
    return out


def test_remesh_to_template_file_and_project(scan_file, tmp_path, capsys):
    npz = tmp_path / "fit.npz"
    report = tmp_path / "fit.json"
    assert main(["remesh", str(scan_file), "--out", str(npz), "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "nose tip" in out and "confidence" in out and "fit:" in out
    from app.io.template_io import load_builtin_template, load_template

    t = load_template(npz)
    assert t.n_vertices == load_builtin_template().n_vertices and np.isfinite(t.vertices).all()
    doc = json.loads(report.read_text())
    assert 0 < doc["landmarks"]["9.3"]["confidence"] <= 1
    # a character in a project, with one landmark fixed from a file
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"9.3": doc["landmarks"]["9.3"]["position"]}))
    proj = tmp_path / "p.vsproj"
    assert main(["remesh", str(scan_file), "--out", str(proj), "--name", "anna",
                 "--landmarks", str(lm)]) == 0
    assert "9.3" in capsys.readouterr().out
    from app.io.project.characters import list_characters, load_character
    from app.io.project.document import Project

    p = Project.load(proj)
    assert list_characters(p) == ["anna"]
    c = load_character(p, "anna")
    assert c.template.texture is not None and c.weights is None


def test_remesh_bad_input(scan_file, tmp_path, capsys):
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"99.1": [0, 0, 0]}))
    assert main(["remesh", str(scan_file), "--out", str(tmp_path / "x.npz"),
                 "--landmarks", str(lm)]) == 2
    assert "unknown feature point" in capsys.readouterr().err
    lm.write_text(json.dumps({"9.3": [0, 0, 400]}))
    assert main(["remesh", str(scan_file), "--out", str(tmp_path / "x.npz"),
                 "--landmarks", str(lm)]) == 2
    assert "off the scan" in capsys.readouterr().err
    assert main(["remesh", str(tmp_path / "none.obj"), "--out", str(tmp_path / "x.npz")]) == 2
    assert "no such file" in capsys.readouterr().err
