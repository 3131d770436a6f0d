"""Hostile project folders and concurrent saves (the project document's guarantees)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputFileError, UserError
from app.io.project import folder as project_folder
from app.io.project.document import Project

REPO = Path(__file__).resolve().parents[3]


def _saved(tmp_path: Path, name: str = "p") -> Path:
    p = Project.new(name)
    p.set_value("state", "A")
    p.set_array("data", np.arange(10.0))
    return p.save(tmp_path / name)


def test_deep_nesting_and_huge_numbers_in_project_json(tmp_path):
    folder = _saved(tmp_path)
    manifest = folder / "project.json"
    doc = json.loads(manifest.read_text())
    text = json.dumps(doc).replace('"A"', "[" * 200_000 + "]" * 200_000)
    manifest.write_text(text)
    with pytest.raises(InputFileError, match="nested too deeply"):
        Project.load(folder)
    manifest.write_text(json.dumps(doc).replace('"A"', "1" + "0" * 5000))
    with pytest.raises(InputFileError, match="digits"):
        Project.load(folder)


def test_project_json_linked_to_dev_zero_or_a_fifo(tmp_path):
    folder = _saved(tmp_path)
    manifest = folder / "project.json"
    manifest.unlink()
    manifest.symlink_to("/dev/zero")
    t0 = time.monotonic()
    with pytest.raises(InputFileError, match="a device"):
        Project.load(folder)
    manifest.unlink()
    os.mkfifo(manifest)
    with pytest.raises(InputFileError, match="named pipe"):
        Project.load(folder)
    assert time.monotonic() - t0 < 5


def test_array_file_name_with_a_trailing_newline_is_refused(tmp_path):
    folder = _saved(tmp_path)
    manifest = folder / "project.json"
    doc = json.loads(manifest.read_text())
    entry = doc["arrays"]["data"]
    os.rename(folder / entry["file"], folder / (entry["file"] + "\n"))
    entry["file"] += "\n"
    manifest.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match="not an array file name") as err:
        Project.load(folder)
    assert "\n" not in str(err.value)


def test_forged_array_header_is_refused_before_allocating(tmp_path):
    folder = _saved(tmp_path)
    doc = json.loads((folder / "project.json").read_text())
    f = folder / doc["arrays"]["data"]["file"]
    import zipfile

    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1099511627776,), }"
    header += " " * ((-(10 + len(header) + 1)) % 64) + "\n"
    raw = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()
    with zipfile.ZipFile(f, "w") as zf:
        zf.writestr("array.npy", raw + np.arange(10.0).tobytes())
    with pytest.raises(InputFileError, match="declares 1099511627776 elements"):
        Project.load(folder)


def test_symlinked_arrays_folder_is_never_written_through(tmp_path):
    folder = _saved(tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "precious-0123456789ab.npz"
    victim.write_bytes(b"mine")
    os.rename(folder / "arrays", tmp_path / "old-arrays")
    (folder / "arrays").symlink_to(outside)
    p = Project.new("q")
    p.set_array("x", np.ones(3))
    with pytest.raises(UserError, match="symbolic link"):
        p.save(folder)
    assert [f.name for f in outside.iterdir()] == [victim.name] and victim.read_bytes() == b"mine"


def test_save_leaves_unrelated_sibling_folders_alone(tmp_path):
    folder = _saved(tmp_path)
    foreign = tmp_path / f".{folder.name}.saving-mine"
    foreign.mkdir()
    (foreign / "letter.txt").write_text("not a project")
    Project.load(folder).save()
    assert (foreign / "letter.txt").read_text() == "not a project"


def test_second_saver_waits_then_is_refused(tmp_path, monkeypatch):
    folder = _saved(tmp_path)
    held, release = threading.Event(), threading.Event()

    def hold():
        with project_folder.project_lock(folder):
            held.set()
            release.wait(10)

    t = threading.Thread(target=hold)
    t.start()
    held.wait(5)
    p = Project.load(folder)
    p.set_value("state", "B")
    try:
        with pytest.raises(UserError, match="another program is saving this project"):
            with project_folder.project_lock(folder, timeout=0.3):
                pass
        threading.Timer(0.3, release.set).start()
        p.save()  # waits for the holder, then saves
    finally:
        release.set()
        t.join()
    assert Project.load(folder).get_value("state") == "B"
    assert not project_folder.lock_path_for(folder).exists()  # lock files do not pile up


CHILD = r"""
import sys
sys.path.insert(0, {repo!r})
import numpy as np
from app.io.project.document import Project

path, which, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
p = Project.load(path)
for i in range(rounds):
    p.set_value("state", which)
    p.set_value("round", i)
    p.set_array("data", np.full(500, float(i)) + (0.5 if which == "B" else 0.0))
    p.set_array(which, np.arange(i + 1))
    p.save()
print("OK", rounds)
"""


def _state(folder: Path) -> str:
    p = Project.load(folder)
    which, i = p.get_value("state"), p.get_value("round")
    data = p.get_array("data")
    want = np.full(500, float(i)) + (0.5 if which == "B" else 0.0)
    assert np.array_equal(data, want), "values and arrays of different saves mixed"
    assert np.array_equal(p.get_array(which), np.arange(i + 1))
    return which


def test_two_processes_saving_one_project_100_times(tmp_path):
    folder = tmp_path / "shared.vsproj"
    p = Project.new("shared")
    p.set_value("state", "A")
    p.set_value("round", 0)
    p.set_array("data", np.full(500, 0.0))
    p.set_array("A", np.arange(1))
    p.save(folder)
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(repo=str(REPO)))
    procs = [subprocess.Popen([sys.executable, str(script), str(folder), w, "100"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for w in "AB"]
    seen, transient = set(), 0
    while any(pr.poll() is None for pr in procs):
        try:
            seen.add(_state(folder))
        except InputFileError:
            transient += 1  # a load racing a save may find a superseded file gone: a clean error
        time.sleep(0.01)
    for pr in procs:
        out, err = pr.communicate()
        assert pr.returncode == 0 and out.strip() == "OK 100", err[-2000:]
    final = _state(folder)
    assert final in ("A", "B")
    doc = json.loads((folder / "project.json").read_text())
    used = {e["file"].split("/", 1)[1] for e in doc["arrays"].values()}
    assert {f.name for f in (folder / "arrays").iterdir()} == used   # nothing stale, nothing lost
    assert [f.name for f in tmp_path.iterdir() if f.name.startswith(".")] == []
    print(f"\n200 saves by two processes: project always whole (seen {sorted(seen)}, "
          f"{transient} loads refused cleanly mid-save)")


def test_load_reads_again_when_a_save_replaced_the_project_meanwhile(tmp_path, monkeypatch):
    """A load that finds an array file gone because another process saved in between (the
    project.json it read was replaced) reads the new state instead of failing."""
    import app.io.project.document as project_mod

    folder = tmp_path / "raced.vsproj"
    p = Project.new("raced")
    p.set_array("a", np.arange(3))
    p.save(folder)
    real = project_mod.read_folder
    calls = {"n": 0}

    def racing(f, progress=None):
        calls["n"] += 1
        if calls["n"] == 1:                      # a second saver replaces project.json now
            p2 = Project.new("raced")
            p2.set_array("a", np.arange(5))
            p2.save(folder)
            raise InputFileError(folder / "arrays" / "a-0.npz",
                                 "missing array file listed in project.json", field="arrays.a")
        return real(f, progress)

    monkeypatch.setattr(project_mod, "read_folder", racing)
    back = Project.load(folder)
    assert calls["n"] == 2 and np.array_equal(back.get_array("a"), np.arange(5))

    # the same error with project.json unchanged is a real damage: reported, not retried
    calls["n"] = 10

    def broken(f, progress=None):
        calls["n"] += 1
        raise InputFileError(folder / "arrays" / "a-0.npz",
                             "missing array file listed in project.json", field="arrays.a")

    monkeypatch.setattr(project_mod, "read_folder", broken)
    with pytest.raises(InputFileError, match="missing array file"):
        Project.load(folder)
    assert calls["n"] == 11
