"""The inner-lip correction of the dot warp (issue 20): the warped open-vowel aperture reaches the
true skin's, pressed lips are no longer warped through each other, and no reference person is
corrected with its own ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from app.io.library_io import build_default_library
from app.model.viseme_space.lip_model import LipTrainer
from app.model.viseme_space.training import (
    WarpErrors,
    library_lip_corrections,
    library_training_data,
    open_aperture_ratio,
    person_dot_layout,
)


@pytest.fixture(scope="module")
def lib():
    return build_default_library(small=True)


def _apertures(lib, inner_lips: bool):
    """Per person: (mean warped / mean true aperture on AA, mean warped aperture on the frames
    of P B M whose true lips are closed); and the pooled AA ratio."""
    fp = lib.template.feature_points
    we = WarpErrors(mouth=(fp["2.2"], fp["2.3"]))
    data = library_training_data(lib, warp_errors=we, inner_lips=inner_lips)
    warped, true = we.apertures()
    out, start = {}, 0
    for pf in data:
        sl = slice(start, start + pf.n_frames)
        start += pf.n_frames
        ph = np.asarray(pf.phones)
        aa = ph == "AA"
        closed = np.isin(ph, ["P", "B", "M"]) & (true[sl] < 0.5)
        out[pf.person_id] = (warped[sl][aa].mean() / true[sl][aa].mean(),
                             warped[sl][closed].mean())
    return out, open_aperture_ratio(data, we), we.summary()


def test_open_vowel_aperture_reaches_the_true_skin(lib):
    """The plain RBF warp continues the outer lips' motion onto the inner lip: its AA aperture
    is 0.54-0.90x the truth's on the small library (median 0.85) and pressed lips pass 3-7 mm
    through each other. With the correction (each person's fitted on the other three): median
    0.97, closed lips within a millimetre of contact."""
    before, pooled_before, err_before = _apertures(lib, inner_lips=False)
    after, pooled_after, err_after = _apertures(lib, inner_lips=True)
    ratio_b = np.median([r for r, _ in before.values()])
    ratio_a = np.median([r for r, _ in after.values()])
    assert ratio_b < 0.9                                  # the warp before: it loses aperture
    assert ratio_a >= 0.95, {k: round(v[0], 3) for k, v in after.items()}
    assert min(r for r, _ in after.values()) > 0.8
    assert pooled_after > pooled_before + 0.1
    assert np.mean([c for _, c in before.values()]) < -3.0     # lips through each other
    assert np.mean([c for _, c in after.values()]) > -1.0
    # and the warp's errors against the true skin fall, on the lips most
    assert err_after["lips_mean_mm"] < 0.5 * err_before["lips_mean_mm"]
    assert err_after["face_mean_mm"] < err_before["face_mean_mm"]


def test_a_person_is_never_corrected_with_its_own_ground_truth(lib):
    refs = [p.id for p in lib.references]
    layouts = {pid: person_dot_layout(lib, pid) for pid in refs}
    corr = library_lip_corrections(lib, layouts)
    for pid in refs:
        assert corr[pid] is not None
        assert pid not in corr[pid].persons and len(corr[pid].persons) == len(refs) - 1
    # an actor who is no reference person learns from all of them
    other = LipTrainer(lib.template, {"actor": layouts[refs[0]]})
    for sim in library_training_data(lib, persons=refs[:2], source="skin"):
        other.add(sim.person_id, sim.neutral, sim.neutral + sim.deformations)
    assert other.corrections()["actor"].persons == tuple(refs[:2])


def test_the_correction_is_zero_at_rest_and_linear(lib):
    pid = lib.references[0].id
    corr = library_lip_corrections(lib, {pid: person_dot_layout(lib, pid)})[pid]
    n = lib.template.n_vertices
    rng = np.random.default_rng(0)
    d = rng.normal(0, 1, (2, n, 3))
    assert np.abs(corr.apply(np.zeros((1, n, 3)))).max() == 0.0
    np.testing.assert_allclose(corr.correction(d[0] + 2 * d[1]),
                               corr.correction(d[0]) + 2 * corr.correction(d[1]), atol=1e-9)
    # only the lips and the mouth cavity move
    moved = np.flatnonzero(np.abs(corr.apply(d[:1]) - d[:1]).max(axis=(0, 2)) > 0)
    assert set(moved) <= set(corr.targets.tolist())
