"""Run the items of a batch on dask.distributed, skip what is done, record what finishes.

:func:`run_batch` takes the items (each with its input hash, the names of the outputs it writes
and the payload its function gets), the item function, and the shared inputs (a speech model
and character, a template: sent to each worker once with ``Client.scatter(broadcast=True)``,
not with every item). Without ``scheduler`` it starts an embedded ``LocalCluster`` of one
single-threaded worker process per core; with ``scheduler="tcp://host:8786"`` it uses a
cluster started with ``dask scheduler`` / ``dask worker`` (the workers must see the input and
output folders at the same paths, and have the same version of Viseme Studio).

Items go to the workers in chunks (one task runs several items one after the other, which saves
the scheduler's round trips on items of tens of milliseconds). A worker killed mid-item costs
that item's retry: the scheduler runs the chunk again on another worker, which skips the items
that have a receipt (:func:`run_chunk`); after ``distributed.scheduler.allowed-failures`` deaths
the chunk's items are reported as errors. An item
that raises :class:`app.errors.UserError` is a *bad input*: reported in the failures file with
its message, and not run again while its input is unchanged (``retry_failed`` runs it again).
Outputs are written atomically by the item functions, and an item is recorded in the
done-manifest only after its outputs are complete, so a client killed mid-batch leaves finished
outputs and, at worst, temporary files (removed at the next start) and resumes on rerun.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.batch.ledger import Ledger, file_digest, locked, remove_temps, write_failures
from app.errors import UserError, one_line
from app.io.atomic import atomic_write_text

#: the folder of the workers' receipts inside the output folder, while a run lasts
RECEIPTS = ".batch-receipts"


@dataclass
class Item:
    """One item: ``id`` (unique in the batch; names its outputs), ``input_hash``, ``outputs``
    (file or folder names in the output folder), ``payload`` (the item function's first
    argument), ``shared`` (key of the shared input it runs on, or None), ``problem`` (a bad
    input found before running: reported as a failure without running)."""

    id: str
    input_hash: str
    outputs: list[str]
    payload: object = None
    shared: str | None = None
    problem: str | None = None


@dataclass
class BatchSummary:
    total: int = 0
    done_before: int = 0                 # current outputs, not run again
    failed_before: int = 0               # bad inputs already reported, input unchanged
    run: int = 0                         # submitted to the cluster
    done: int = 0
    failed: int = 0                      # bad input (this run)
    errors: int = 0                      # other failures (this run)
    item_seconds: list[float] = field(default_factory=list)   # time in the item function
    wall: float = 0.0                    # first submit to last result, s
    startup: float = 0.0                 # cluster start and shared inputs sent, s
    workers: int = 0
    dashboard: str = ""
    failures_file: Path | None = None
    removed_temps: int = 0
    chunk: int = 1                       # items per task


def run_item(fn: Callable, payload, shared, out_dir: str, outputs: list[str]) -> dict:
    """On a worker: run ``fn(payload, shared)``, then hash the outputs it wrote."""
    t0 = time.perf_counter()
    where = f"{socket.gethostname()}:{os.getpid()}"
    try:
        fn(payload, shared)
    except UserError as err:
        return {"status": "failed", "message": one_line(str(err)), "worker": where,
                "seconds": time.perf_counter() - t0}
    except Exception as err:  # noqa: BLE001 - any other problem is reported, not fatal
        return {"status": "error", "message": one_line(f"{type(err).__name__}: {err}")[:400],
                "worker": where, "seconds": time.perf_counter() - t0}
    seconds = time.perf_counter() - t0
    digests = {}
    for name in outputs:
        p = Path(out_dir) / name
        if not p.exists():
            return {"status": "error", "message": f"the item wrote no {name}", "worker": where,
                    "seconds": seconds}
        digests[name] = file_digest(p)
    return {"status": "done", "outputs": digests, "worker": where, "seconds": seconds}


def auto_chunk(n_items: int, n_workers: int, most: int = 32) -> int:
    """Items per task: as many as give each worker at least 8 tasks, at most ``most``."""
    return max(1, min(most, n_items // (8 * max(1, n_workers))))


def run_chunk(fn: Callable, entries: list[tuple], shared, out_dir: str) -> list[dict]:
    """On a worker: the items ``entries`` (``(id, input_hash, payload, outputs)``) one after
    the other. After each item that is done, a receipt (its result with the input hash) is
    written atomically to ``out_dir/.batch-receipts/ID.json``; when a worker dies mid-chunk and
    the scheduler runs the chunk again elsewhere, the items with a receipt whose input and
    output hashes still hold are not run again, so the death costs only the item it was on."""
    receipts = Path(out_dir) / RECEIPTS
    results = []
    for item_id, input_hash, payload, outputs in entries:
        rec = _receipt(receipts / f"{item_id}.json", input_hash, out_dir)
        if rec is None:
            rec = run_item(fn, payload, shared, out_dir, outputs)
            if rec["status"] == "done":
                receipts.mkdir(exist_ok=True)
                atomic_write_text(receipts / f"{item_id}.json",
                                  json.dumps({**rec, "input": input_hash}), fsync=False)
        results.append(rec)
    return results


def _receipt(path: Path, input_hash: str, out_dir: str) -> dict | None:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
        if rec.pop("input") != input_hash or rec.get("status") != "done":
            return None
        for name, digest in rec["outputs"].items():
            if file_digest(Path(out_dir) / name) != digest:
                return None
        return rec
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return None


class ProgressBar:
    """``[#####-----] 12/40 done, 1 failed, 0.21 s/item, ETA 0:07`` on stderr (one line
    redrawn on a terminal, a line per 10 % otherwise)."""

    def __init__(self, total: int, label: str = "batch", stream=None):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()
        self.n = self.done = self.failed = 0
        self.seconds = 0.0
        self._last_decile = -1
        self._width = 0

    def update(self, status: str, seconds: float) -> None:
        self.n += 1
        self.done += status == "done"
        self.failed += status != "done"
        self.seconds += seconds
        self.draw()

    def text(self) -> str:
        elapsed = time.perf_counter() - self.t0
        frac = self.n / self.total if self.total else 1.0
        bar = "#" * int(25 * frac) + "-" * (25 - int(25 * frac))
        per = self.seconds / self.n if self.n else 0.0
        if self.n and self.n < self.total:
            eta = elapsed / self.n * (self.total - self.n)
            tail = f"ETA {int(eta // 60)}:{int(eta % 60):02d}"
        else:
            tail = f"{elapsed:.1f} s" if self.n else "starting"
        return (f"{self.label} [{bar}] {self.n}/{self.total}: {self.done} done, {self.failed} "
                f"failed, {per:.2f} s/item, {tail}")

    def draw(self) -> None:
        if self.tty:
            text = self.text()
            self.stream.write("\r" + text.ljust(self._width)
                              + ("\n" if self.n >= self.total else ""))
            self._width = len(text)
        else:
            decile = int(10 * self.n / max(self.total, 1))
            if decile == self._last_decile and self.n < self.total:
                return
            self._last_decile = decile
            self.stream.write(self.text() + "\n")
        self.stream.flush()


def _preload_plugin(modules: tuple[str, ...]):
    """A worker plugin that imports ``modules`` when a worker starts (also a worker restarted
    after a crash), so that the first item on each worker does not pay for the imports."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class Preload(WorkerPlugin):
        name = "viseme-studio-preload"

        def __init__(self, mods):
            self.mods = tuple(mods)

        def setup(self, worker):
            import importlib

            for m in self.mods:
                importlib.import_module(m)

    return Preload(modules)


def _start_client(scheduler: str | None, workers: int | None):
    """(Client, cluster or None)."""
    from distributed import Client

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as err:
            raise UserError(f"--scheduler {scheduler}: cannot reach the scheduler ({err})") from None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cluster = local_cluster(workers or cores or 1)
    return Client(cluster), cluster


#: worker settings of the embedded cluster: the statistical profiler (a stack sample every
#: 10 ms, for the dashboard's profile page) costs short items several per cent, so it is off
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


def local_cluster(n_workers: int, dashboard_address: str = "127.0.0.1:8787"):
    """The embedded cluster: ``n_workers`` single-threaded worker processes (numpy work holds
    the GIL; BLAS gets one thread per worker), logs below errors silenced, the scheduler and
    the dashboard on this machine only (another free port when 8787 is taken)."""
    import logging

    import dask
    from distributed import LocalCluster

    with dask.config.set(WORKER_CONFIG):
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                            dashboard_address=dashboard_address, silence_logs=logging.ERROR)


def run_batch(items: list[Item], fn: Callable, shared: dict | None, out_dir: str | Path, *,
              scheduler: str | None = None, workers: int | None = None,
              retry_failed: bool = False, redo: bool = False, label: str = "batch",
              stream=None, on_start: Callable | None = None,
              preload: tuple[str, ...] = (), chunk: int | None = 1) -> BatchSummary:
    """Run ``fn(item.payload, shared[item.shared])`` for every item not current in the
    done-manifest of ``out_dir`` (see :mod:`app.batch.ledger`); ``redo`` runs every item again.
    ``on_start(client)`` is called once the cluster is up (the benchmark and the tests use it);
    ``preload`` names modules each worker imports when it starts; ``chunk`` items go to a
    worker as one task (fewer round trips for items of tens of milliseconds; a worker killed
    mid-chunk still costs only its current item, see :func:`run_chunk`); None: :func:`auto_chunk`.
    Prints the dashboard address and the progress bar on ``stream`` (default stderr)."""
    out = Path(out_dir)
    stream = stream or sys.stderr
    summary = BatchSummary(total=len(items))
    seen: set[str] = set()
    for it in items:
        if it.id in seen:
            raise UserError(f"item id {it.id!r} is used twice; every item needs its own id")
        seen.add(it.id)
    with locked(out):
        summary.removed_temps = len(remove_temps(out))
        ledger = Ledger(out)
        ledger.compact()
        todo = []
        try:
            for it in items:
                state = None if redo else ledger.state(it.id, it.input_hash)
                if state == "done":
                    summary.done_before += 1
                elif state == "failed" and not retry_failed:
                    summary.failed_before += 1
                elif it.problem is not None:
                    ledger.append({"id": it.id, "status": "failed", "input": it.input_hash,
                                   "message": it.problem, "seconds": 0.0, "worker": ""})
                    summary.failed += 1
                else:
                    todo.append(it)
            summary.run = len(todo)
            if todo:
                _run_on_cluster(todo, fn, shared or {}, out, ledger, summary, scheduler,
                                workers, label, stream, on_start, preload, chunk)
        finally:
            ledger.close()
            summary.removed_temps += len(remove_temps(out))
            current = {it.id for it in items}
            summary.failures_file = write_failures(
                out, [r for r in ledger.failures() if r["id"] in current])
    return summary


def _run_on_cluster(todo, fn, shared, out, ledger, summary, scheduler, workers, label, stream,
                    on_start, preload, chunk) -> None:
    from distributed import as_completed

    t0 = time.perf_counter()
    client, cluster = _start_client(scheduler, workers)
    try:
        summary.dashboard = client.dashboard_link or ""
        summary.workers = len(client.scheduler_info(n_workers=-1)["workers"])
        stream.write(f"{label}: {len(todo)} items on {summary.workers} workers ("
                     f"{'scheduler ' + scheduler if scheduler else 'local cluster'}); "
                     f"dashboard {summary.dashboard or 'not available'}\n")
        stream.flush()
        if preload:
            client.register_plugin(_preload_plugin(tuple(preload)))
        keys = sorted({it.shared for it in todo if it.shared is not None})
        sent = {k: client.scatter(shared[k], broadcast=True, hash=False) for k in keys}
        summary.startup = time.perf_counter() - t0
        if on_start is not None:
            on_start(client)
        token = uuid.uuid4().hex[:8]
        t1 = time.perf_counter()
        futures = {}
        shutil.rmtree(out / RECEIPTS, ignore_errors=True)
        chunk = auto_chunk(len(todo), summary.workers) if chunk is None else max(1, chunk)
        summary.chunk = chunk
        for k in range(0, len(todo), chunk):
            part = todo[k:k + chunk]
            by_shared: dict = {}
            for it in part:                      # a task runs on one shared input
                by_shared.setdefault(it.shared, []).append(it)
            for key, its in by_shared.items():
                entries = [(it.id, it.input_hash, it.payload, it.outputs) for it in its]
                f = client.submit(run_chunk, fn, entries, sent.get(key), str(out),
                                  key=f"{label}-{its[0].id}-{len(its)}-{token}", pure=False)
                futures[f] = its
        bar = ProgressBar(len(todo), label, stream)
        bar.draw()
        for f, results in as_completed(futures, with_results=True, raise_errors=False):
            its = futures.pop(f)
            if f.status != "finished" or not isinstance(results, list):
                err = results[1] if isinstance(results, tuple) and len(results) == 3 else results
                results = [{"status": "error", "seconds": 0.0, "worker": "",   # KilledWorker ...
                            "message": one_line(f"{type(err).__name__}: {err}")[:400]}] * len(its)
            for it, res in zip(its, results):
                ledger.append({"id": it.id, "input": it.input_hash, **res})
                status = res["status"]
                summary.done += status == "done"
                summary.failed += status == "failed"
                summary.errors += status == "error"
                summary.item_seconds.append(float(res.get("seconds", 0.0)))
                bar.update(status, float(res.get("seconds", 0.0)))
        summary.wall = time.perf_counter() - t1
        shutil.rmtree(out / RECEIPTS, ignore_errors=True)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
