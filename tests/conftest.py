"""Shared fixtures: third-party data (skipped with a reason when absent), temp folders."""

from __future__ import annotations

import pytest

from app.datasets import dataset


def _need(name: str):
    p = dataset(name)
    if p is None:
        pytest.skip(f"third-party data '{name}' not found (set VISEME_STUDIO_DATA or place "
                    f"../shared/data/{name} beside the checkout)")
    return p


@pytest.fixture(autouse=True)
def _autosave_dir(tmp_path, monkeypatch):
    """Every test autosaves never-saved projects into its own tmp folder, never the user's."""
    d = tmp_path / "user-autosave"
    monkeypatch.setenv("VISEME_STUDIO_AUTOSAVE_DIR", str(d))
    return d


@pytest.fixture(scope="session")
def template():
    """The built-in generic head template (shared, read-only arrays)."""
    from app.io.template_io import load_builtin_template

    return load_builtin_template()


@pytest.fixture
def ict_dir():
    """``../shared/data/ict-facekit`` or skip."""
    return _need("ict-facekit")


@pytest.fixture
def mfa_dir():
    """``../shared/data/mfa-aligned-speech`` or skip."""
    return _need("mfa-aligned-speech")


@pytest.fixture
def espeak_mbrola_dir():
    """``../shared/data/espeak-mbrola`` or skip."""
    return _need("espeak-mbrola")


@pytest.fixture
def animface_dir():
    """``../shared/data/animface-facial-mocap`` or skip."""
    return _need("animface-facial-mocap")


@pytest.fixture(scope="session")
def track_take(tmp_path_factory):
    """A 16-frame take of the small library with ground truth, rendered once per session
    (the Track stage's model and GUI tests share it; read-only)."""
    from app.cli import main

    out = tmp_path_factory.mktemp("track") / "take"
    assert main(["library", "render", "--small", "--out", str(out), "--frames", "16"]) == 0
    return out


@pytest.fixture(scope="session")
def ref01_take(tmp_path_factory):
    """16 frames of ref01 reading s01 of the small library (a second person for building
    Viseme Space from tracked takes), rendered once per session; read-only."""
    from app.cli import main

    out = tmp_path_factory.mktemp("track") / "ref01"
    assert main(["library", "render", "--small", "--person", "ref01", "--out", str(out),
                 "--frames", "16"]) == 0
    return out
