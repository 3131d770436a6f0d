"""The 30 expressions: data, fields on the built-in template and on the ICT model, tracks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.errors import InputFileError, UserError
from app.model.animation.emotions import (
    BASIC_EMOTIONS,
    EmotionTrack,
    expression_fields,
    load_emotions,
    parse_emotion_spec,
)


def test_thirty_expressions_cover_the_six_emotions():
    lib = load_emotions()
    assert len(lib.expressions) == 30
    covered = {p for e in lib.expressions.values() for p in e.emotion.split("+")}
    assert covered == set(BASIC_EMOTIONS)
    for emo in BASIC_EMOTIONS:     # several intensities of each
        levels = {e.intensity for e in lib.expressions.values() if e.emotion == emo}
        assert len(levels) >= 3
    assert sum("+" in e.emotion for e in lib.expressions.values()) >= 6


def test_fields_on_the_template_are_local_and_symmetric(template):
    fields = expression_fields(template)
    v = template.vertices
    fps = template.feature_points
    mirror = {}
    from scipy.spatial import cKDTree

    _, mirror = cKDTree(v).query(v * np.array([-1, 1, 1]))
    back = v[:, 2] < -40                                     # the back of the head stays still
    for name, f in fields.items():
        assert np.isfinite(f).all()
        mag = np.linalg.norm(f, axis=1)
        assert 0.5 < mag.max() < 15.0, name
        assert mag[back].max() < 0.05, name
        # symmetric expressions: the field at a vertex mirrors the field at its mirror image
        mf = f[mirror] * np.array([-1, 1, 1])
        assert np.percentile(np.linalg.norm(mf - f, axis=1), 99) < 0.3, name
    # joy pulls the mouth corners up and out; sadness pulls them down; surprise lifts the brows
    assert fields["joy"][fps["8.3"], 1] > 1.5 and fields["joy"][fps["8.3"], 0] > 1.0
    assert fields["sadness"][fps["8.3"], 1] < -1.0
    assert fields["surprise"][fps["4.3"], 1] > 2.0
    assert fields["anger"][fps["4.1"], 1] < -1.0
    # raising the upper lid leaves the lower lid in place
    assert fields["surprise_strong"][fps["3.3"], 1] < 0.3 < fields["surprise_strong"][fps["3.1"], 1]


def test_ict_fields_are_arkit_mixes(ict_dir):
    from app.io.library_io import ict_inputs

    template, _, rig = ict_inputs(ict_dir)
    fields = expression_fields(template, ["joy", "surprise_strong"], arkit_shapes=rig.shapes)
    smile = [n for n in ("mouthSmile_L", "mouthSmile_R") if n in rig.shapes]
    if smile:
        assert np.linalg.norm(fields["joy"], axis=1).max() > 1.0
    jaw = rig.shapes["jawOpen"]
    assert np.allclose(fields["surprise_strong"], 0.27 * jaw + sum(
        (w * rig.shapes[s] for s, w in (("browInnerUp_L", 1), ("browInnerUp_R", 1),
                                         ("browOuterUp_L", 1), ("browOuterUp_R", 1),
                                         ("eyeWide_L", 1), ("eyeWide_R", 1))
         if s in rig.shapes), np.zeros_like(jaw)))


def test_tracks_and_specs():
    tr = EmotionTrack.span("joy", 1.0, 2.5, 0.8)
    v = tr(np.array([0.0, 1.0, 1.3, 1.75, 2.5, 3.0]))
    assert v[0] == 0 and v[1] == 0 and v[2] == pytest.approx(0.8) and v[3] == pytest.approx(0.8)
    assert v[4] == 0 and v[5] == 0
    assert np.all(np.diff(tr(np.linspace(1.0, 1.3, 20))) >= 0)
    assert EmotionTrack.from_json(tr.to_json()).keys == tr.keys
    spec = parse_emotion_spec("sadness:0.5@0.2-1.4")
    assert spec.name == "sadness" and max(k[1] for k in spec.keys) == 0.5
    for bad in ("joy", "nothing@1-2", "joy@a-b", "joy@2-1", "joy@-1-2"):
        with pytest.raises(UserError):
            parse_emotion_spec(bad)


def test_broken_emotion_file_names_the_field(tmp_path):
    data = json.loads(load_emotions.__globals__["EMOTIONS_PATH"].read_text())
    data["expressions"][0]["actions"] = {"no_such_action": 1.0}
    p = tmp_path / "emotions.json"
    p.write_text(json.dumps(data))
    with pytest.raises(InputFileError, match=r"expressions\[0\].*unknown action"):
        load_emotions(p)


def test_ict_template_gets_its_arkit_shapes(ict_dir, monkeypatch, template):
    from app.io.ict import load_ict_template
    from app.io.speech_model import arkit_shapes_for

    monkeypatch.setenv("VISEME_STUDIO_DATA", str(ict_dir.parent))
    ict = load_ict_template(ict_dir / "ict_face_model_light.npz")
    shapes = arkit_shapes_for(ict)
    assert shapes is not None and {"browInnerUp_L", "mouthSmile_R", "jawOpen"} <= set(shapes)
    assert shapes["jawOpen"].shape == (ict.n_vertices, 3)
    fields = expression_fields(ict, ["surprise_strong"], arkit_shapes=shapes)
    assert np.linalg.norm(fields["surprise_strong"], axis=1).max() > 2.0
    assert arkit_shapes_for(template) is None                 # the built-in head: regional actions
