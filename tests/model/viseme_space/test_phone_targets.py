"""Phoneme and phoneme-in-context targets beside the 20 visemes (issue 20)."""

from __future__ import annotations

import numpy as np

from app.model.animation.trajectory import keys_from_instances
from app.model.speech.transcription import VisemeInstance
from app.model.viseme_space.space import VisemeMap, VisemePoint
from app.model.viseme_space.targets import (
    context_key,
    instance_keys,
    neighbour_class,
    target_points,
    unit_phone,
)


def test_units_and_neighbour_classes():
    assert unit_phone("AY", "vowel_open") == "AA" and unit_phone("AY", "vowel_close_front") == "IH"
    assert unit_phone("S", "lingual_widened") == "S" and unit_phone("SIL", "neutral") is None
    assert unit_phone("AY", "bilabial_widened") is None        # not one of its parts
    assert [neighbour_class(p) for p in ("SIL", "AA", "UW", "IY", "B", "K")] == [
        "sil", "open", "round", "close", "labial", "other"]
    assert context_key("S", "SIL", "AA") == "S|sil_open"


def test_instance_keys_see_their_neighbours_and_pauses():
    inst = [VisemeInstance("neutral", 0.0, 0.1, ""), VisemeInstance("lingual_widened", 0.1, 0.2, "S"),
            VisemeInstance("vowel_open", 0.2, 0.4, "AY"),
            VisemeInstance("vowel_close_front", 0.4, 0.5, "AY"),
            VisemeInstance("bilabial_widened", 0.6, 0.7, "B")]
    keys = instance_keys(inst)
    assert keys[0] == []
    assert keys[1] == ["S|sil_open", "S"]
    assert keys[2] == ["AA|other_close", "AA"]            # its neighbour is the diphthong's IH
    assert keys[3] == ["IH|open_sil", "IH"]               # a gap after it: a pause
    assert keys[4] == ["B|sil_sil", "B"]


def test_targets_from_frames_back_off_and_are_used():
    rng = np.random.default_rng(0)
    phones = ["SIL"] * 3 + (["S"] * 3 + ["AA"] * 5) * 5 + ["SIL"] * 3
    visemes = ["neutral"] * 3 + (["lingual_widened"] * 3 + ["vowel_open"] * 5) * 5 + ["neutral"] * 3
    coords = rng.normal(size=(len(phones), 4))
    coords[np.array(phones) == "AA", 0] += 5.0
    pts = target_points(coords, phones, visemes, np.zeros(len(phones)))
    assert {"S", "AA"} <= set(pts)
    assert pts["AA"][0][0] > 4.0 and pts["S"][0][0] < 1.0
    assert "AA|other_other" in pts and "AA|other_sil" not in pts   # one token only: backed off
    # a diphthong's frames make two tokens, one per part
    ph = ["SIL", "AY", "AY", "AY", "AY", "SIL"] * 3
    vi = ["neutral"] + ["vowel_open"] * 2 + ["vowel_close_front"] * 2 + ["neutral"]
    pts = target_points(rng.normal(size=(18, 4)), ph, vi * 3, np.zeros(18))
    assert pts["AA"][3] == 3 and pts["IH"][3] == 3            # tokens
    vis = VisemeMap({"vowel_open": VisemePoint(np.zeros(4), np.eye(4), 5),
                     "lingual_widened": VisemePoint(np.ones(4), np.eye(4), 5)},
                    {"AA": VisemePoint(np.full(4, 7.0), np.eye(4), 5)})
    inst = [VisemeInstance("lingual_widened", 0.0, 0.1, "S"), VisemeInstance("vowel_open", 0.1, 0.2, "AA"),
            VisemeInstance("lingual_widened", 0.2, 0.3, "AA")]     # an animator's change of viseme
    keys = keys_from_instances(inst, vis, hold=0.0)
    assert np.allclose(keys[0].point, 1.0)                # no target for S: its viseme
    assert np.allclose(keys[1].point, 7.0)                # AA's own target
    assert np.allclose(keys[2].point, 1.0)                # the edited viseme's point
