"""Library storage: round trip, determinism of the stored bytes, bad input, CLI, project key."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.library_io import (
    build_default_library,
    library_from_json,
    library_summary,
    library_to_json,
    load_library,
    load_library_from_project,
    save_library,
    save_library_to_project,
)


@pytest.fixture(scope="module")
def small(template):
    return build_default_library(small=True, template=template)


def test_small_library_builds_in_seconds(template):
    t0 = time.perf_counter()
    lib = build_default_library(small=True, template=template)
    elapsed = time.perf_counter() - t0
    assert elapsed < 10.0
    assert len(lib.persons) == 4 and len(lib.references) == 4
    assert len(lib.sentences) == 2 and {s.split for s in lib.sentences} == {"train", "heldout"}
    assert all(s.duration < 3.0 for s in lib.sentences)


def test_same_seed_same_bytes(tmp_path, template, small):
    a = save_library(small, tmp_path / "a")
    b = save_library(build_default_library(small=True, template=template), tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    c = save_library(build_default_library(small=True, seed=1, template=template), tmp_path / "c")
    assert a.read_bytes() != c.read_bytes()


def test_round_trip_rebuilds_the_same_library(tmp_path, template, small):
    save_library(small, tmp_path)
    assert library_to_json(small)["template"]["kind"] == "builtin"
    assert library_to_json(load_library(tmp_path)) == library_to_json(small)   # finds the template
    back = load_library(tmp_path, template=template)
    assert library_to_json(back) == library_to_json(small)
    for p, q in zip(small.persons, back.persons):
        assert p.id == q.id and p.style == q.style
        np.testing.assert_allclose(q.shape, p.shape, atol=1e-9)
        assert q.texture.tobytes() == p.texture.tobytes()
    assert [s.phones for s in back.sentences] == [s.phones for s in small.sentences]
    # stored compactly: parameters, not meshes
    size = (tmp_path / "library.json").stat().st_size
    assert size < 20_000, size


def test_default_library_is_small_on_disk(tmp_path, template):
    lib = build_default_library(template=template)
    path = save_library(lib, tmp_path)
    assert path.stat().st_size < 250_000
    assert len(library_summary(lib)) == 2 + len(lib.persons) + 1 + len(lib.sentences)


def _doc(small):
    return json.loads(json.dumps(library_to_json(small)))


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.update(format="something-else"), "format"),
    (lambda d: d.update(format_version=99), "format_version"),
    (lambda d: d["template"].update(n_vertices=17), "template"),
    (lambda d: d["persons"][0].update(gender=3.0), r"persons\[0\]\.gender"),
    (lambda d: d["persons"][1].update(age="old"), r"persons\[1\]\.age"),
    (lambda d: d["persons"][2]["coefficients"].pop(), r"persons\[2\]\.coefficients"),
    (lambda d: d["persons"][0]["coefficients"].__setitem__(0, 9.0), "shape_check"),
    (lambda d: d["persons"][0].pop("style"), r"persons\[0\]\.style"),
    (lambda d: d["sentences"][0].update(split="test"), r"sentences\[0\]\.split"),
    (lambda d: d["sentences"][1]["phones"].reverse(), r"sentences\[1\]\.phones"),
    (lambda d: d.update(persons=[]), "persons"),
])
def test_bad_documents_name_the_field(tmp_path, template, small, edit, match):
    doc = _doc(small)
    edit(doc)
    p = tmp_path / "library.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=match) as err:
        load_library(tmp_path, template=template)
    assert str(p) in str(err.value)


def test_unreadable_files(tmp_path, template):
    with pytest.raises(InputFileError, match="no reference library"):
        load_library(tmp_path / "missing", template=template)
    p = tmp_path / "library.json"
    p.write_text('{"format": "viseme-studio-library",\n "persons": [1, 2,,]}')
    with pytest.raises(InputFileError, match=r"library.json:2: not valid JSON"):
        load_library(tmp_path, template=template)
    with pytest.raises(InputFileError, match="not a JSON object"):
        library_from_json([1, 2], p, template=template)


def test_library_in_a_project(tmp_path, template, small):
    from app.io.project.document import Project

    proj = Project.new("studio")
    save_library_to_project(small, proj)
    saved = proj.save(tmp_path / "studio.vsproj")
    back = load_library_from_project(Project.load(saved), template=template)
    assert library_to_json(back) == library_to_json(small)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def test_cli_build_list_and_errors(tmp_path):
    import app

    repo = __import__("pathlib").Path(app.__file__).resolve().parents[1]
    out = tmp_path / "lib"
    r = _cli("library", "build", "--small", "--out", str(out), cwd=repo)
    assert r.returncode == 0, r.stderr
    assert "built 4 faces" in r.stdout and (out / "library.json").exists()
    r = _cli("library", "list", "--library", str(out), cwd=repo)
    assert r.returncode == 0, r.stderr
    assert "ref00" in r.stdout and "s01 [train" in r.stdout
    r = _cli("library", "list", "--library", str(tmp_path / "nowhere"), cwd=repo)
    assert r.returncode == 2 and "no reference library" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = _cli("library", "stats", "--small", cwd=repo)
    assert r.returncode == 0, r.stderr
    assert "build time" in r.stdout and "disk size" in r.stdout


def test_bad_prompts_file_names_the_sentence(tmp_path):
    from app.model.studio.library import PROMPTS_PATH, load_prompts

    doc = json.loads(PROMPTS_PATH.read_text())
    doc["sentences"][2]["phones"][3][2] = doc["sentences"][2]["phones"][3][1]   # empty phone
    p = tmp_path / "prompts.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=r"sentences\[2\]\.phones.*phone 4"):
        load_prompts(p)
    doc = json.loads(PROMPTS_PATH.read_text())
    doc["sentences"].append(doc["sentences"][0])
    p.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match="duplicate sentence ids"):
        load_prompts(p)
