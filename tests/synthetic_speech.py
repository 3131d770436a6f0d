"""A small synthetic speech model on the built-in template for engine and CLI tests: Viseme
Space modes made of the jaw and the lip actions, and visemes for all 20 names, so the engine is
tested independently of how Viseme Space is learned."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from app.model.speech.transcription import viseme_inventory


def synthetic_speech(template):
    """(space, {viseme: point}) with ``space.components`` (16, n, 3): jaw (0.2 rad per unit),
    round, spread left/right, protrude; the rest zero."""
    from app.model.animation.emotions import action_field, load_emotions
    from app.model.studio.actions import lip_action_fields

    fields = lip_action_fields(template)
    jaw = action_field(template, load_emotions().actions["jaw_drop"]) / 0.12 * 0.2
    modes = [jaw] + [fields[k] for k in ("round", "spread_l", "spread_r", "protrude")]
    comp = np.zeros((16, template.n_vertices, 3))
    comp[:len(modes)] = modes
    space = SimpleNamespace(components=comp, mean=np.zeros((template.n_vertices, 3)),
                            names=tuple(f"m{j}" for j in range(16)), n_vertices=template.n_vertices)
    rng = np.random.default_rng(0)
    vis = {}
    for name in viseme_inventory():
        mean = np.zeros(16)
        mean[0] = 0.0 if name == "neutral" else (0.3 if "bilabial" in name else rng.uniform(0.5, 1.5))
        mean[1] = 0.8 if "rounded" in name else 0.0
        mean[2:4] = 0.5 if "widened" in name else 0.0
        cov = np.eye(16) * (0.02 if "bilabial" in name or "vowel" in name else 0.3)
        vis[name] = SimpleNamespace(mean=mean, cov=cov, n_samples=10)
    return space, vis


def install_synthetic_model(put=setattr) -> None:
    """Make ``app.io.speech_model`` give the synthetic speech model on the built-in template
    (milliseconds instead of a cached build), the small library and a plain default face; for a
    test process, a benchmark, or a batch client a test starts in a subprocess.
    ``put``: ``setattr``, or a test's ``monkeypatch.setattr`` to undo it afterwards."""
    from app.io import speech_model
    from app.io.library_io import build_default_library
    from app.io.template_io import load_builtin_template
    from app.model.face_space.character import Character

    template = load_builtin_template()
    space, vis = synthetic_speech(template)

    class _Set:
        def personalise(self, weights):
            return vis

    small = build_default_library(small=True)
    refs = [p.id for p in small.references]
    put(speech_model, "default_speech_model",
        lambda library=None, progress=None, **kw: (space, _Set()))
    put(speech_model, "default_library", lambda: small)
    put(speech_model, "default_character", lambda library=None: Character(
        "default", template, weights={r: 1.0 / len(refs) for r in refs}))
