"""A short deterministic run of the reader fuzz harness (benchmarks/fuzz_readers.py; the long
run prints the README's table). Every reader must refuse hostile input with one clear line:
no unhandled exception, hang, crash or nonsense accepted."""

from __future__ import annotations

import pytest

from tests._fuzz_harness import harness

#: inputs per reader (fewer for the readers that cost most per input)
COUNTS = {"textgrid": 80, "lab": 120, "tsv": 120, "pho": 150, "transcription": 150,
          "project": 60, "camera": 150, "recording": 40, "groundtruth": 60, "scan": 60,
          "dots": 150, "template": 15, "ict": 3, "library": 25, "audio": 50,
          "obj": 20, "ply": 30, "gltf": 25, "mesh_import": 3, "character_obj": 20,
          "markers_csv": 100, "c3d": 100, "markers_npz": 40, "manifest": 100}


@pytest.mark.slow
def test_short_fuzz_run_of_every_reader():
    from app.datasets import dataset

    fz = harness()
    # the ICT model's reader is built from the ICT data: without the data it is not fuzzed
    names = [r for r in COUNTS if r != "ict" or dataset("ict-facekit") is not None]
    results = fz.run(names, seed=2026, n=COUNTS, timeout=30.0)
    print("\n" + fz.table_markdown(results))
    assert set(results) == set(names)
    for name, t in results.items():
        assert t.inputs == COUNTS[name], name
        bad = {k: v[:3] for k, v in t.examples.items()}
        assert t.unhandled == t.hangs == t.crashes == t.nonsense == 0, (name, bad)
        assert t.refused > 0 and t.harness <= t.inputs // 10, name
