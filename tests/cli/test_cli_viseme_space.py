"""``viseme-space build`` / ``show`` on the small library."""

from __future__ import annotations

import pytest

from app.cli import main


@pytest.mark.slow
def test_build_then_show_from_the_project(tmp_path, capsys):
    proj = tmp_path / "v.vsproj"
    assert main(["viseme-space", "build", "--small", "--project", str(proj)]) == 0
    out = capsys.readouterr().out
    assert "variance explained by 16 components" in out
    assert "dot warp vs ground-truth skin" in out and "held-out sentences" in out
    assert "locality" in out and "stored" in out
    png = tmp_path / "v.png"
    assert main(["viseme-space", "show", "vowel_open", "--character", "ref01", "--copy-from",
                 "ref02", "--out", str(png), "--project", str(proj)]) == 0
    assert png.stat().st_size > 10_000
    assert "Face Space weights of ref01: ref01 +1.00" in capsys.readouterr().out


def test_unknown_viseme_and_character_are_one_line_errors(tmp_path, capsys, monkeypatch):
    import app.cli.viseme_space as cvs
    from tests.viseme_small import small_build

    lib, data, space, vis, _ = small_build()
    monkeypatch.setattr(cvs, "_library", lambda args: lib)
    import numpy as np

    from app.io.project.document import Project
    from app.io.project.viseme_space import save_viseme_space

    p = Project.new("v")
    save_viseme_space(p, space, vis, np.stack([d.neutral for d in data]))
    path = p.save(tmp_path / "v.vsproj")
    assert main(["viseme-space", "show", "nonsense", "--character", "ref01", "--out",
                 str(tmp_path / "x.png"), "--project", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown viseme 'nonsense'" in err and len(err.splitlines()) == 1
    assert main(["viseme-space", "show", "vowel_open", "--character", "nobody", "--out",
                 str(tmp_path / "x.png"), "--project", str(path)]) == 2
    assert "no person 'nobody'" in capsys.readouterr().err
    obj = tmp_path / "bad.obj"
    obj.write_text("v 1 2 3\nv 4 5 6\nf 1 2 1\n")
    assert main(["viseme-space", "show", "vowel_open", "--character", str(obj), "--out",
                 str(tmp_path / "x.png"), "--project", str(path)]) == 2
    assert "2 vertices" in capsys.readouterr().err
