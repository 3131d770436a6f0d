"""face-space build | design | project on the small library."""

import pytest

from app.cli import main
from app.io.project.characters import list_characters, load_character
from app.io.project.document import Project


@pytest.fixture(scope="module")
def space_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("fs") / "space.npz"
    assert main(["face-space", "build", "--small", "--texture-size", "32", "--out", str(out)]) == 0
    return out


def test_build_prints_the_variance(space_file, capsys):
    assert space_file.exists()
    main(["face-space", "build", "--small", "--texture-size", "0"])
    out = capsys.readouterr().out
    assert "3 components" in out and "keep 98 %" in out and "age" in out


def test_design_save_and_project(space_file, tmp_path, capsys, template):
    proj = tmp_path / "p.vsproj"
    Project.new("p").save(proj)
    rc = main(["face-space", "design", "--space", str(space_file), "--gender", "female",
               "--age", "60", "--out", str(tmp_path / "f.obj"), "--save-as", "Ada",
               "--project", str(proj)])
    assert rc == 0
    assert (tmp_path / "f.obj").exists() and (tmp_path / "f_texture.png").exists()
    ch = load_character(Project.load(proj), "Ada", template)
    assert sum(ch.weights.values()) == pytest.approx(1.0)
    assert ch.meta["age"] == pytest.approx(60.0) and ch.meta["gender"] == pytest.approx(0.0)
    capsys.readouterr()
    assert main(["face-space", "project", "Ada", "--project", str(proj), "--small"]) == 0
    out = capsys.readouterr().out
    assert "residual per vertex" in out and "ref03" in out
    assert list_characters(Project.load(proj)) == ["Ada"]


def test_bad_input_exits_2(space_file, capsys):
    assert main(["face-space", "design", "--space", str(space_file), "--age", "old",
                 "--out", "x.obj"]) == 2
    assert "--age" in capsys.readouterr().err
    assert main(["face-space", "build", "--small", "--components", "9"]) == 2
    assert "9 components requested" in capsys.readouterr().err
    assert main(["face-space", "design", "--space", str(space_file), "--component", "7=1",
                 "--out", "x.obj"]) == 2
    assert "outside 1..3" in capsys.readouterr().err


def test_design_notes_an_age_outside_the_data(space_file, tmp_path, capsys):
    """Issue 25 item 15: the sliders span the population's labels; the command line still takes
    any age but says when it is extrapolated."""
    from app.io.face_space_io import load_face_space

    lo, hi = load_face_space(space_file).label_range("age")
    assert main(["face-space", "design", "--space", str(space_file), "--age", f"{hi + 20:g}",
                 "--out", str(tmp_path / "old.obj")]) == 0
    out = capsys.readouterr().out
    assert "outside the faces" in out and f"{lo:g} to {hi:g} years" in out
    assert main(["face-space", "design", "--space", str(space_file), "--age", f"{lo:g}",
                 "--out", str(tmp_path / "young.obj")]) == 0
    assert "outside" not in capsys.readouterr().out
