"""``viseme-studio batch``: a LocalCluster of two workers, a worker killed mid-run, a client
killed mid-batch, bad inputs reported, outputs the same bytes as single runs, reruns that redo
only what is missing or stale."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app.cli import main
from tests.batch.lines import dialogue_lines
from tests.synthetic_speech import install_synthetic_model

distributed = pytest.importorskip("distributed")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes (nannies restart a killed one). The test process
    holds no client of its own: the batch's client is the only one."""
    from app.batch.runner import local_cluster

    with local_cluster(2, dashboard_address=":0") as lc:
        yield lc.scheduler_address, lc


def _worker_pids(lc) -> dict[str, int]:
    """worker address -> process id, from the nannies (in this process)."""
    return {n.worker_address: n.pid for n in list(lc.workers.values())
            if n.worker_address and n.pid}


def _busy_workers(lc) -> list[str]:
    try:
        return [ws.address for ws in list(lc.scheduler.workers.values()) if ws.processing]
    except RuntimeError:                    # the scheduler changed the dict meanwhile
        return []


@pytest.fixture
def fake_model(monkeypatch):
    install_synthetic_model(monkeypatch.setattr)


def _ledger_lines(out: Path) -> int:
    p = out / "batch-done.jsonl"
    return len(p.read_text().splitlines()) if p.exists() else 0


def _manifest(tmp: Path, n_good: int = 37) -> tuple[Path, list[tuple[str, Path]]]:
    """37 good lines and 3 broken ones (a missing file, a file that is no phoneme table, an
    emotion after the speech ends), in a CSV manifest with relative paths."""
    lines = dialogue_lines(tmp / "lines", n_good, seed=3)
    (tmp / "lines" / "garbage.tsv").write_text("start\tend\tphone\n0.0\tzero\tAA\n")
    rows = [("id", "phonemes", "emotions", "formats")]
    rows += [(i, f"lines/{p.name}", "", "curves.csv") for i, p in lines]
    rows.insert(11, ("broken-missing", "lines/nothere.tsv", "", "curves.csv"))
    rows.insert(22, ("broken-garbage", "lines/garbage.tsv", "", "curves.csv"))
    rows.insert(33, ("broken-emotion", f"lines/{lines[0][1].name}", "joy@50-60", "curves.csv"))
    m = tmp / "dialogue.csv"
    with open(m, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return m, lines


def _kill_a_busy_worker_when(lc, out: Path, at: int, record: dict) -> threading.Thread:
    """A thread that SIGKILLs a worker process that is running an item once ``at`` items are
    in the done-manifest."""
    record["pids"] = pids = _worker_pids(lc)

    def watch():
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            if _ledger_lines(out) >= at:
                busy = [w for w in _busy_workers(lc) if w in pids]
                if busy:
                    record["done_at_kill"] = _ledger_lines(out)
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    record["killed"] = busy[0]
                    return
            time.sleep(0.005)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def _serial(lines, folder: Path) -> dict[str, bytes]:
    """The same items run one by one with ``viseme-studio animate`` (same process)."""
    out = {}
    for i, p in lines:
        target = folder / f"{i}.curves.csv"
        assert main(["animate", f"--{p.suffix[1:]}", str(p), "--out", str(target)]) == 0
        out[i] = target.read_bytes()
    return out


def test_batch_animate_survives_a_killed_worker_and_reruns_nothing(tmp_path, cluster,
                                                                   fake_model, capsys):
    address, lc = cluster
    manifest, lines = _manifest(tmp_path)
    out = tmp_path / "out"
    record: dict = {}
    th = _kill_a_busy_worker_when(lc, out, 8, record)
    rc = main(["batch", "animate", str(manifest), "--out", str(out), "--scheduler", address])
    th.join(5)
    err = capsys.readouterr().err
    assert rc == 1, err                                      # three items failed
    assert "killed" in record, "no worker was killed while items were running"
    assert record["done_at_kill"] < 40
    assert "dashboard http" in err and "40/40" in err and "ETA" in err

    serial = _serial(lines, tmp_path / "serial")
    made = {p.name[:-len(".curves.csv")]: p.read_bytes() for p in out.glob("*.curves.csv")}
    assert sorted(made) == sorted(serial)                    # the 37 good ones, nothing else
    assert all(made[i] == serial[i] for i in serial), "batch output differs from animate"
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]

    with open(out / "batch-failures.tsv", newline="") as f:
        failures = {r["id"]: r for r in csv.DictReader(f, delimiter="\t")}
    assert sorted(failures) == ["broken-emotion", "broken-garbage", "broken-missing"]
    assert "nothere.tsv" in failures["broken-missing"]["message"]
    assert "garbage.tsv" in failures["broken-garbage"]["message"]
    assert "after the speech ends" in failures["broken-emotion"]["message"]
    assert {r["kind"] for r in failures.values()} == {"bad input"}
    records = [json.loads(x) for x in (out / "batch-done.jsonl").read_text().splitlines()]
    assert len(records) == 40 and len({r["id"] for r in records}) == 40   # each once
    assert all(r["input"] and r["time"] for r in records)
    killed_pid = record["pids"][record["killed"]]
    assert killed_pid not in _worker_pids(lc).values()                 # a new one took over

    # rerunning does no work: no item runs, no output or record changes
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    ledger = (out / "batch-done.jsonl").read_text()
    rc = main(["batch", "animate", str(manifest), "--out", str(out), "--scheduler", address])
    printed = capsys.readouterr()
    assert rc == 1 and "0 run" in printed.out and "37 done (37 earlier)" in printed.out
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    assert (out / "batch-done.jsonl").read_text() == ledger

    # a missing output and a changed input are redone, nothing else
    (out / f"{lines[5][0]}.curves.csv").unlink()
    changed = lines[9][1]
    changed.write_text(changed.read_text().replace("0.0", "0.00", 1) + "\n")
    rc = main(["batch", "animate", str(manifest), "--out", str(out), "--scheduler", address])
    printed = capsys.readouterr()
    assert "2 run" in printed.out, printed.out
    assert (out / f"{lines[5][0]}.curves.csv").read_bytes() == serial[lines[5][0]]


def test_a_client_killed_mid_batch_leaves_whole_files_and_resumes(tmp_path, cluster,
                                                                  fake_model, capsys):
    address, _ = cluster
    manifest, lines = _manifest(tmp_path)
    out = tmp_path / "out"
    code = ("import sys; from tests.synthetic_speech import install_synthetic_model; "
            "install_synthetic_model(); from app.cli import main; sys.exit(main(sys.argv[1:]))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", code, "batch", "animate", str(manifest),
                             "--out", str(out), "--scheduler", address], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t_end = time.monotonic() + 120
    while _ledger_lines(out) < 6 and proc.poll() is None and time.monotonic() < t_end:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    done_then = _ledger_lines(out)
    assert 6 <= done_then < 40, proc.stderr.read().decode()[-2000:]
    serial = _serial(lines, tmp_path / "serial")
    for p in out.iterdir():                      # finished outputs whole, the rest temporary
        if p.name.endswith(".curves.csv") and not p.name.startswith("."):
            assert p.read_bytes() == serial[p.name[:-len(".curves.csv")]]
    rc = main(["batch", "animate", str(manifest), "--out", str(out), "--scheduler", address])
    printed = capsys.readouterr()
    assert rc == 1
    made = {p.name[:-len(".curves.csv")]: p.read_bytes() for p in out.glob("*.curves.csv")}
    assert made == serial
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]
    ran = int(printed.out.split(" run")[0].rsplit(" ", 1)[-1])
    assert ran <= 40 - done_then + 1, printed.out   # what was recorded is not redone


def test_batch_track_matches_single_runs(tmp_path, cluster, track_take, ref01_take, capsys):
    address, _ = cluster
    broken = tmp_path / "empty-take"
    broken.mkdir()
    out = tmp_path / "out"
    rc = main(["batch", "track", str(track_take), str(ref01_take), str(broken), "--out",
               str(out), "--format", "csv", "--frames", "6", "--scheduler", address])
    printed = capsys.readouterr()
    assert rc == 1, printed.err
    for take in (track_take, ref01_take):
        single = tmp_path / "single" / f"{take.name}.csv"
        single.parent.mkdir(exist_ok=True)
        assert main(["track", str(take), "--out", str(single), "--frames", "6"]) == 0
        assert (out / f"{take.name}.csv").read_bytes() == single.read_bytes()
    failures = (out / "batch-failures.tsv").read_text()
    assert "empty-take" in failures and len(failures.splitlines()) == 2
    capsys.readouterr()
    rc = main(["batch", "track", str(track_take), str(ref01_take), str(broken), "--out",
               str(out), "--format", "csv", "--frames", "6", "--scheduler", address])
    assert "0 run" in capsys.readouterr().out


def test_manifest_problems_are_items_that_fail(tmp_path, fake_model, capsys):
    """Bad lines fail alone, before any cluster starts (the good line is already done)."""
    lines = dialogue_lines(tmp_path / "l", 1)
    m = tmp_path / "m.jsonl"
    m.write_text("\n".join([
        json.dumps({"id": "ok", "phonemes": str(lines[0][1]), "formats": ["curves.csv"]}),
        "{not json",
        json.dumps({"id": "two", "phonemes": "a.tsv", "text": "hello"}),
        json.dumps({"id": "bad/id", "phonemes": "a.tsv"}),
        json.dumps({"id": "fmt", "phonemes": "a.tsv", "formats": ["wav"]}),
        json.dumps({"id": "opt", "phonemes": "a.tsv", "options": "--out x.glb"}),
        json.dumps({"id": "art", "phonemes": str(lines[0][1]), "articulation": 1.2}),
    ]) + "\n")
    out = tmp_path / "out"
    from app.batch.ledger import Ledger
    from app.cli.batch import animate_items

    items, shared = animate_items(m, out, ["glb"])
    probs = {it.id: it.problem for it in items}
    assert probs["ok"] is None and len(shared) == 1
    assert "not JSON" in probs["line2"]
    assert "one phoneme source" in probs["two"]
    assert "letters, digits" in probs["bad/id"]
    assert "choose from" in probs["fmt"]
    assert "may not set --out" in probs["opt"]
    from app.cli.batch import _animate_parser

    if "--articulation" in _animate_parser().format_help():
        assert probs["art"] is None
    else:
        assert "pending" in probs["art"]
    # the done-manifest tolerates a line cut short by a crash
    out.mkdir()
    (out / "batch-done.jsonl").write_text(json.dumps({"id": "x", "status": "done"}) + "\n{\"id")
    led = Ledger(out)
    assert list(led.records) == ["x"] and led.dropped == 1


def _write_item(payload, shared):
    path, text = payload
    if text is None:
        from app.errors import UserError

        raise UserError(f"{path.name}: no text")
    path.write_text(shared + text)
    _write_item.calls.append(path.name)


_write_item.calls = []


def test_a_chunk_run_again_after_a_worker_death_skips_the_items_it_finished(tmp_path):
    """What the scheduler does when a worker dies mid-chunk: it runs the whole chunk again
    elsewhere; the receipts make that cost only the unfinished items."""
    from app.batch.runner import RECEIPTS, run_chunk

    entries = [(f"i{k}", f"h{k}", (tmp_path / f"i{k}.txt", None if k == 2 else str(k)),
                [f"i{k}.txt"]) for k in range(4)]
    _write_item.calls.clear()
    first = run_chunk(_write_item, entries, "x", str(tmp_path))
    assert [r["status"] for r in first] == ["done", "done", "failed", "done"]
    assert _write_item.calls == ["i0.txt", "i1.txt", "i3.txt"]
    (tmp_path / "i1.txt").write_text("changed")                # a broken output is redone
    again = run_chunk(_write_item, entries, "x", str(tmp_path))
    assert _write_item.calls[3:] == ["i1.txt"]
    assert [r["outputs"] for r in again if r["status"] == "done"] == \
        [r["outputs"] for r in first if r["status"] == "done"]
    moved = [(i, "other", p, o) if i == "i3" else (i, h, p, o) for i, h, p, o in entries]
    run_chunk(_write_item, moved, "x", str(tmp_path))          # a new input is redone
    assert _write_item.calls[4:] == ["i3.txt"]
    assert sorted(p.name for p in (tmp_path / RECEIPTS).iterdir()) == \
        ["i0.json", "i1.json", "i3.json"]
