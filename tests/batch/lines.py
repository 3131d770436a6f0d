"""Dialogue lines for batch tests and the batch benchmark.

:func:`dialogue_lines` writes phoneme files made from the reference library's prompt sentences,
varied (speaking rate 0.8-1.25, a sentence chosen at random, TSV / HTK lab / MBROLA pho in turn).
The tests replace the built-in speech model with :func:`tests.synthetic_speech.install_synthetic_model`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

KINDS = ("tsv", "lab", "pho")


def dialogue_lines(folder: str | Path, n: int, *, seed: int = 0) -> list[tuple[str, Path]]:
    """``n`` phoneme files in ``folder``: ``[(id, path)]`` with ids ``line0000``..."""
    from app.io.phoneme_files import write_lab, write_pho, write_table
    from app.model.speech.phonemes import Phone, PhonemeTrack
    from app.model.studio.library import load_prompts

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sentences = load_prompts()
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        s = sentences[int(rng.integers(len(sentences)))]
        rate = float(rng.uniform(0.8, 1.25))
        track = PhonemeTrack([Phone(lab, round(a / rate, 4), round(b / rate, 4))
                              for lab, a, b in s.phones], source=f"{s.id} at rate {rate:.2f}")
        kind = KINDS[i % len(KINDS)]
        path = folder / f"line{i:04d}.{kind}"
        {"tsv": write_table, "lab": write_lab, "pho": write_pho}[kind](track, path)
        out.append((f"line{i:04d}", path))
    return out
