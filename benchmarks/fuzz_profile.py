"""Where the fuzz harness spends its time per input, reader by reader, in one process (no
worker, no IPC): clearing the work folder, making (mutating and writing) the input, reading it,
checking the result. Prints inputs per second and milliseconds per stage::

    python benchmarks/fuzz_profile.py --readers textgrid,template,ict --inputs 200
    TMPDIR=/dev/shm python benchmarks/fuzz_profile.py ...     # work folder in memory
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import fuzz_readers as fz  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readers", required=True, help="comma-separated readers")
    ap.add_argument("--inputs", type=int, default=200)
    args = ap.parse_args(argv)
    names = args.readers.split(",")
    root = Path(tempfile.mkdtemp(prefix="viseme-fuzz-profile-"))
    with fz._quiet():
        table = fz.build_readers(root / "seeds", names)
    print(f"work folder in {root} (load average {os.getloadavg()[0]:.1f})")
    for name in names:
        r = table[name]
        work = root / "work"
        spent = np.zeros(4)
        for i in range(args.inputs):
            rng = np.random.default_rng([0, fz.reader_id(name), i])
            t0 = time.perf_counter()
            fz._clear(work)
            t1 = time.perf_counter()
            target = r.make(rng, work)
            t2 = time.perf_counter()
            try:
                result, ok = r.read(target), True
            except Exception:
                result, ok = None, False
            t3 = time.perf_counter()
            if ok:
                try:
                    r.check(result, target)
                except Exception:
                    pass
            t4 = time.perf_counter()
            spent += (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
        ms = 1e3 * spent / args.inputs
        print(f"{name:16s} {args.inputs / spent.sum():7.1f} inputs/s   clear {ms[0]:.2f} ms  "
              f"make {ms[1]:.2f} ms  read {ms[2]:.2f} ms  check {ms[3]:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
