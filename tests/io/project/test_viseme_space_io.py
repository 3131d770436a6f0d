"""Viseme Space in the project: round trip through a saved project, bad arrays named."""

from __future__ import annotations

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.project.document import Project
from app.io.project.viseme_space import has_viseme_space, load_viseme_space, save_viseme_space
from tests.viseme_small import small_build


@pytest.fixture(scope="module")
def built():
    return small_build()


def _save(built, project):
    _, data, space, vis, _ = built
    save_viseme_space(project, space, vis, np.stack([d.neutral for d in data]))


def test_round_trip_through_a_saved_project(built, tmp_path):
    _, data, space, vis, _ = built
    p = Project.new("vs")
    assert not has_viseme_space(p)
    _save(built, p)
    path = p.save(tmp_path / "vs.vsproj")
    space2, vis2, neutrals = load_viseme_space(Project.load(path))
    assert np.array_equal(space2.components, space.components)
    assert np.array_equal(space2.unmixing, space.unmixing)
    assert np.array_equal(space2.pca_components, space.pca_components)
    assert space2.names == space.names
    assert space2.info["variance_explained"] == pytest.approx(space.info["variance_explained"])
    assert vis2.person_ids == vis.person_ids
    for pid in vis.person_ids:
        assert set(vis2.persons[pid]) == set(vis.persons[pid])
        for v, pt in vis.persons[pid].items():
            assert np.array_equal(vis2.persons[pid][v].mean, pt.mean)
            assert np.array_equal(vis2.persons[pid][v].cov, pt.cov)
            assert vis2.persons[pid][v].n_samples == pt.n_samples
    assert np.array_equal(neutrals, np.stack([d.neutral for d in data]))
    x = data[0].deformations[:3].astype(np.float64)
    assert np.allclose(space2.encode(x), space.encode(x))


def test_missing_and_broken_arrays_are_named(built):
    p = Project.new("vs")
    with pytest.raises(InputFileError, match="holds no Viseme Space"):
        load_viseme_space(p)
    _save(built, p)
    p.set_array("viseme_space/unmixing", np.zeros((3, 5)))
    with pytest.raises(InputFileError, match=r"viseme_space/unmixing.*shape \(3, 5\)"):
        load_viseme_space(p)
    p.delete("viseme_space/mean")
    with pytest.raises(InputFileError, match="viseme_space/mean"):
        load_viseme_space(p)


def test_value_schema_refuses_a_bad_document():
    p = Project.new("vs")
    with pytest.raises(ValueError, match="version"):
        p.set_value("viseme_space", {"version": 99})
