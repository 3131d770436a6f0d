"""Dialogue lines for batch tests and the batch benchmark, and a fast speech model for tests.

:func:`dialogue_lines` writes phoneme files made from the reference library's prompt sentences,
varied (speaking rate 0.8-1.25, a sentence chosen at random, TSV / HTK lab / MBROLA pho in turn).
:func:`install_fake_model` replaces the built-in library, speech model and default face by the
synthetic ones of :mod:`tests.synthetic_speech` (milliseconds instead of a cached build), for a
test process and for the batch client it starts in a subprocess.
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


def install_fake_model(put=setattr) -> None:
    """Make ``app.io.speech_model`` give the synthetic speech model on the built-in template
    (what ``tests/cli/test_cli_animate.py`` uses), the small library and a plain default face.
    ``put``: ``setattr``, or a test's ``monkeypatch.setattr`` to undo it afterwards."""
    from app.io import speech_model
    from app.io.library_io import build_default_library
    from app.io.template_io import load_builtin_template
    from app.model.face_space.character import Character
    from tests.synthetic_speech import synthetic_speech

    template = load_builtin_template()
    space, vis = synthetic_speech(template)

    class _Set:
        def personalise(self, weights):
            return vis

    small = build_default_library(small=True)
    refs = [p.id for p in small.references]
    face = Character("default", template, weights={r: 1.0 / len(refs) for r in refs})
    put(speech_model, "default_speech_model",
        lambda library=None, progress=None, **kw: (space, _Set()))
    put(speech_model, "default_library", lambda: small)
    put(speech_model, "default_character", lambda library=None: face)
