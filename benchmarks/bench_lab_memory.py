"""Peak memory and time of reading a large valid HTK ``.lab`` (default 50 MB).

The file is made from the prompt sentences' phones (20-60 ms each, 100 ns units) and read in a
fresh process, so that the peak resident set size is the reader's own::

    python benchmarks/bench_lab_memory.py --mb 50
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_CHILD = """
import resource, sys, time
from app.io.phoneme_files import read_phonemes
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
track = read_phonemes(sys.argv[1])
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(f"{len(track.phones)} phones in {dt:.1f} s, peak RSS {peak / 1024:.0f} MB "
      f"({base / 1024:.0f} MB before reading)")
"""


def make_lab(path: Path, megabytes: float) -> int:
    """Write an HTK label file of about ``megabytes`` MB; returns its line count."""
    sys.path.insert(0, str(REPO))
    from app.model.studio.library import load_prompts

    labels = [p.label for s in load_prompts() for p in s.phoneme_track().phones]
    target = int(megabytes * 1e6)
    t, k, size = 0, 0, 0
    with open(path, "w", encoding="utf-8") as fh:
        while size < target:
            d = 200_000 + (k * 7919) % 400_000            # 20-60 ms
            line = f"{t} {t + d} {labels[k % len(labels)]}\n"
            fh.write(line)
            t, k, size = t + d, k + 1, size + len(line)
    return k


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mb", type=float, default=50.0, help="size of the file (MB)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        lab = Path(tmp) / "big.lab"
        lines = make_lab(lab, args.mb)
        print(f"{lab.stat().st_size / 1e6:.1f} MB, {lines} lines")
        env = dict(os.environ, PYTHONPATH=str(REPO))
        out = subprocess.run([sys.executable, "-c", _CHILD, str(lab)], env=env, cwd=REPO,
                             capture_output=True, text=True)
        print(out.stdout.strip() or out.stderr.strip().splitlines()[-1])
    print(f"load average {os.getloadavg()[0]:.1f}")
    return out.returncode


if __name__ == "__main__":
    raise SystemExit(main())
