"""Speech dynamics of the reference library against the articulography calibration table
(app/model/studio/dynamics.py): every target holds with a margin on a subset of the default library;
25 frames/s samples the same motion as 100; part of the style follows the face."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.studio import dynamics as dyn
from app.model.studio.articulation import FACE_PREDICTORS, STYLE_TRAITS, articulate
from app.model.studio.library import build_library, simulate_performance, style_face_predictors

PERSONS = None                          # every speaker (styles differ most between them) ...
SENTENCE_STEP = 2                       # ... reading every 2nd sentence


@pytest.fixture(scope="module")
def library(template):
    return build_library(template, seed=0)


@pytest.fixture(scope="module")
def figs(library):
    sentences = [s.id for s in library.sentences][::SENTENCE_STEP]
    tracks = dyn.library_tracks(library, fps=100.0, persons=PERSONS, sentences=sentences)
    return dyn.figures(tracks), dyn.figures([t.decimated(4) for t in tracks])


# target -> (lowest, highest) accepted here: the table's range narrowed by a margin
MARGINS = {
    "closing_speed": (100, 185), "opening_speed": (100, 185),
    "closing_speed_outer": (100, 190), "opening_speed_outer": (100, 190),
    "opening_over_closing": (-np.inf, 1.02), "speed_p95": (-np.inf, 160),
    "outer_squash": (-np.inf, 1.7), "jaw_lip_corr": (0.33, 0.58),
    "jaw_alveolar": (-np.inf, 2.2), "protrusion": (1.1, 1.9),
    "protrusion_absent": (7.0, np.inf), "contact_missed": (-np.inf, 0.0),
    "contact_onset_error": (-np.inf, 13.0), "closure_plateau": (44, 66),
}


@pytest.mark.parametrize("key", sorted(MARGINS))
def test_target_holds_with_a_margin_at_100_fps(figs, key):
    lo, hi = MARGINS[key]
    value = figs[0].values[key]
    assert dyn.TARGET_BY_KEY[key].holds(value)
    assert lo <= value <= hi, f"{key} = {value:.2f}, wanted {lo}..{hi} ({figs[0].extra})"


def test_little_aperture_power_above_8hz_at_25_fps(figs):
    assert figs[1].values["power_8hz"] < 0.9
    assert figs[0].values["power_8hz"] < 1.0


def test_speakers_jaw_ranges_spread_as_widely_as_real(library):
    """Per-person median jaw range over the sentences (jaw only: no skin needed)."""
    medians = []
    for person in library.references:
        p = dyn.incisor_point(person.parts["lower_teeth"])
        ranges = []
        for s in library.sentences[::3]:
            t = np.arange(0, s.duration, 0.02)
            x = articulate(s.phones, t, library.table, person.style, seed=3)
            jaw = dyn.jaw_opening_mm(library.template, p, x[:, 0])
            speech = (t >= s.phones[1][1]) & (t <= s.phones[-2][2])
            ranges.append(np.ptp(jaw[speech]))
        medians.append(np.median(ranges))
    assert max(medians) - min(medians) >= 6.5, medians
    assert 3.0 < min(medians) and max(medians) < 14.0, medians


def test_25_fps_samples_the_100_fps_motion(library):
    """The articulators are simulated on one internal grid: a 25 fps take is every 4th frame
    of the 100 fps one (no separate, aliased sampling)."""
    a = simulate_performance(library, "ref02", "s01" if "s01" in library._sent else "p02",
                             fps=100.0, seed=1)
    b = simulate_performance(library, "ref02", a.sentence_id, fps=25.0, seed=1)
    n = b.n_frames
    assert np.allclose(a.actions[::4][:n], b.actions, atol=1e-9)
    assert np.allclose(a.skin[::4][:n], b.skin, atol=1e-6)


def test_lips_follow_a_second_order_response(library):
    """A step of the command: the lips move smoothly (no jump) and do not overshoot."""
    from app.model.studio.articulation import second_order_response

    u = np.zeros((200, 2))
    u[50:, :] = 1.0
    x = second_order_response(u, 500.0, np.array([0.02, 0.04]))
    assert x.max() <= 1.0 + 1e-12 and np.all(np.diff(x, axis=0) >= -1e-12)
    assert np.abs(np.diff(x, axis=0)).max() < 0.05
    # the faster articulator gets there first: 1 - (1 + t/tau) exp(-t/tau) at t = 2 tau
    k = 50 + int(0.04 * 500)
    assert x[k, 0] == pytest.approx(1 - 3 * np.exp(-2), abs=0.03)
    assert x[k, 1] < x[k, 0]


def test_bad_dynamics_block_names_the_field(tmp_path):
    import json
    from pathlib import Path

    from app.errors import InputFileError
    from app.model.studio.articulation import load_articulation_table

    good = json.loads((Path(__file__).resolve().parents[3]
                       / "resources/library/articulation.json").read_text())
    for dyn_block, match in (({"time_constant_s": {"jaww": 0.04}}, "jaww"),
                             ({"time_constant_s": {"jaw": -1}}, "time constants"),
                             ({"command_lead_by_parameter": {"lips": 1.0}}, "parameter")):
        p = tmp_path / "t.json"
        p.write_text(json.dumps(dict(good, dynamics=dict(good["dynamics"], **dyn_block))))
        with pytest.raises(InputFileError, match=match):
            load_articulation_table(p)
    bad = dict(good, phones=dict(good["phones"], P=dict(good["phones"]["P"], hold=2.0)))
    p.write_text(json.dumps(bad))
    with pytest.raises(InputFileError, match=r"phones\.P\.hold"):
        load_articulation_table(p)


def _trait_face_correlation(template, share: float) -> dict[str, float]:
    lib = build_library(template, n_faces=30, n_reference=30, seed=2, style_face_share=share)
    face = style_face_predictors(template, [p.shape for p in lib.persons])
    out = {}
    for trait in FACE_PREDICTORS:
        if trait in face[0]:
            f = [x[trait] for x in face]
            v = [getattr(p.style, trait) for p in lib.persons]
            out[trait] = float(np.corrcoef(f, v)[0, 1])
    return out


def test_part_of_the_style_follows_the_face(template):
    """Correlation of each face-linked trait with its face score over 30 persons: about
    sqrt(share) (0.71 at the default 0.5), none at share 0 (printed with -s)."""
    linked = _trait_face_correlation(template, 0.9)
    default = _trait_face_correlation(template, 0.5)
    free = _trait_face_correlation(template, 0.0)
    print("trait-face correlation at share 0.9 / 0.5 / 0:",
          {k: (round(linked[k], 2), round(default[k], 2), round(free[k], 2)) for k in linked})
    assert set(linked) == set(STYLE_TRAITS)
    for trait in linked:
        assert linked[trait] > 0.7, (trait, linked[trait])
        assert 0.4 < default[trait] < 0.92, (trait, default[trait])
        assert abs(free[trait]) < 0.45, (trait, free[trait])
    with pytest.raises(ValueError, match="share"):
        build_library(template, small=True, style_face_share=1.5)


def test_face_share_is_stored_with_the_library(template, tmp_path):
    from app.io.library_io import library_to_json, load_library, save_library

    lib = build_library(template, small=True, style_face_share=0.25)
    assert library_to_json(lib)["build"]["style_face_share"] == 0.25
    save_library(lib, tmp_path)
    back = load_library(tmp_path, template=template)
    assert back.meta["style_face_share"] == 0.25
    assert [p.style for p in back.persons] == [p.style for p in lib.persons]


def test_cli_prints_every_row(capsys):
    from app.cli import main

    assert main(["library", "dynamics", "--small", "--persons", "ref00",
                 "--sentences", "s01"]) == 0
    out = capsys.readouterr().out
    for t in dyn.TARGETS:
        assert t.label in out
    assert main(["library", "dynamics", "--small", "--persons", "nobody"]) == 2
