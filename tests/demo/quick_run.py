"""One ``demo --quick`` run per test session, shared by the demo tests and the GUI test that
opens its project (the only slow run the demo tests make)."""

from __future__ import annotations

import time
from pathlib import Path

_RUN: dict = {}


def quick_demo(tmp_path_factory) -> tuple[Path, dict, float]:
    """(output folder, run summary, wall seconds) of the session's quick demo."""
    if "out" not in _RUN:
        from app.cli.main import main

        out = tmp_path_factory.mktemp("demo-quick") / "out"
        t0 = time.perf_counter()
        rc = main(["demo", "--quick", "--out", str(out)])
        assert rc == 0
        import json

        _RUN.update(out=out, seconds=time.perf_counter() - t0,
                    summary=json.loads((out / "run.json").read_text()))
    return _RUN["out"], _RUN["summary"], _RUN["seconds"]
