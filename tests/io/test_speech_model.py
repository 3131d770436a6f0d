"""The cached speech model: save/load round trip, a broken cache file is rebuilt."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.speech_model import load_speech_model, save_speech_model
from app.model.viseme_space.space import VisemePoint, VisemeSet, VisemeSpace


def _model(n=50, d=16, seed=0):
    rng = np.random.default_rng(seed)
    space = VisemeSpace(components=rng.normal(size=(d, n, 3)), mean=rng.normal(size=(n, 3)),
                        names=tuple(f"mode {j}" for j in range(d)), info={"seed": seed})
    persons = {}
    for p in ("ref00", "ref01"):
        pts = {}
        for v in ("neutral", "vowel_open"):
            a = rng.normal(size=(d, d))
            pts[v] = VisemePoint(rng.normal(size=d), a @ a.T + np.eye(d), int(rng.integers(3, 9)))
        persons[p] = pts
    return space, VisemeSet(persons)


def test_round_trip(tmp_path):
    space, vis = _model()
    path = save_speech_model(space, vis, tmp_path / "m.npz")
    s2, v2 = load_speech_model(path)
    assert np.array_equal(s2.components, space.components) and s2.names == space.names
    assert s2.info == {"seed": 0}
    for p in vis.person_ids:
        for name, pt in vis.persons[p].items():
            q = v2.persons[p][name]
            assert np.array_equal(q.mean, pt.mean) and np.array_equal(q.cov, pt.cov)
            assert q.n_samples == pt.n_samples
    w = {"ref00": 0.25, "ref01": 0.75}
    assert np.allclose(v2.personalise(w)["vowel_open"].mean, vis.personalise(w)["vowel_open"].mean)


def test_broken_file_is_named(tmp_path):
    bad = tmp_path / "m.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputFileError, match="m.npz"):
        load_speech_model(bad)


def test_default_model_is_built_once_then_cached(tmp_path, monkeypatch):
    from app.io import speech_model
    from app.io.library_io import build_default_library
    from app.model.viseme_space import space as viseme_space

    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    calls = []

    def fake_build(library, **kw):
        calls.append(kw)
        return _model()

    monkeypatch.setattr(viseme_space, "build_viseme_space", fake_build)
    lib = build_default_library(small=True)
    a, _ = speech_model.default_speech_model(lib)
    b, _ = speech_model.default_speech_model(lib)
    assert len(calls) == 1 and calls[0]["sentences"] == "train"
    assert np.array_equal(a.components, b.components)
    (cached,) = (tmp_path / "cache").glob("speech-model-dots-*.npz")
    cached.write_bytes(b"broken")                 # a broken cache file is rebuilt, not fatal
    speech_model.default_speech_model(lib)
    assert len(calls) == 2
