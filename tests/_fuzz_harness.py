"""Import ``benchmarks/fuzz_readers.py`` (not a package) for the tests that use its seeds."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "fuzz_readers.py"


def harness():
    """The fuzz harness module (imported once)."""
    mod = sys.modules.get("fuzz_readers")
    if mod is None:
        spec = importlib.util.spec_from_file_location("fuzz_readers", _PATH)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["fuzz_readers"] = mod
        spec.loader.exec_module(mod)
    return mod
