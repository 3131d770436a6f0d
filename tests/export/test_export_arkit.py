"""ARKit-52 weights CSV (Live Link Face layout) for a character on the ICT Face Model topology."""

from __future__ import annotations

import numpy as np
import pytest

from app.export import export_clip
from app.export.arkit import (
    LIVE_LINK_BLENDSHAPES,
    LIVE_LINK_HEADER,
    arkit_weights,
    ict_names_for,
    live_link_timecode,
)
from app.model.animation.clip import AnimationClip
from app.model.studio.synthetic_clip import synthetic_clip


@pytest.fixture(scope="module")
def ict(tmp_path_factory):
    from app.datasets import dataset

    d = dataset("ict-facekit")
    if d is None:
        pytest.skip("third-party data 'ict-facekit' not found (set VISEME_STUDIO_DATA)")
    from app.io.ict import load_ict_expressions, load_ict_template

    npz = d / "ict_face_model_light.npz"
    names, deltas, _ = load_ict_expressions(npz)
    return npz, load_ict_template(npz), names, deltas


def test_name_mapping():
    assert len(LIVE_LINK_BLENDSHAPES) == 52 and len(LIVE_LINK_HEADER) == 63
    assert ict_names_for("EyeBlinkLeft") == ("eyeBlink_L",)
    assert ict_names_for("MouthLeft") == ("mouthLeft",)
    assert ict_names_for("JawRight") == ("jawRight",)
    assert ict_names_for("BrowInnerUp") == ("browInnerUp_L", "browInnerUp_R")
    assert ict_names_for("MouthSmileRight") == ("mouthSmile_R",)


def test_timecode():
    assert live_link_timecode(0.0, 30) == "00:00:00:00.000"
    assert live_link_timecode(1.5, 30) == "00:00:01:15.000"
    assert live_link_timecode(3725.02, 25) == "01:02:05:00.500"


def test_recovers_known_arkit_weights(ict, tmp_path):
    npz, tmpl, names, deltas = ict
    used = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "mouthFunnel", "eyeBlink_L",
            "mouthPucker", "mouthPress_R"]
    rng = np.random.default_rng(4)
    n = 12
    w = np.clip(rng.uniform(-0.3, 1.0, (n, len(used))), 0, 1)
    clip = AnimationClip(tmpl, np.arange(n) / 30.0, 30.0, used,
                         deltas[[names.index(u) for u in used]], w, np.zeros(n),
                         np.zeros((n, 2)))
    path = export_clip(clip, tmp_path / "take.arkit.csv", ict_model=npz)
    lines = path.read_text().splitlines()
    assert lines[0].split(",") == list(LIVE_LINK_HEADER)
    assert len(lines) == n + 1
    row = lines[2].split(",")
    assert row[0] == "00:00:00:01.000" and row[1] == "61" and len(row) == 63
    data = np.array([r.split(",")[2:2 + 52] for r in lines[1:]], float)
    assert data.min() >= 0.0 and data.max() <= 1.0
    cols = ["JawOpen", "MouthSmileLeft", "MouthSmileRight", "MouthFunnel", "EyeBlinkLeft",
            "MouthPucker", "MouthPressRight"]
    got = data[:, [LIVE_LINK_BLENDSHAPES.index(c) for c in cols]]
    assert np.abs(got - w).max() < 1e-4
    others = np.delete(data, [LIVE_LINK_BLENDSHAPES.index(c) for c in cols], axis=1)
    assert np.abs(others).max() < 1e-4
    assert "-0.000000" not in path.read_text()


def test_other_deformations_are_approximated(ict):
    """Lip actions made on the ICT skin (not ICT shapes): explained in large part, with the
    jaw and lip shapes doing the work."""
    npz, tmpl, _, _ = ict
    clip = synthetic_clip(tmpl, seconds=2.0, fps=25, seed=0)
    w, resid = arkit_weights(clip, npz)
    moved = clip.skins() - tmpl.vertices
    rms = np.sqrt(np.mean(np.sum(moved ** 2, axis=2), axis=1))
    explained = 1.0 - np.sum(resid ** 2) / np.sum(rms ** 2)
    print(f"\nARKit fit of template-style lip actions on the ICT head: {100 * explained:.1f} % "
          f"of the squared deformation explained; residual {resid.mean():.2f} mm RMS per "
          f"vertex against {rms.mean():.2f} mm of motion")
    assert explained > 0.85
    assert w[:, LIVE_LINK_BLENDSHAPES.index("JawOpen")].max() > 0.2
    assert w[:, LIVE_LINK_BLENDSHAPES.index("TongueOut")].max() == 0.0
