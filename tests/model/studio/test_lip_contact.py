"""Pressed lips (p b m) on the built-in template: the contact flattens a few millimetres of red
lip next to the lip line and turns them into the contact; no lip vertex travels implausibly far
(app/model/studio/actions.py, ``LipRoll.displacement``)."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.studio import actions
from app.model.studio.library import performance_parameters

BILABIAL = {"P", "B", "M"}
MAX_MM = 9.0      # the largest displacement any lip vertex may have (see docs/library.md)
P95_MM = 5.5      # ... and its 95th percentile over the lip vertices of the bilabial frames


@pytest.fixture(scope="module")
def small_library():
    from app.io.library_io import build_default_library

    return build_default_library(small=True)


def _lip_vertices(template, rig) -> np.ndarray:
    regions = [np.asarray(template.regions[r]) for r in
               ("lips", "upper_lip", "lower_lip", "inner_lip_upper", "inner_lip_lower")
               if r in template.regions]
    return np.unique(np.concatenate(regions + [rig._roll.index]))


def _bilabial_frames(sentence, times: np.ndarray) -> np.ndarray:
    keep = np.zeros(times.size, bool)
    for label, start, end in sentence.phones:
        if label.upper().rstrip("012") in BILABIAL:
            keep |= (times >= start) & (times < end)
    return keep


def _press_displacements(library, monkeypatch) -> tuple[np.ndarray, np.ndarray]:
    """(lip-vertex displacement by the press, mm, pooled; the contact activations) over every
    bilabial frame of every reference person and sentence: the skin with the contact against
    the same frames with the press roll switched off (closure, jaw and lip actions unchanged)."""
    rig, t = library.rig, library.template
    lips = _lip_vertices(t, rig)
    pooled, acts = [], []
    for person in library.references:
        for sentence in library.sentences:
            times, params, _ = performance_parameters(library, person.id, sentence.id)
            b = _bilabial_frames(sentence, times)
            if not b.any():
                continue
            pressed = rig.apply(person.shape, params[b], asymmetry=person.style.asymmetry,
                                vertices=lips)
            with monkeypatch.context() as m:
                m.setattr(actions, "CONTACT_ROLL", 0.0)
                m.setattr(actions, "PRESS_ROLL_GAIN", 0.0)
                assert not actions.lip_roll_amounts(params[b])[0].any()
                loose = rig.apply(person.shape, params[b], asymmetry=person.style.asymmetry,
                                  vertices=lips)
            pooled.append(np.linalg.norm(pressed - loose, axis=2).ravel())
            acts.append(actions.lip_roll_amounts(params[b])[0])
    return np.concatenate(pooled), np.concatenate(acts)


def test_pressed_lips_move_no_vertex_implausibly_far(small_library, monkeypatch):
    """Real pressed lips flatten a few mm of red lip into the contact; the contact does not
    reach centimetres into the mouth. Over the bilabial frames of the small library the press
    moves every lip vertex (lining included) less than ``MAX_MM`` and 95 % of them less than
    ``P95_MM``, and it does press (the firmest frames move the lip line several mm)."""
    d, act = _press_displacements(small_library, monkeypatch)
    assert act.max() > 0.9, "some p b m should press firmly"
    assert d.max() < MAX_MM, f"a lip vertex moved {d.max():.1f} mm"
    assert np.percentile(d, 95) < P95_MM, f"95th percentile {np.percentile(d, 95):.1f} mm"
    assert d.max() > 3.0, "the press should turn the lip-line strip into the contact"


def test_contact_reach_is_bounded_and_keeps_the_outer_lip(small_library):
    """The strip flattened into the contact is at most ``CONTACT_MAX_MM`` (and a share of the
    lip's height) long; the outer lip contour does not move with it."""
    roll = small_library.rig._roll
    for upper in (True, False):
        h = roll.tallest(upper)
        r = roll.contact_reach(np.array([0.0, 0.5, 1.0, 3.0]), h, upper)
        assert r[0] == 0 and np.all(np.diff(r) >= 0)
        assert r[-1] <= min(actions.CONTACT_MAX_MM, max(actions.CONTACT_SHARE) * h) + 1e-9
    params = np.zeros((1, len(actions.PARAMETERS)))
    params[0, actions._P["lip_close"]] = 1.0
    params[0, actions._P["lip_press"]] = 1.0
    disp = roll.displacement(params)[0, roll.index]                      # (n_l, 3)
    h = roll.height
    border = np.abs(roll.dist - h) < 1e-6
    line = (roll.dist == 0)
    assert np.abs(disp[border]).max() < 1e-6
    # the lip line goes straight back into the contact by the reach, no further
    reach = np.minimum(roll.contact_reach(1.0, h, roll.upper), 0.9 * h)
    assert np.allclose(disp[line, 2], -reach[line])
    assert np.abs(disp[line, :2]).max() < 1e-9
