"""The demo's stage cache: each stage's output in its own folder under ``DIR/stages``, named by
the stage and a hash of its inputs.

A stage runs in a temporary folder (``.<name>-<key>.part-<pid>``) and becomes visible with one
``os.replace`` of the whole folder once it is complete, with ``done.json`` (the figures and the
time it took) inside. So Ctrl+C or a crash at any moment leaves either no folder for the stage or a
complete one: a rerun reuses the complete ones and runs the rest (leftover ``.part`` folders are
removed first). A stage that raises is reported as :class:`StageFailed`, naming the stage and the
input it was working on.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from app.errors import Cancelled, UserError

#: The repository root, for hashing the source of the code a stage calls.
ROOT = Path(__file__).resolve().parents[2]


class StageFailed(UserError):
    """A demo stage failed: names the stage, its input and the underlying problem."""

    def __init__(self, stage: str, what: str, err: BaseException):
        self.stage, self.what, self.err = stage, what, err
        text = str(err) or type(err).__name__
        super().__init__(f"demo stage '{stage}' failed on {what}: {type(err).__name__}: {text}")


def code_digest(paths: tuple[str, ...]) -> str:
    """sha1 of the files (repository-relative paths, or folders: every file in them but byte
    code) a stage depends on: its source and data such as ``resources/animation``."""
    h = hashlib.sha1()
    for rel in paths:
        p = ROOT / rel
        files = sorted(f for f in p.rglob("*") if f.is_file() and "__pycache__" not in f.parts
                       and f.suffix != ".pyc") if p.is_dir() else [p]
        for f in files:
            if f.exists():
                h.update(str(f.relative_to(ROOT)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def input_key(inputs: dict, code: tuple[str, ...] = ()) -> str:
    """16 hex digits of the stage's inputs (JSON, sorted keys) and the source of its code."""
    h = hashlib.sha1(json.dumps(inputs, sort_keys=True, default=str).encode())
    h.update(code_digest(code).encode())
    return h.hexdigest()[:16]


@dataclass
class StageRecord:
    """What one stage did in this run: its name, folder, seconds, whether it was reused."""

    name: str
    folder: Path
    seconds: float
    reused: bool
    what: str
    figures: dict = field(default_factory=dict)


class StageCache:
    """Runs stages into ``root`` (``DIR/stages``) and remembers what each did in ``records``."""

    def __init__(self, root: str | Path, *, log: Callable[[str], None] | None = None):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.records: list[StageRecord] = []
        self.log = log or (lambda _m: None)
        for leftover in self.root.glob(".*.part-*"):     # an interrupted earlier run
            shutil.rmtree(leftover, ignore_errors=True)

    def folder(self, name: str, inputs: dict, code: tuple[str, ...] = ()) -> Path:
        return self.root / f"{name}-{input_key(inputs, code)}"

    def run(self, name: str, what: str, inputs: dict, fn: Callable[[Path], dict | None], *,
            code: tuple[str, ...] = (), quiet: bool = False) -> StageRecord:
        """The stage's folder, made by ``fn(tmp_folder) -> figures`` unless it is already done.

        ``what`` names the stage's input in messages; ``inputs`` (JSON-able) and the source of
        ``code`` make the key. The figures ``fn`` returns are kept in ``done.json``.
        """
        final = self.folder(name, inputs, code)
        done = final / "done.json"
        if done.exists():
            doc = json.loads(done.read_text(encoding="utf-8"))
            rec = StageRecord(name, final, float(doc.get("seconds", 0.0)), True, what,
                              doc.get("figures") or {})
            self.records.append(rec)
            if not quiet:
                self.log(f"{name}: reused ({what}; took {rec.seconds:.1f} s when it ran)")
            return rec
        if final.exists():                                # no done.json: not ours, or broken
            shutil.rmtree(final)
        tmp = self.root / f".{final.name}.part-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        t0 = time.perf_counter()
        try:
            figures = fn(tmp) or {}
            seconds = time.perf_counter() - t0
            doc = {"stage": name, "what": what, "inputs": inputs, "seconds": round(seconds, 3),
                   "figures": figures, "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
            (tmp / "done.json").write_text(json.dumps(doc, indent=1, default=_jsonable) + "\n",
                                           encoding="utf-8")
            try:
                os.replace(tmp, final)
            except OSError:
                if not done.exists():          # not another run finishing the same stage
                    raise
                shutil.rmtree(tmp, ignore_errors=True)   # another run made it first: use that
        except (KeyboardInterrupt, Cancelled):
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        except StageFailed:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        except Exception as err:
            shutil.rmtree(tmp, ignore_errors=True)
            raise StageFailed(name, what, err) from err
        figures = json.loads((final / "done.json").read_text(encoding="utf-8"))["figures"]
        rec = StageRecord(name, final, seconds, False, what, figures)
        self.records.append(rec)
        if not quiet:
            self.log(f"{name}: {seconds:.1f} s ({what})")
        return rec


def _jsonable(x):
    """numpy scalars and arrays in figures -> plain JSON."""
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON: {type(x).__name__}")
