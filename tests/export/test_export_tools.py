"""Exported GLBs checked by the real tools: the Khronos glTF-Validator (npm, installed by
scripts/setup.sh into .tools/) and Blender (the ``bpy`` module in its own environment,
installed by ``VISEME_STUDIO_BLENDER=1 bash scripts/setup.sh``; the test skips without it).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from app.export import export_clip
from app.io.audio import write_wav
from app.model.animation.clip import AnimationClip
from app.model.studio.synthetic_clip import synthetic_clip

REPO = Path(__file__).resolve().parents[2]
VALIDATOR = REPO / ".tools" / "gltf-validator" / "node_modules" / "gltf-validator"


def _bpy_python() -> Path | None:
    env = os.environ.get("VISEME_STUDIO_BPY_PYTHON")
    p = Path(env) if env else REPO / ".tools" / "bpy-venv" / "bin" / "python"
    return p if p.is_file() else None


@pytest.fixture(scope="module")
def glbs(template, tmp_path_factory):
    """A modes GLB (with signed weights and audio longer than the frames) and a baked one."""
    folder = tmp_path_factory.mktemp("glb")
    wav = write_wav(folder / "voice.wav", 0.2 * np.sin(np.arange(9600) / 5.0), 16000)  # 0.6 s
    c = synthetic_clip(template, seconds=0.48, fps=25, seed=5, audio=wav)
    w = c.weights.copy()
    w[:, 3] = 1.8 * np.sin(np.linspace(0, 5, c.n_frames))
    c = AnimationClip(c.character, c.times, c.fps, c.target_names, c.target_deltas, w,
                      c.jaw_angle, c.tongue, audio=wav, meta=c.meta)
    return c, export_clip(c, folder / "modes.glb"), export_clip(c, folder / "baked.glb",
                                                                baked=True)


@pytest.mark.skipif(shutil.which("node") is None or not VALIDATOR.is_dir(),
                    reason="Khronos glTF-Validator not installed (run scripts/setup.sh: needs "
                           "node and npm)")
def test_gltf_validator_reports_no_errors(glbs):
    _, modes, baked = glbs
    out = subprocess.run(["node", str(REPO / "scripts" / "gltf_validate.js"), str(modes),
                          str(baked)], capture_output=True, text=True, timeout=120)
    assert out.returncode in (0, 1), out.stderr
    reports = json.loads(out.stdout)
    for rep in reports:
        issues = rep["issues"]
        assert issues["numErrors"] == 0, (rep["file"], issues["messages"][:5])
        assert issues["numWarnings"] == 0, (rep["file"], issues["messages"][:5])
        assert rep["info"]["animationCount"] == 1 and rep["info"]["hasMorphTargets"]
        assert rep["info"]["hasTextures"]
    assert out.returncode == 0


@pytest.mark.skipif(_bpy_python() is None,
                    reason="Blender's bpy module not installed (VISEME_STUDIO_BLENDER=1 bash "
                           "scripts/setup.sh, or set VISEME_STUDIO_BPY_PYTHON)")
@pytest.mark.parametrize("layout", ["modes", "baked"])
def test_blender_imports_and_plays_the_glb(template, glbs, tmp_path, layout):
    clip, modes, baked = glbs
    glb = modes if layout == "modes" else baked
    frames = [0, 5, clip.n_frames - 1]
    expect = {"frames": np.array(frames), "skin__used": np.unique(template.triangles())}
    for name in ("skin", "lower_teeth", "tongue", "upper_teeth"):
        expect[name] = np.stack([clip.frame(i)[name] for i in frames])
    np.savez(tmp_path / "expect.npz", **expect)
    out = subprocess.run([str(_bpy_python()), str(REPO / "scripts" / "blender_check_glb.py"),
                          str(glb), "--fps", str(clip.fps), "--expect",
                          str(tmp_path / "expect.npz")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(s for s in out.stdout.splitlines() if s.startswith("RESULT "))
    res = json.loads(line[len("RESULT "):])
    skin = res["objects"]["skin"]
    assert skin["shape_keys_animated"]
    if layout == "modes":
        assert set(clip.target_names) <= set(skin["shape_keys"])
    else:
        assert skin["shape_keys"][1] == "frame_00000"
        assert len(skin["shape_keys"]) == clip.n_frames + 1          # + Basis
    assert res["objects"]["lower_teeth"]["parent"] == "jaw"
    assert res["objects"]["jaw"]["animated"]
    # the animation runs from the first frame to the end of the audio (0.6 s at 25 fps = 15)
    (start, end), = {tuple(a["frame_range"]) for a in res["actions"].values()}
    assert start == pytest.approx(0.0) and end == pytest.approx(15.0, abs=0.01)
    # Blender's evaluated geometry is the clip's, frame by frame (mm)
    for name, err in res["max_error_mm"].items():
        assert err < 0.01, (name, err)
