"""Characters stored in the project: round trip through a saved project, validation on load."""

import numpy as np
import pytest

from app.errors import InputFileError, UserError
from app.io.project.characters import list_characters, load_character, save_character
from app.io.project.document import Project
from app.model.face_space.character import character_from_person
from app.model.studio.library import build_library


@pytest.fixture(scope="module")
def lib(template):
    return build_library(template, n_faces=5, n_reference=4, texture_size=(32, 32))


def test_round_trip_through_a_saved_project(lib, template, tmp_path):
    proj = Project.new("chars")
    c = character_from_person(lib, "face04", name="Anna")
    c.coefficients = np.arange(5.0)
    save_character(proj, c)
    save_character(proj, character_from_person(lib, "ref01"))
    path = proj.save(tmp_path / "p.vsproj")
    back = Project.load(path)
    assert list_characters(back) == ["Anna", "ref01"]
    d = load_character(back, "Anna", template)
    assert d.weights == pytest.approx(c.weights)
    assert np.array_equal(d.template.vertices, c.template.vertices)
    assert np.array_equal(d.template.texture, c.template.texture)
    assert np.array_equal(d.coefficients, np.arange(5.0))
    for n, part in c.template.parts.items():
        assert np.array_equal(d.template.parts[n].vertices, part.vertices)
    assert np.allclose(d.template.jaw.pivot_right, c.template.jaw.pivot_right)
    assert d.template.faces is template.faces or np.array_equal(d.template.faces, template.faces)
    d.template.validate()


def test_load_names_the_character_and_field(lib, template):
    proj = Project.new("bad")
    save_character(proj, character_from_person(lib, "ref00", name="Bo"))
    with pytest.raises(UserError, match="no character 'Nobody'.*Bo"):
        load_character(proj, "Nobody", template)
    skin = np.array(proj.get_array("characters/Bo/skin"))
    skin[7, 1] = np.nan
    proj.set_array("characters/Bo/skin", skin)
    with pytest.raises(InputFileError, match="character 'Bo': field 'skin'.*NaN"):
        load_character(proj, "Bo", template)
    proj.set_array("characters/Bo/skin", np.zeros((11, 3)))
    with pytest.raises(InputFileError, match="field 'skin'.*shape"):
        load_character(proj, "Bo", template)
    meta = proj.get_value("characters/Bo/meta")
    meta["template"]["n_vertices"] = 26719
    proj.set_value("characters/Bo/meta", meta)
    with pytest.raises(InputFileError, match="another topology"):
        load_character(proj, "Bo", template)
    # the schema refuses weights that do not sum to one when they are set
    meta["weights"] = {"ref00": 0.7}
    with pytest.raises(ValueError, match="sum to 0.7"):
        proj.set_value("characters/Bo/meta", meta)
