"""Throughput of ``viseme-studio batch animate`` on dask.distributed against a plain serial loop.

Run: ``python benchmarks/bench_batch.py [--lines 300] [--formats curves.csv] [--json out.json]``

Short dialogue lines (phoneme files made from the reference library's prompt sentences at
speaking rates 0.8-1.25, TSV / HTK lab / MBROLA pho in turn: :func:`tests.batch.lines.
dialogue_lines`) are animated on the built-in default face with the built-in speech model (from
the cache; built once if missing). Measured in the same run, on the same items:

  serial   a plain loop in this process calling the item function (no dask, no done-manifest,
           no hashing), BLAS limited to one thread like the workers;
  1 worker / 2 workers   ``run_batch`` (what the command runs) on a LocalCluster started here,
           timed from the first submit to the last result (the cluster start, the worker
           imports and sending the speech model are reported apart as "start");
  2 workers, one killed   as above, with a worker SIGKILLed while it runs an item at a random
           point between 20 % and 80 % of the batch (its nanny starts a new one).

Every batch output is compared byte for byte with the serial loop's, and the done-manifest
must list every item exactly once. The overhead per item is (1-worker time - serial time) /
items, as a share of the serial time per item. The machine's load (1-minute load average) is
printed before and after each phase: on a shared machine the figures move with it.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if not p.name.startswith((".", "batch-"))}


def _killer(lc, out: Path, n: int, rng: random.Random, record: dict) -> threading.Thread:
    at = int(n * rng.uniform(0.2, 0.8))
    record["at"] = at

    def lines() -> int:
        p = out / "batch-done.jsonl"
        return len(p.read_text().splitlines()) if p.exists() else 0

    def watch():
        t_end = time.monotonic() + 3600
        while time.monotonic() < t_end:
            if lines() >= at:
                try:
                    busy = [ws.address for ws in list(lc.scheduler.workers.values())
                            if ws.processing]
                except RuntimeError:
                    busy = []
                pids = {w.worker_address: w.pid for w in list(lc.workers.values())}
                busy = [b for b in busy if pids.get(b)]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    record.update(killed=busy[0], done_at_kill=lines())
                    return
            time.sleep(0.005)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def run_phase(name, items, shared, out: Path, n_workers: int, serial: dict, kill_rng=None,
              chunk: int | None = None):
    from app.batch.runner import local_cluster, run_batch
    from app.cli.batch import _ANIMATE_MODULES, _animate_one

    shutil.rmtree(out, ignore_errors=True)
    load0 = _load()
    t0 = time.perf_counter()
    with local_cluster(n_workers, dashboard_address=":0") as lc:
        t_cluster = time.perf_counter() - t0
        record: dict = {}
        th = _killer(lc, out, len(items), kill_rng, record) if kill_rng else None
        s = run_batch(items, _animate_one, shared, out, scheduler=lc.scheduler_address,
                      label=name, preload=_ANIMATE_MODULES, stream=open(os.devnull, "w"),
                      chunk=chunk)
        if th is not None:
            th.join(5)
    made = _outputs(out)
    recs = [json.loads(x) for x in (out / "batch-done.jsonl").read_text().splitlines()]
    ids = [r["id"] for r in recs]
    ok = (made == serial and len(ids) == len(items) == len(set(ids))
          and all(r["status"] == "done" for r in recs))
    row = {"phase": name, "workers": n_workers, "items": len(items), "seconds": s.wall,
           "items_per_s": len(items) / s.wall, "start_s": t_cluster + s.startup,
           "item_s_mean": sum(s.item_seconds) / len(s.item_seconds), "identical": ok,
           "done": s.done, "failed": s.failed + s.errors, "chunk": s.chunk,
           # the workers' time outside the item function, per item (scheduling, hashing,
           # receipts, waiting for work; for 2 workers also the tail where one has none left)
           "outside_item_ms": 1000 * (s.wall * n_workers - sum(s.item_seconds)) / len(items),
           "load_before": load0,
           "load_after": _load()}
    if kill_rng is not None:
        row.update(killed=record.get("killed"), done_at_kill=record.get("done_at_kill"))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lines", type=int, default=300, help="dialogue lines (default 300)")
    ap.add_argument("--formats", default="curves.csv", help="output formats (default curves.csv)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=None,
                    help="items per task (default: as the command, app.batch.runner.auto_chunk)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)

    from threadpoolctl import threadpool_limits

    from app.cli.batch import _animate_one, animate_items
    from tests.batch.lines import dialogue_lines

    tmp = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    try:
        lines = dialogue_lines(tmp / "lines", args.lines, seed=args.seed)
        manifest = tmp / "lines.csv"
        with open(manifest, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["id", "phonemes", "formats"])
            w.writerows([i, f"lines/{p.name}", args.formats] for i, p in lines)
        t0 = time.perf_counter()
        out_serial = tmp / "serial"
        items, shared = animate_items(manifest, out_serial, [args.formats])
        print(f"{len(items)} lines ({args.formats}); items and the speech model ready in "
              f"{time.perf_counter() - t0:.1f} s; {os.cpu_count()} cores, load {_load()}",
              flush=True)
        load0 = _load()
        out_serial.mkdir()
        t0 = time.perf_counter()
        with threadpool_limits(1):
            for it in items:
                _animate_one(it.payload, shared[it.shared])
        t_serial = time.perf_counter() - t0
        serial = _outputs(out_serial)
        rows = [{"phase": "serial", "workers": 0, "items": len(items), "seconds": t_serial,
                 "items_per_s": len(items) / t_serial, "item_s_mean": t_serial / len(items),
                 "identical": True, "load_before": load0, "load_after": _load()}]
        print(f"serial loop: {t_serial:.1f} s, {len(items) / t_serial:.2f} items/s", flush=True)

        def batch_items(out):
            its, sh = animate_items(manifest, out, [args.formats])
            return its, sh

        for name, n, kill in (("1 worker", 1, False), ("2 workers", 2, False),
                              ("2 workers, one killed", 2, True)):
            out = tmp / name.replace(" ", "_").replace(",", "")
            its, sh = batch_items(out)
            row = run_phase(name, its, sh, out, n, serial,
                            random.Random(args.seed) if kill else None, args.chunk)
            rows.append(row)
            print(f"{name}: {row['seconds']:.1f} s, {row['items_per_s']:.2f} items/s, "
                  f"{t_serial / row['seconds']:.2f}x serial, {row['item_s_mean'] * 1000:.0f} ms "
                  f"in the item function + {row['outside_item_ms']:.1f} ms outside per item "
                  f"(chunks of {row['chunk']}), start {row['start_s']:.1f} s, "
                  f"identical {row['identical']}"
                  + (f", killed {row.get('killed')} after {row.get('done_at_kill')} items"
                     if kill else "") + f"; load {row['load_before']} -> {row['load_after']}",
                  flush=True)
        one = rows[1]
        per = t_serial / len(items)
        overhead = (one["seconds"] - t_serial) / len(items)
        print(f"\n{len(items)} lines, serial {per * 1000:.0f} ms per item; batch overhead per "
              f"item (1 worker - serial) {overhead * 1000:+.1f} ms = {100 * overhead / per:+.1f} % "
              f"of the item time; 2 workers {t_serial / rows[2]['seconds']:.2f}x serial "
              f"(target 1.7x), with a worker killed {t_serial / rows[3]['seconds']:.2f}x; "
              f"outputs identical: {all(r['identical'] for r in rows)}")
        if args.json:
            args.json.write_text(json.dumps({"rows": rows, "overhead_share": overhead / per},
                                            indent=1))
        return 0 if all(r["identical"] for r in rows) else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
