"""Mutation fuzzing of every reader: hostile input must give one clear error, nothing else.

Seeds are real sample files: the prompt sentences shipped in ``resources/`` written in every
phoneme format, the built-in template, a small reference library, a small saved project, a tiny
recording with ground truth, a scan, a dot layout, a synthesised WAV, and, when present, the
third-party samples in ``../shared/data`` (Montreal Forced Aligner TextGrids, espeak-ng/MBROLA
``.pho`` files, the ICT Face Model). Each input is one seeded mutation of one seed: bit flips,
byte edits, truncation, inserted, repeated or deleted lines, huge / non-finite / negative / long
numbers, very long lines and labels, control characters, deep nesting and wrong types (JSON),
forged or hostile ``.npy`` members (pickled objects, structured dtypes, 0-d arrays, headers
declaring 2^40 elements, NaN and 1e300 values, wrong dtypes), and special files in place of the
file (a FIFO, a symlink to ``/dev/zero``, a folder, an empty file).

Every input runs in a worker process (forked once per reader and re-forked after a crash or a
hang), with an address-space limit so that a runaway allocation shows up as MemoryError. An
outcome is one of

* ``ok``: read, and the result passes the reader's sanity checks;
* ``refused``: a :class:`app.errors.UserError` whose text is one line (the wanted outcome for
  broken input);
* ``unhandled``: any other exception, or a multi-line error message;
* ``hang``: no answer within ``--timeout`` seconds;
* ``crash``: the worker died (a signal, e.g. SIGSEGV or SIGABRT);
* ``nonsense``: read without complaint, but the result breaks the reader's sanity checks
  (times beyond 24 h, NaN weights, a non-rigid rotation ...).

Usage (prints the table; ``--budget`` splits a time budget over the readers)::

    python benchmarks/fuzz_readers.py --budget 600
    python benchmarks/fuzz_readers.py --inputs 2000 --readers lab,tsv --seed 3 --save-dir out/fuzz

Inputs are reproducible: input ``i`` of reader ``r`` with ``--seed s`` is always the same.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import select
import shutil
import signal
import sys
import tempfile
import time
import traceback
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from fuzz_seeds import (  # noqa: E402  (the readers and their seeds, beside this file)
    KINDS,
    LABELS,
    Reader,
    _recording_seed,  # noqa: F401  (used by tests/capture/test_readers_hostile.py)
    build_readers,
)


# ------------------------------------------------------------------------------- running
@dataclass
class Tally:
    inputs: int = 0
    harness: int = 0
    ok: int = 0
    refused: int = 0
    unhandled: int = 0
    hangs: int = 0
    crashes: int = 0
    nonsense: int = 0
    seconds: float = 0.0
    examples: dict[str, list] = field(default_factory=dict)

    COUNTS = ("inputs", "harness", "ok", "refused", "unhandled", "hangs", "crashes", "nonsense")

    def note(self, outcome: str, detail: str, index: int) -> None:
        name = {"hang": "hangs", "crash": "crashes"}.get(outcome, outcome)
        setattr(self, name, getattr(self, name) + 1)
        if outcome not in ("ok", "refused", "harness"):
            key = f"{outcome}: {detail}"[:200]
            self.examples.setdefault(key, []).append(index)

    def add(self, other: Tally) -> None:
        """Merge ``other`` (another shard or run of the same reader) into this tally."""
        for k in self.COUNTS:
            setattr(self, k, getattr(self, k) + getattr(other, k))
        self.seconds = max(self.seconds, other.seconds)
        for key, idx in other.examples.items():
            self.examples.setdefault(key, []).extend(idx)

    def to_json(self) -> dict:
        d = {k: getattr(self, k) for k in self.COUNTS}
        d["seconds"] = round(self.seconds, 1)
        d["examples"] = {k: v[:50] for k, v in self.examples.items()}
        return d

    @classmethod
    def from_json(cls, d: dict) -> Tally:
        t = cls(**{k: int(d[k]) for k in cls.COUNTS})
        t.seconds = float(d.get("seconds", 0.0))
        t.examples = {str(k): list(v) for k, v in d.get("examples", {}).items()}
        return t


def reader_id(name: str) -> int:
    """A stable id per reader: input i of a reader is the same whichever readers a run has."""
    return zlib.crc32(name.encode()) & 0x7FFFFFFF


def _clear(work: Path) -> None:
    """Empty ``work`` (keeping the folder: cheaper than removing and making it again)."""
    if not work.is_dir() or work.is_symlink():
        if work.exists() or work.is_symlink():
            work.unlink()
        work.mkdir(parents=True)
        return
    with os.scandir(work) as it:
        for e in it:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)


def _one(reader: Reader, seed: int, rid: int, i: int, work: Path) -> tuple[str, str]:
    """Run input ``i``: (outcome, detail)."""
    from app.errors import UserError

    rng = np.random.default_rng([seed, rid, i])
    _clear(work)
    try:
        target = reader.make(rng, work)
    except Exception as err:  # a bug of the harness, not of the reader
        return "harness", f"making the input failed: {type(err).__name__}: {str(err)[:80]}"
    try:
        result = reader.read(target)
    except UserError as err:
        text = str(err)
        if "\n" in text or "\r" in text:
            return "unhandled", "multi-line error message"
        if len(text) > 1000 + len(str(work)):
            return "unhandled", f"overlong error message ({len(text)} characters)"
        if str(target.name) not in text and str(work.name) not in text:
            return "unhandled", f"the error does not name the file: {text[:80]}"
        return "refused", ""
    except RecursionError:
        return "unhandled", "RecursionError"
    except Exception as err:
        tb = traceback.extract_tb(err.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)
                      if "/app/" in f.filename), "?")
        return "unhandled", f"{type(err).__name__} at {where}: {str(err)[:80]}"
    try:
        problem = reader.check(result, target)
    except Exception as err:  # the result is so broken that the sanity check itself fails
        problem = f"check failed: {type(err).__name__}: {str(err)[:80]}"
    return ("nonsense", problem) if problem else ("ok", "")


def _worker(reader: Reader, seed: int, rid: int, indices: range, work: Path, wfd: int,
            mem_limit: int) -> None:
    """Child process: run the inputs ``indices``, one line per input on ``wfd``."""
    if mem_limit:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_AS, (mem_limit, mem_limit))
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # what libraries print (praatio, libpng) is not the harness's output
    os.dup2(devnull, 2)
    out = os.fdopen(wfd, "w", buffering=1)
    for i in indices:
        out.write(f"start {i}\n")
        outcome, detail = _one(reader, seed, rid, i, work)
        out.write(json.dumps([i, outcome, detail]) + "\n")
    out.close()
    os._exit(0)


def run_reader(reader: Reader, rid: int, *, seed: int, n: int | None, budget: float | None,
               timeout: float, work: Path, mem_limit: int = 6 << 30, save_dir: Path | None = None,
               log: Callable[[str], None] | None = None, shard: tuple[int, int] = (0, 1)) -> Tally:
    """Feed ``n`` inputs (or as many as ``budget`` seconds allow) to one reader; with ``shard``
    (j, k) only the inputs i with i % k == j (k processes share a reader)."""
    tally = Tally()
    t0 = time.monotonic()
    limit = n if n is not None else 10 ** 12
    every = range(shard[0], limit, shard[1])
    pos = 0  # position in ``every`` of the next input
    last_log = t0

    def done(idx: int) -> None:
        nonlocal pos
        pos = (idx - shard[0]) // shard[1] + 1

    while pos < len(every) and (budget is None or time.monotonic() - t0 < budget):
        rfd, wfd = os.pipe()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child
            os.close(rfd)
            try:
                _worker(reader, seed, rid, every[pos:pos + 100_000], work, wfd, mem_limit)
            finally:
                os._exit(3)
        os.close(wfd)
        buf, current, last_start = b"", None, time.monotonic()
        dead = False
        with os.fdopen(rfd, "rb", buffering=0) as r:
            while True:
                if budget is not None and time.monotonic() - t0 >= budget and current is None:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    dead = True
                    break
                ready, _, _ = select.select([r], [], [], 0.2)
                if not ready:
                    if current is not None and time.monotonic() - last_start > timeout:
                        os.kill(pid, signal.SIGKILL)
                        os.waitpid(pid, 0)
                        tally.inputs += 1
                        tally.note("hang", reader.name, current)
                        _save(save_dir, reader, rid, seed, current, work, "hang")
                        done(current)
                        dead = True
                        break
                    continue
                chunk = r.read(65536)
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    text = line.decode()
                    if text.startswith("start "):
                        current = int(text[6:])
                        last_start = time.monotonic()
                        continue
                    idx, outcome, detail = json.loads(text)
                    current = None
                    tally.inputs += 1
                    tally.note(outcome, detail, idx)
                    if outcome not in ("ok", "refused", "harness"):
                        _save(save_dir, reader, rid, seed, idx, work, outcome)
                    done(idx)
                if log and time.monotonic() - last_log > 60:
                    last_log = time.monotonic()
                    log(f"  {reader.name}: {tally.inputs} inputs, {last_log - t0:.0f} s")
        if not dead:
            _, status = os.waitpid(pid, 0)
            if current is not None:  # died inside an input: a crash
                tally.inputs += 1
                sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
                tally.note("crash", f"signal {sig}" if sig else f"exit {status}", current)
                done(current)
    tally.seconds = time.monotonic() - t0
    if log:
        log(f"  {reader.name}: {tally.inputs} inputs, {tally.seconds:.0f} s")
    return tally


def _save(save_dir: Path | None, reader: Reader, rid: int, seed: int, i: int, work: Path,
          outcome: str) -> None:
    """Keep a reproducer of a bad outcome (regenerated from its seed)."""
    if save_dir is None:
        return
    dest = save_dir / f"{reader.name.replace(' ', '_').replace('/', '_')}-{i}-{outcome}"
    if dest.exists():
        return
    tmp = work.parent / f"save-{i}"
    with contextlib.suppress(Exception):
        rng = np.random.default_rng([seed, rid, i])
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        reader.make(rng, tmp)
        save_dir.mkdir(parents=True, exist_ok=True)
        for p in tmp.iterdir():  # never copy special files (a FIFO would block)
            if p.is_file() and not p.is_symlink():
                dest.mkdir(exist_ok=True)
                shutil.copy2(p, dest / p.name)
    shutil.rmtree(tmp, ignore_errors=True)


def _work_root() -> str | None:
    """Inputs are written to memory (/dev/shm) when it is there: on disk, making and removing
    the files cost more than most readers take."""
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None


def run(readers: list[str] | None = None, *, seed: int = 0, n: int | dict[str, int] | None = None,
        budget: float | None = None, timeout: float = 20.0, save_dir: Path | None = None,
        log: Callable[[str], None] | None = None, shard: tuple[int, int] = (0, 1),
        on_reader: Callable[[dict[str, Tally]], None] | None = None) -> dict[str, Tally]:
    """Fuzz the chosen readers (all by default): ``n`` inputs each (or ``n[name]``), or as many
    as ``budget`` seconds allow, split by the readers' costs. ``on_reader(results so far)`` is
    called after each reader (to keep partial results of a long run)."""
    with tempfile.TemporaryDirectory(prefix="viseme-fuzz-", dir=_work_root()) as tmp:
        root = Path(tmp)
        with _quiet():
            table = build_readers(root / "seeds", readers)
        names = [r for r in (readers or list(table)) if r in table]
        unknown = set(readers or []) - set(table)
        if unknown:
            raise SystemExit(f"unknown readers {sorted(unknown)}; choose from {sorted(table)}")
        total_cost = sum(table[r].cost for r in names)
        out = {}
        for name in names:
            share = None if budget is None else budget * table[name].cost / total_cost
            count = n.get(name, 0) if isinstance(n, dict) else n
            out[name] = run_reader(table[name], reader_id(name), seed=seed, n=count,
                                   budget=share, timeout=timeout, work=root / "work" / name,
                                   save_dir=save_dir, log=log, shard=shard)
            if on_reader:
                on_reader(out)
        return out


@contextlib.contextmanager
def _quiet():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ------------------------------------------------------------------------------- results
def results_json(results: dict[str, Tally], **meta) -> dict:
    return {"meta": meta, "readers": {k: t.to_json() for k, t in results.items()}}


def merge(docs: list[dict]) -> tuple[dict[str, Tally], list[dict]]:
    """Tallies of several result files (shards, or runs split by reader) added per reader."""
    out: dict[str, Tally] = {}
    for d in docs:
        for name, t in d["readers"].items():
            out.setdefault(name, Tally()).add(Tally.from_json(t))
    return out, [d.get("meta", {}) for d in docs]


def table_markdown(results: dict[str, Tally], labels: dict[str, str] | None = None) -> str:
    order = {k: i for i, k in enumerate(KINDS)}
    results = dict(sorted(results.items(), key=lambda kv: (KINDS.get(kv[0], "") != "text",
                                                           order.get(kv[0], 99))))
    rows = ["| reader | kind | inputs | refused (one line) | read fine | unhandled exceptions | "
            "hangs | crashes | nonsense accepted |", "|---|---|---|---|---|---|---|---|---|"]
    for name, t in results.items():
        label = (labels or LABELS).get(name, name)
        kind = KINDS.get(name, "")
        def num(x: int) -> str:
            return f"{x:,}".replace(",", " ")

        rows.append(f"| {label} | {kind} | {num(t.inputs)} | {num(t.refused)} | {num(t.ok)} | "
                    f"{t.unhandled} | {t.hangs} | {t.crashes} | {t.nonsense} |")
    return "\n".join(rows)


def report(results: dict[str, Tally]) -> int:
    """Print the examples of every bad outcome; 1 if there were any."""
    bad = {n: t for n, t in results.items() if t.unhandled or t.hangs or t.crashes or t.nonsense}
    for name, t in bad.items():
        print(f"\n{name}:")
        for key, idx in sorted(t.examples.items(), key=lambda kv: -len(kv[1]))[:12]:
            print(f"  {len(idx):6d} x {key}  (e.g. input {idx[0]})")
    return 1 if bad else 0


def _run_jobs(args, argv: list[str]) -> dict:
    """``--jobs N``: N processes of this script, each a shard of every reader; merged."""
    import subprocess

    with tempfile.TemporaryDirectory(prefix="viseme-fuzz-jobs-") as tmp:
        procs, files = [], []
        for j in range(args.jobs):
            # beside --json when given: a shard's results survive the run being stopped (each
            # shard rewrites its file after every reader; --merge adds them up)
            f = (Path(f"{args.json}.shard{j}of{args.jobs}") if args.json
                 else Path(tmp) / f"shard{j}.json")
            cmd = [sys.executable, str(Path(__file__).resolve()), *_strip_jobs(argv),
                   "--shard", f"{j}/{args.jobs}", "--json", str(f), "--quiet-table"]
            procs.append(subprocess.Popen(cmd))
            files.append(f)
        codes = [p.wait() for p in procs]
        if any(c not in (0, 1) for c in codes):
            raise SystemExit(f"a fuzz job failed (exit codes {codes})")
        docs = [json.loads(f.read_text()) for f in files]
    results, metas = merge(docs)
    return results_json(results, shards=metas)


def _strip_jobs(argv: list[str]) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in ("--jobs", "--json"):
            skip = True
            continue
        if a.startswith(("--jobs=", "--json=")):
            continue
        out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readers", help="comma-separated readers (default: all)")
    ap.add_argument("--inputs", type=int, help="inputs per reader")
    ap.add_argument("--budget", type=float, help="total time budget in seconds (split by cost)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=20.0,
                    help="seconds an input may take before it counts as a hang (default 20)")
    ap.add_argument("--save-dir", type=Path, help="keep reproducers of bad outcomes here")
    ap.add_argument("--jobs", type=int, default=1,
                    help="processes sharing every reader's inputs (input i goes to i %% jobs)")
    ap.add_argument("--shard", help=argparse.SUPPRESS)  # j/k: one of the --jobs processes
    ap.add_argument("--quiet-table", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, help="also write the results to this JSON file")
    ap.add_argument("--merge", type=Path, nargs="+", metavar="RESULTS",
                    help="print the table of result files written with --json, added per reader")
    args = ap.parse_args(argv)
    if args.merge:
        results, metas = merge([json.loads(p.read_text()) for p in args.merge])
        print(table_markdown(results))
        for p, m in zip(args.merge, metas, strict=True):
            print(f"\n{p.name}: {m.get('command', '')}  [{m.get('date', '')}, load "
                  f"{m.get('load_start', '?')} -> {m.get('load_end', '?')}]")
        return report(results)
    if args.inputs is None and args.budget is None:
        args.inputs = 200
    t0, load0, date = time.time(), os.getloadavg()[0], time.strftime("%Y-%m-%d %H:%M %Z")
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if args.jobs > 1 and not args.shard:
        doc = _run_jobs(args, argv)
        results, _ = merge([doc])
    else:
        shard = (0, 1)
        if args.shard:
            j, k = (int(x) for x in args.shard.split("/"))
            shard = (j, k)
        def keep(partial: dict[str, Tally]) -> None:
            if args.json:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps(results_json(partial, partial=True,
                                                             seed=args.seed, date=date), indent=1))

        results = run(args.readers.split(",") if args.readers else None, seed=args.seed,
                      n=args.inputs, budget=args.budget, timeout=args.timeout,
                      save_dir=args.save_dir, log=log, shard=shard, on_reader=keep)
    load1 = os.getloadavg()[0]
    meta = {"command": "python benchmarks/fuzz_readers.py " + " ".join(_strip_jobs(argv)
                                                                       if args.shard else argv),
            "date": date, "seconds": round(time.time() - t0), "load_start": round(load0, 1),
            "load_end": round(load1, 1), "seed": args.seed}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results_json(results, **meta), indent=1))
    if args.quiet_table:
        return 0
    print(table_markdown(results))
    print(f"\n{sum(t.inputs for t in results.values())} inputs in {time.time() - t0:.0f} s "
          f"(seed {args.seed}, {date}, load average {load0:.1f} at the start, {load1:.1f} at "
          f"the end)")
    return report(results)


if __name__ == "__main__":
    raise SystemExit(main())
