"""Characters: a library person as a character, any skin as a character (parts follow)."""

import numpy as np
import pytest

from app.model.face_space.character import Character, character_from_person, character_from_skin
from app.model.studio.library import build_library


@pytest.fixture(scope="module")
def lib(template):
    # 6 faces, 4 reference persons: two faces that are not references
    return build_library(template, n_faces=6, n_reference=4, texture_size=(32, 32))


def test_reference_person_has_weight_one_on_itself(lib):
    c = character_from_person(lib, "ref02")
    assert c.weights == {"ref00": 0.0, "ref01": 0.0, "ref02": 1.0, "ref03": 0.0}
    assert np.array_equal(c.template.vertices, lib.person("ref02").shape)
    assert c.template.texture.shape == (32, 32, 3)
    # parts and jaw pivots are the person's, not the template's
    p = lib.person_template("ref02")
    for n in p.parts:
        assert np.array_equal(c.template.parts[n].vertices, p.parts[n].vertices)
    assert np.allclose(c.template.jaw.pivot_left, p.jaw.pivot_left)


def test_non_reference_person_weights_sum_to_one(lib):
    c = character_from_person(lib, "face05")
    w = c.weight_vector([p.id for p in lib.references])
    assert w.sum() == pytest.approx(1.0, abs=1e-9)
    assert not np.allclose(w, np.eye(4)[np.argmax(w)])       # a real mixture


def test_skin_character_parts_follow_the_skin(lib, template):
    person = lib.person("face04")
    c = character_from_skin(lib, person.shape, "designed")
    # the warp carries the eyes close to where the person's own warp puts them
    for n in ("eyeball_l", "upper_teeth", "tongue"):
        moved = c.template.parts[n].vertices
        truth = person.parts[n]
        rest = template.parts[n].vertices
        err = np.linalg.norm(moved - truth, axis=1).mean()
        assert err < 0.25 * np.linalg.norm(rest - truth, axis=1).mean() + 0.3, n
    assert sum(c.weights.values()) == pytest.approx(1.0)
    assert c.meta["projection_rms_mm"] > 0


def test_bad_characters_are_refused(lib, template):
    with pytest.raises(ValueError, match="character name"):
        Character(name="a/b", template=template)
    with pytest.raises(ValueError, match="sum to"):
        Character(name="x", template=template, weights={"ref00": 0.5, "ref01": 0.4})
    with pytest.raises(ValueError, match="NaN"):
        Character(name="x", template=template, coefficients=np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="topology"):
        character_from_skin(lib, np.zeros((10, 3)), "x")
