"""The atomic-write helpers that the project (and every other writer) relies on."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.io import atomic
from app.io.atomic import (
    atomic_open,
    atomic_write_bytes,
    atomic_write_text,
    is_temp_name,
    remove_stale_temps,
)
from app.io.project import document as projmod
from app.io.project import folder as project_folder

REPO = Path(__file__).resolve().parents[3]


def test_write_replace_and_text(tmp_path):
    target = tmp_path / "f.bin"
    atomic_write_bytes(target, b"one")
    atomic_write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    atomic_write_text(tmp_path / "t.txt", "line\r\nnext ✓")
    assert (tmp_path / "t.txt").read_bytes() == "line\r\nnext ✓".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.bin", "t.txt"]


def test_exception_keeps_old_file_and_removes_temp(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as f:
        f.write("new, half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]
    with pytest.raises(ValueError):
        with atomic_open(target, "a"):
            pass


def test_permissions_are_kept_or_follow_umask(tmp_path):
    target = tmp_path / "f"
    atomic_write_bytes(target, b"x")
    assert stat.S_IMODE(target.stat().st_mode) == atomic.default_mode()
    os.chmod(target, 0o640)
    atomic_write_bytes(target, b"y")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640


def test_stale_temp_cleanup_touches_only_temp_names(tmp_path):
    (tmp_path / ".data.npz.tmp-k2j_x9").write_bytes(b"partial")
    (tmp_path / "data.npz").write_bytes(b"real")
    (tmp_path / ".hidden").write_bytes(b"user file")
    (tmp_path / "notes.tmp-1").write_bytes(b"user file")
    removed = remove_stale_temps(tmp_path)
    assert [p.name for p in removed] == [".data.npz.tmp-k2j_x9"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hidden", "data.npz", "notes.tmp-1"]
    assert is_temp_name(".a.tmp-abc") and not is_temp_name("a.tmp-abc")


def test_every_project_file_is_written_atomically(tmp_path, monkeypatch):
    written = []
    real = project_folder.atomic_open

    def spy(path, *args, **kwargs):
        written.append(Path(path).name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(project_folder, "atomic_open", spy)
    p = projmod.Project.new("spy")
    p.set_array("a", np.arange(3))
    p.set_array("b", np.ones((2, 2)))
    out = p.save(tmp_path / "spy")
    on_disk = sorted(f.name for f in out.rglob("*") if f.is_file())
    assert sorted(written) == on_disk and "project.json" in written


CHILD = r"""
import sys
sys.path.insert(0, {repo!r})
from app.io.atomic import atomic_open
path = sys.argv[1]
size = 4 << 20
i = 0
print("ready", flush=True)
while True:
    with atomic_open(path, "wb") as f:
        chunk = bytes([65 + i % 2]) * (64 << 10)
        for _ in range(size // len(chunk)):
            f.write(chunk)
    i += 1
"""


def test_kill_during_big_writes_leaves_old_or_new_file(tmp_path):
    """A child rewrites a 4 MB file in 64 kB chunks in a loop; 10 random SIGKILLs never tear it."""
    target = tmp_path / "big.bin"
    target.write_bytes(b"A" * (4 << 20))
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(repo=str(REPO)))
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(10):
        proc = subprocess.Popen([sys.executable, str(script), str(target)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.0, 0.15)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        data = target.read_bytes()
        assert len(data) == 4 << 20 and data in (b"A" * len(data), b"B" * len(data))
        seen.add(data[:1])
    leftovers = remove_stale_temps(tmp_path)
    print(f"\n10 kills: file always whole ({sorted(seen)}), {len(leftovers)} temp files left "
          f"by kills and removed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.bin", "child.py"]
    assert len(leftovers) >= 3  # most kills really landed inside a write
