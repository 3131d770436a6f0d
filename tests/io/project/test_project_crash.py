"""Killing the process (SIGKILL) during a save never leaves a broken or mixed project.

Two kinds of test: a child process stopped at each named step of the save (through the module's
test hook) and killed there, and a child saving in a loop killed at random moments. After every
kill the project must load and hold exactly the old or the new content.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.atomic import is_temp_name
from app.io.project.document import Project

REPO = Path(__file__).resolve().parents[3]
pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX SIGKILL")


def make_state(p: Project, which: str, n: int = 2000) -> None:
    """Put state "A" or "B" into ``p`` (deterministic; B changes, adds and drops keys)."""
    rng = np.random.default_rng(1 if which == "A" else 2)
    p.set_value("state", which)
    p.set_value("edits", {"which": which, "times": [0.1 * i for i in range(5)]})
    for i in range(3):
        p.set_array(f"big{i}", rng.normal(size=n))
    p.set_array("same", np.arange(10))  # identical in A and B: shared file
    p.delete("only_a" if which == "B" else "only_b")
    p.set_array("only_a" if which == "A" else "only_b", rng.integers(0, 9, size=7))


def expected(which: str, n: int = 2000) -> Project:
    p = Project.new("crash")
    make_state(p, which, n)
    return p


CHILD = r"""
import os, sys, time
sys.path.insert(0, {repo!r})
from app.io.project import folder as pm
from app.io.project.document import Project
from tests.io.project.test_project_crash import make_state

mode, path, arg, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])

def say(text):
    sys.stdout.write(text + "\n")
    sys.stdout.flush()

if mode == "step":          # stop for good at the named step (the 2nd time for "array")
    seen = []
    def hook(name):
        seen.append(name)
        if name == arg and (name != "array" or seen.count("array") == 2):
            say("AT " + name)
            time.sleep(600)
    p = Project.load(path) if os.path.exists(path) else Project.new("crash")
    make_state(p, "B", n)
    pm._SAVE_HOOK = hook
    p.save(path)
    say("DONE")
else:                       # save A, B, A, B ... forever, announcing every step
    p = Project.load(path)
    pm._SAVE_HOOK = lambda name: say("step " + name)
    which = "A" if p.get_value("state") == "B" else "B"   # always save something new
    while True:
        make_state(p, which, n)
        say("begin " + which)
        p.save()
        which = "A" if which == "B" else "B"
"""


def _child(tmp_path: Path, *args: str) -> subprocess.Popen:
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(repo=str(REPO)))
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
               VISEME_STUDIO_AUTOSAVE_DIR=str(tmp_path / "auto"))
    return subprocess.Popen([sys.executable, str(script), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=str(tmp_path))


def _readline(proc: subprocess.Popen, timeout: float = 60.0) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        proc.kill()
        raise AssertionError(f"child silent for {timeout} s; stderr: {proc.stderr.read()}")
    line = proc.stdout.readline()
    if not line:
        proc.wait()
        raise AssertionError(f"child ended early (rc {proc.returncode}): {proc.stderr.read()}")
    return line.strip()


def _kill(proc: subprocess.Popen) -> str:
    """SIGKILL the child; returns the last line it managed to print."""
    os.kill(proc.pid, signal.SIGKILL)
    rest = proc.stdout.read().strip().splitlines()
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return rest[-1] if rest else ""


def _which(folder: Path, n: int = 2000) -> str:
    """Load the project and say whether it is exactly state A or B (fail otherwise)."""
    p = Project.load(folder)
    which = p.get_value("state")
    assert which in ("A", "B")
    assert p.same_content(expected(which, n)), f"project is a mix after the kill ({which})"
    return which


def _tidy(folder: Path) -> list[str]:
    """Files in the project that its project.json does not list (leftovers of a killed save)."""
    import json

    doc = json.loads((folder / "project.json").read_text())
    used = {e["file"] for e in doc["arrays"].values()} | {"project.json"}
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if p.is_file() and str(p.relative_to(folder)) not in used)


@pytest.mark.parametrize("step, after", [("array", "A"), ("arrays", "A"), ("manifest", "B"),
                                         ("cleaned", "B")])
def test_kill_at_each_step_of_saving_over_a_project(tmp_path, step, after):
    folder = tmp_path / "p.vsproj"
    a = expected("A")
    a.save(folder)
    proc = _child(tmp_path, "step", str(folder), step, "2000")
    assert _readline(proc) == f"AT {step}"
    _kill(proc)
    assert _which(folder) == after
    # a later save tidies whatever the killed one left behind
    p = Project.load(folder)
    p.set_value("later", 1)
    p.save()
    assert _tidy(folder) == []
    assert not [f for f in tmp_path.rglob("*") if is_temp_name(f.name)]


@pytest.mark.parametrize("step, exists", [("array", False), ("manifest", False),
                                          ("renamed", True), ("cleaned", True)])
def test_kill_during_first_save_to_a_new_folder(tmp_path, step, exists):
    folder = tmp_path / "fresh.vsproj"
    proc = _child(tmp_path, "step", str(folder), step, "2000")
    assert _readline(proc) == f"AT {step}"
    _kill(proc)
    if exists:
        assert _which(folder) == "B"
    else:  # nothing was there before, and nothing half-made is there now
        assert not folder.exists()
        with pytest.raises(InputFileError, match="no such project folder"):
            Project.load(folder)
    Project.new("again").save(folder) if not exists else Project.load(folder).save()
    leftovers = [f.name for f in tmp_path.iterdir() if f.name.startswith(".fresh.vsproj")]
    assert leftovers == [] and _tidy(folder) == []


@pytest.mark.slow  # about 4-6 s: twelve child processes
def test_kill_at_random_moments_of_repeated_saves(tmp_path):
    """12 kills, each after a random number of save steps plus a random few milliseconds.

    A save announces 9 steps (begin, 5 arrays, arrays, manifest, cleaned), so 1..19 steps reach
    into the first or the second save of the child.
    """
    n = 150_000  # 3 arrays of 1.2 MB: each save takes long enough to be hit in the middle
    folder = tmp_path / "loop.vsproj"
    expected("A", n).save(folder)
    rng = np.random.default_rng(2026)
    outcomes, mid_save = [], 0
    t0 = time.time()
    for _ in range(12):
        proc = _child(tmp_path, "loop", str(folder), "-", str(n))
        for _ in range(int(rng.integers(1, 20))):
            last = _readline(proc)
        time.sleep(float(rng.uniform(0.0, 0.004)))
        last = _kill(proc) or last
        mid_save += last != "step cleaned"
        outcomes.append(_which(folder, n))
    print(f"\n12 kills in {time.time() - t0:.1f} s: {mid_save} landed inside a save; "
          f"project afterwards: {outcomes.count('A')} x A, {outcomes.count('B')} x B, "
          f"0 broken")
    assert mid_save >= 4
    assert set(outcomes) == {"A", "B"}  # both old and new survive, depending on the moment
