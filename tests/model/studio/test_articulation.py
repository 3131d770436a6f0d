"""The articulatory simulator: Cohen-Massaro curves, lip actions on the template, ground truth."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputFileError
from app.model.studio.actions import TemplateRig, lip_action_fields, mouth_measures
from app.model.studio.articulation import (
    PARAMETERS,
    Style,
    articulate,
    head_motion,
    load_articulation_table,
    make_segments,
    parameter_curves,
)
from app.model.studio.library import build_library, load_prompts, simulate_performance

REPO = Path(__file__).resolve().parents[3]
IP = {p: i for i, p in enumerate(PARAMETERS)}


@pytest.fixture(scope="module")
def library(template):
    return build_library(template, seed=0)


@pytest.fixture(scope="module")
def table():
    return load_articulation_table()


def _centres(phones, labels, lead=0.0):
    return [0.5 * (s + e) - lead for lab, s, e in phones if lab in labels]


def _frames_at(times, ts):
    return [int(np.argmin(np.abs(times - t))) for t in ts]


# ------------------------------------------------------------------------------ table and curves
def test_table_covers_every_arpabet_phone(table):
    from app.model.speech.phonemes import ARPABET

    for ph in ARPABET:
        assert ph in table.phones or ph in table.splits, ph


def test_bad_table_names_the_field(tmp_path):
    good = json.loads((REPO / "resources/library/articulation.json").read_text())
    bad = dict(good, phones=dict(good["phones"], P={"target": {"jaww": 0.1}}))
    p = tmp_path / "t.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(InputFileError, match=r"phones\.P.*jaww"):
        load_articulation_table(p)
    p.write_text("{not json")
    with pytest.raises(InputFileError, match="t.json"):
        load_articulation_table(p)


def test_strong_segments_reach_their_targets_weak_ones_take_the_context(table):
    # "a pa" and "a ha": closure reaches ~1 at /p/; /hh/ has hardly any influence on the lips
    ph = [("SIL", 0, .3), ("AA", .3, .5), ("P", .5, .58), ("AA", .58, .8), ("SIL", .8, 1.1)]
    t = np.linspace(0, 1.1, 221)
    x = articulate(ph, t, table, Style(token_jitter=0, timing_jitter_s=0))
    k = int(np.argmin(np.abs(t - (0.54 - table.bilabial_lead_s))))
    assert x[k, IP["lip_close"]] > 0.9
    vowel = int(np.argmin(np.abs(t - 0.4)))
    assert x[vowel, IP["lip_close"]] < 0.3
    assert x[vowel, IP["jaw"]] > 1.5 * x[k, IP["jaw"]]
    ph_h = [("SIL", 0, .3), ("IY", .3, .5), ("HH", .5, .58), ("IY", .58, .8), ("SIL", .8, 1.1)]
    xh = articulate(ph_h, t, table, Style(token_jitter=0, timing_jitter_s=0))
    kh = int(np.argmin(np.abs(t - 0.54)))
    assert xh[kh, IP["spread"]] > 0.7 * xh[int(np.argmin(np.abs(t - 0.4))), IP["spread"]]
    # curves are continuous: no jumps larger than a few % of the range between 5 ms samples
    assert np.abs(np.diff(x, axis=0)).max(axis=0)[IP["jaw"]] < 0.1 * np.ptp(x[:, IP["jaw"]])


def test_anticipatory_rounding(table):
    """A consonant before /uw/ is more rounded than the same consonant before /iy/."""
    t = np.linspace(0, 1.0, 201)
    st = Style(token_jitter=0, timing_jitter_s=0)

    def rounding_at_s(vowel):
        ph = [("SIL", 0, .3), ("S", .3, .42), ("T", .42, .5), (vowel, .5, .7), ("SIL", .7, 1.0)]
        x = articulate(ph, t, table, st)
        return x[int(np.argmin(np.abs(t - 0.36))), IP["round"]]

    assert rounding_at_s("UW") > rounding_at_s("IY") + 0.1


def test_style_and_token_variation(table):
    s = load_prompts()[0]
    t = np.arange(0, s.duration, 0.04)
    base = articulate(s.phones, t, table, Style(), seed=1)
    big = articulate(s.phones, t, table, Style(amplitude=1.25), seed=1)
    assert np.ptp(big[:, IP["jaw"]]) > 1.15 * np.ptp(base[:, IP["jaw"]])
    other_take = articulate(s.phones, t, table, Style(), seed=2)
    assert not np.allclose(other_take, base)
    for p in ("jaw", "round", "lip_close"):
        assert np.corrcoef(other_take[:, IP[p]], base[:, IP[p]])[0, 1] > 0.9, p
    slow = make_segments(s.phones, table, Style(speed=0.8), seed=1)
    fast = make_segments(s.phones, table, Style(speed=1.2), seed=1)
    assert np.all(fast.theta_before > slow.theta_before)
    x = parameter_curves(fast, t, table.exponent)
    assert x.shape == (t.size, len(PARAMETERS)) and np.isfinite(x).all()


def test_head_motion_is_small_smooth_and_rigid():
    t = np.arange(0, 10, 0.04)
    m = head_motion(t, np.array([0.0, -60.0, -40.0]), seed=3)
    r = m[:, :3, :3]
    assert np.allclose(np.einsum("tij,tkj->tik", r, r), np.eye(3), atol=1e-9)
    angle = np.degrees(np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert 0.3 < angle.max() < 8.0
    assert np.abs(m[:, :3, 3]).max() < 25.0          # includes the rotation about the pivot
    assert np.abs(np.diff(angle)).max() < 0.5         # degrees per frame: smooth
    assert np.array_equal(m, head_motion(t, np.array([0.0, -60.0, -40.0]), seed=3))


# ------------------------------------------------------------------------------- rig on template
def test_lip_fields_are_local_and_smooth(template):
    f = lip_action_fields(template)
    v = template.vertices
    lips = template.regions["lips"]
    far = np.linalg.norm(v - v[lips].mean(0), axis=1) > 60
    for name, d in f.items():
        mag = np.linalg.norm(d, axis=1)
        assert mag.max() > 1.0, name
        assert mag[far].max() < 0.05 * mag.max(), name


def test_lips_closed_at_bilabials_open_at_a_rounded_at_o_u_w(library, template):
    """The ground truth a reader checks in the plot, for every reference person."""
    table = library.table
    for person in library.references:
        for sent in library.sentences[:4]:
            perf = simulate_performance(library, person.id, sent.id)
            m = mouth_measures(perf.skin, template, person.shape)
            bil = _frames_at(perf.times, _centres(sent.phones, {"P", "B", "M"},
                                                  table.bilabial_lead_s))
            open_ = _frames_at(perf.times, _centres(sent.phones, {"AA", "AE"}))
            rounded = _frames_at(perf.times, _centres(sent.phones, {"UW", "W", "OW", "UH"}))
            spread = _frames_at(perf.times, _centres(sent.phones, {"IY", "IH", "EH", "AE"}))
            if bil:
                assert np.median(m["aperture"][bil]) < 0.8, (person.id, sent.id)
                assert m["aperture"][bil].max() < 2.0, (person.id, sent.id)
            if open_:
                assert m["aperture"][open_].min() > 3.0, (person.id, sent.id)
            if rounded and spread:
                assert np.median(m["width"][rounded]) < np.median(m["width"][spread]) - 2.0
            assert np.isfinite(perf.skin).all()


def test_jaw_follows_template_jaw_model(library, template):
    perf = simulate_performance(library, "ref00", library.sentences[0].id)
    k = int(np.argmax(perf.jaw_angle))
    chin = template.feature_points.get("2.10", template.feature_points.get("2.1"))
    rest = library.person("ref00").shape
    # the chin moves (mostly) as the jaw transform says
    m = template.jaw.transform(perf.jaw_angle[k])
    expected = rest[chin] @ m[:3, :3].T + m[:3, 3]
    moved = np.linalg.norm(perf.skin[k, chin] - rest[chin])
    assert moved > 3.0
    assert np.linalg.norm(perf.skin[k, chin] - expected) < 0.35 * moved
    assert 0.05 < perf.jaw_angle.max() < 0.45


def test_asymmetry_moves_one_side_more(template):
    rig = TemplateRig(template)
    x = np.zeros((1, len(PARAMETERS)))
    x[0, IP["spread"]] = 1.0
    l, r = template.feature_points["8.3"], template.feature_points["8.4"]
    v = template.vertices
    sym = rig.apply(v, x)[0]
    asym = rig.apply(v, x, asymmetry=0.3)[0]
    dl = np.linalg.norm(asym[l] - v[l]) / np.linalg.norm(sym[l] - v[l])
    dr = np.linalg.norm(asym[r] - v[r]) / np.linalg.norm(sym[r] - v[r])
    assert dl > 1.15 and dr < 0.85
    assert abs(np.linalg.norm(sym[l] - v[l]) - np.linalg.norm(sym[r] - v[r])) < 0.3


def test_performance_is_deterministic_and_labelled(library):
    s = library.sentences[1]
    a = simulate_performance(library, "ref01", s.id, seed=4)
    b = simulate_performance(library, "ref01", s.id, seed=4)
    c = simulate_performance(library, "ref01", s.id, seed=5)
    assert a.skin.tobytes() == b.skin.tobytes() and a.head_pose.tobytes() == b.head_pose.tobytes()
    assert not np.array_equal(a.skin, c.skin)
    assert a.skin.shape == (a.n_frames, library.template.n_vertices, 3)
    assert a.n_frames == int(np.floor(s.duration * 25 + 1e-9)) + 1
    assert len(a.phones) == len(a.visemes) == a.n_frames
    assert a.phones[0] == "SIL" and a.visemes[0] == "neutral"
    assert {"bilabial_widened", "bilabial_rounded"} & set(a.visemes) or "B" not in a.phones
    fr = a.frame(a.n_frames // 2, world=True)
    assert fr["skin"].shape == a.skin[0].shape and set(library.template.parts) <= set(fr)


# ------------------------------------------------------------------------------------- prompts
def test_prompts_cover_every_viseme_several_times():
    from app.model.speech.transcription import transcribe, viseme_inventory

    prompts = [s for s in load_prompts() if "default" in s.sets]
    train = [s for s in prompts if s.split == "train"]
    held = [s for s in prompts if s.split == "heldout"]
    assert len(train) >= 8 and len(held) >= 3
    assert not {s.text for s in train} & {s.text for s in held}
    for group, need in ((train, 3), (held, 1)):
        c = Counter(v.viseme for s in group for v in transcribe(s.phoneme_track()).visemes)
        missing = {v: c[v] for v in viseme_inventory() if c[v] < need}
        assert not missing, missing


def test_prompt_timings_are_the_duration_model_output():
    r = subprocess.run([sys.executable, str(REPO / "scripts/make_prompt_timings.py"), "--check"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def _lip_gap_by_x(template, skin):
    """(x of the upper inner contour sorted by x, gap to the lower contour there) on a skin."""
    iu, il = template.regions["inner_lip_upper"], template.regions["inner_lip_lower"]
    iu = np.asarray(iu)[np.argsort(template.vertices[iu, 0])]
    il = np.asarray(il)[np.argsort(template.vertices[il, 0])]
    xr = template.vertices[iu, 0]
    return xr, skin[iu, 1] - np.interp(xr, template.vertices[il, 0], skin[il, 1])


def test_rounded_lips_touch_at_the_sides_and_closed_lips_roll_in(template):
    """Rounding leaves a central opening (the sides of the lips touch); closing the lips with
    a press rolls the vermilion in (less red lip seen from the front), opening them does not."""
    rig = TemplateRig(template)
    v = template.vertices
    x = np.zeros((3, len(PARAMETERS)))
    x[:, IP["jaw"]] = 0.12
    x[0, IP["round"]], x[0, IP["protrude"]] = 1.0, 0.9         # /uw/ with an open jaw
    x[1, IP["lip_close"]], x[1, IP["lip_press"]] = 1.0, 0.7     # /p/
    skin = rig.apply(v, x)
    xr, gap = _lip_gap_by_x(template, skin[0])
    hw = 0.5 * abs(v[template.feature_points["8.3"], 0] - v[template.feature_points["8.4"], 0])
    sides = np.abs(xr) >= 0.6 * hw
    centre = np.abs(xr) <= 0.15 * hw
    assert sides.any() and centre.any()
    assert np.abs(gap[sides]).max() < 0.3 and gap[centre].min() > 3.0
    _, open_gap = _lip_gap_by_x(template, skin[2])
    assert open_gap[sides].max() > 1.0, "no side contact without rounding"
    # the pressed lips: the red lip seen from the front (outer to inner contour midpoints) is
    # shorter than at rest, and the inner contour has gone back into the mouth
    fp = template.feature_points
    for outer, inner in (("8.1", "2.2"), ("8.2", "2.3")):
        rest_h = abs(v[fp[outer], 1] - v[fp[inner], 1])
        pressed_h = abs(skin[1, fp[outer], 1] - skin[1, fp[inner], 1])
        assert pressed_h < 0.8 * rest_h, (outer, rest_h, pressed_h)
        assert skin[1, fp[inner], 2] < skin[1, fp[outer], 2] - 2.0
