"""Face Space: PCA of the population, attribute sliders, decoding to characters, bad input."""

import numpy as np
import pytest

from app.errors import UserError
from app.model.face_space.space import build_face_space, population_from_library
from app.model.studio.library import build_library


@pytest.fixture(scope="module")
def lib(template):
    return build_library(template, n_faces=10, n_reference=4, texture_size=(32, 32))


@pytest.fixture(scope="module")
def pop(lib):
    return population_from_library(lib, texture_size=32)


@pytest.fixture(scope="module")
def space(pop):
    return build_face_space(pop)


def test_population_faces_decode_exactly(space, lib):
    assert space.n_shape == 9 and space.n_texture == 9
    for pid in ("ref01", "face09"):
        cs, ct = space.person_coefficients(pid)
        assert np.abs(space.skin(cs) - lib.person(pid).shape).max() < 1e-6
        blocks = space.shape_parts(cs)
        assert np.abs(blocks["eyeball_l"] - lib.person(pid).parts["eyeball_l"]).max() < 1e-6
        img = space.texture_image(ct)
        assert img.shape == (32, 32, 3) and img.dtype == np.uint8
    s = space.summary()
    assert 1 <= s["shape_components_98"] <= 9
    assert np.all(np.diff(space.shape.explained) <= 1e-12)


def test_reference_person_projects_onto_itself(space):
    cs, ct = space.person_coefficients("ref02")
    c = space.character("r2", cs, ct)
    assert c.weights["ref02"] == pytest.approx(1.0, abs=1e-9)
    assert max(abs(w) for k, w in c.weights.items() if k != "ref02") < 1e-9


def test_attributes_move_independently(space):
    cs = np.zeros(space.n_shape)
    age0 = space.attribute_value("age", cs)
    g0 = space.attribute_value("gender", cs)
    moved = space.with_attribute(cs, "gender", g0 + 0.5)
    assert space.attribute_value("gender", moved) == pytest.approx(g0 + 0.5)
    assert space.attribute_value("age", moved) == pytest.approx(age0, abs=1e-9)
    assert space.attribute_value("roundness", moved) == pytest.approx(
        space.attribute_value("roundness", cs), abs=1e-9)
    older = space.with_attribute(cs, "age", age0 + 20.0)
    assert space.attribute_value("gender", older) == pytest.approx(g0, abs=1e-9)
    # the head really changes, and more for 20 years than for none
    d = np.linalg.norm(space.skin(older) - space.skin(cs), axis=1)
    assert d.max() > 0.5
    # male faces of the population are larger than female ones: so is the gender direction
    male = space.with_attribute(cs, "gender", 1.0)
    female = space.with_attribute(cs, "gender", 0.0)
    size = [np.ptp(space.skin(c)[:, 1]) for c in (female, male)]
    assert size[1] > size[0]
    # the texture has its own attributes
    ct = space.with_attribute(np.zeros(space.n_texture), "age", 70.0, texture=True)
    assert space.attribute_value("age", ct, texture=True) == pytest.approx(70.0)


def test_designed_face_is_a_valid_character(space, lib):
    cs, ct = space.random(seed=3, scale=0.5)   # inside the grey-level range: no clipping
    c = space.character("designed", cs, ct)
    c.template.validate()
    assert sum(c.weights.values()) == pytest.approx(1.0)
    assert c.coefficients.size == space.n_shape + space.n_texture
    # encoding the character gives its coefficients back
    cs2, ct2 = space.encode(c.template)
    assert np.allclose(cs2, cs, atol=1e-6)
    assert np.allclose(ct2, ct, atol=0.05)       # texture rounded to grey levels
    # a skin-only face (parts off the space) is encoded from its skin alone
    from app.model.face_space.character import template_with_skin
    t = template_with_skin(lib.template, space.skin(cs))
    assert np.allclose(space.encode(t)[0], cs, atol=1e-6)


def test_bad_input_is_named(pop, space, template):
    with pytest.raises(UserError, match="20 components requested, but 10 faces give at most 9"):
        build_face_space(pop, n_components=20)
    bad = pop.subset(list(range(pop.n_faces)))
    bad.labels["age"] = bad.labels["age"].copy()
    bad.labels["age"][[3, 5]] = np.nan
    with pytest.raises(UserError, match=r"2 face\(s\) have no 'age' label \(ref03, face05\)"):
        build_face_space(bad)
    with pytest.raises(UserError, match="NaN"):
        space.skin(np.full(space.n_shape, np.nan))
    with pytest.raises(UserError, match="another topology"):
        from dataclasses import replace
        small = replace(template, vertices=template.vertices[:100])
        space.encode(small)


def test_live_preview_matches_the_exact_decoding(space):
    cs, _ = space.random(seed=5)
    live, exact = space.live_blocks(cs), space.shape_parts(cs)
    assert live.keys() == exact.keys()
    for k in exact:
        assert live[k].dtype == np.float32
        assert np.abs(live[k] - exact[k]).max() < 1e-3, k


@pytest.fixture(scope="module")
def space40(template):
    """The built-in population's 40 faces (32 px textures: the shapes are what matter)."""
    lib = build_library(template, n_faces=40, n_reference=10, texture_size=(32, 32))
    return lib, build_face_space(population_from_library(lib, texture_size=32))


def test_age_sweep_is_the_change_the_population_has(space40):
    """Issue 25 item 15: moving age from the youngest to the oldest face of the population
    moves the head as much as the population's own faces differ with age: against the mean of
    the oldest third minus the youngest third (scaled to the same span of years) and against
    the age fields the population was generated with."""
    from app.model.studio import population as popmod

    lib, space = space40
    ages = np.array([p.age for p in lib.persons])
    lo, hi = space.label_range("age")
    assert (lo, hi) == (ages.min(), ages.max())
    assert hi - lo > 45                                # adults, about 20 to 75
    sweep = space.attribute_sweep("age")
    cs = np.zeros(space.n_shape)
    np.testing.assert_allclose(sweep, space.attribute_sweep("age", lo, hi, cs + 0.7), atol=1e-9)
    skins = np.stack([space.skin(c) for c in space.coefficients])
    young, old = ages <= np.quantile(ages, 1 / 3), ages >= np.quantile(ages, 2 / 3)
    data = ((skins[old].mean(axis=0) - skins[young].mean(axis=0))
            * (hi - lo) / (ages[old].mean() - ages[young].mean()))

    def rms(d):
        return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))

    cos = np.sum(sweep * data) / (np.linalg.norm(sweep) * np.linalg.norm(data))
    assert cos > 0.9
    assert 0.75 < rms(sweep) / rms(data) < 1.25
    vec = np.array([popmod.AGE.get(n, 0.0) for n in popmod.FIELD_NAMES])
    truth = np.einsum("f,fnd->nd", vec, lib.shape_model.basis) * (hi - lo) / 20.0
    assert 0.8 < rms(sweep) / rms(truth) < 1.25
    assert np.linalg.norm(sweep, axis=1).max() > 8.0   # jowls, nose and lips move by mm
