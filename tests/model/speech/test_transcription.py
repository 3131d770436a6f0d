"""Transcription tool: inventory as data, diphthongs, lip context rule, bilabial lead, tongue."""

from __future__ import annotations

import json
import random
import time

import pytest

from app.errors import UserError
from app.model.speech.phonemes import (
    ARPABET,
    Phone,
    PhonemeTrack,
    TrackError,
    UnknownPhone,
    boundary_differences,
    expand_labels,
    to_arpabet,
)
from app.model.speech.transcription import (
    Transcription,
    phone_rules,
    tongue_phones,
    transcribe,
    viseme_inventory,
    viseme_table,
)


def track(spec, start=0.0, dur=0.1):
    """'SIL B UW T' -> contiguous phones of ``dur`` s each."""
    phones = []
    t = start
    for lab in spec.split():
        phones.append(Phone(lab, t, t + dur))
        t += dur
    return PhonemeTrack(phones)


def names(tr):
    return [v.viseme for v in tr.visemes]


# ------------------------------------------------------------------------------- inventory
def test_inventory_has_the_spec_structure():
    inv = viseme_inventory()
    rows = viseme_table()
    assert len(inv) == 20 == len(set(inv))
    kinds = [r["kind"] for r in rows]
    assert kinds.count("consonant") == 12 and kinds.count("vowel") == 7
    assert kinds.count("neutral") == 1 and "neutral" in inv
    classes = {r["class"] for r in rows if r["kind"] == "consonant"}
    assert len(classes) == 6
    for c in classes:  # every consonant class in a rounded and a widened variant
        assert f"{c}_rounded" in inv and f"{c}_widened" in inv


def test_every_internal_phone_has_a_rule_and_reaches_a_viseme():
    rules = phone_rules()
    assert set(ARPABET) | {"SIL"} == set(rules)
    inv = set(viseme_inventory())
    for ph in ARPABET:
        tr = transcribe(track(f"SIL {ph} SIL"))
        assert set(names(tr)) <= inv
    assert tongue_phones() == {"L", "N", "D", "T"}


def test_all_twenty_visemes_are_reachable():
    seen = set()
    for c in ["P", "F", "TH", "W", "SH", "T"]:
        for v in ["UW", "IY"]:
            seen |= set(names(transcribe(track(f"{v} {c}"))))
    for v in ["IY", "EH", "AE", "AA", "AO", "UW", "ER", "SIL"]:
        seen |= set(names(transcribe(track(v))))
    assert seen == set(viseme_inventory())


# ------------------------------------------------------------------------------- rules
def test_diphthong_splits_into_two_monophthongs_sharing_its_interval():
    tr = transcribe(track("AY"), bilabial_lead=0)
    assert names(tr) == ["vowel_open", "vowel_close_front"]
    a, b = tr.visemes
    assert a.start == 0 and b.end == pytest.approx(0.1) and a.end == pytest.approx(b.start)
    assert a.phoneme == b.phoneme == "AY"
    assert 0 < a.end < 0.1


def test_consonant_takes_lips_from_preceding_vowel_first():
    # T directly after UW (rounded) and directly before IY (widened): the preceding wins
    assert names(transcribe(track("UW T IY")))[1] == "lingual_rounded"
    assert names(transcribe(track("IY T UW")))[1] == "lingual_widened"


def test_consonant_without_preceding_vowel_takes_the_following_one():
    assert names(transcribe(track("SIL S UW")))[1] == "lingual_rounded"
    assert names(transcribe(track("SIL S IY")))[1] == "lingual_widened"


def test_consonant_between_consonants_takes_the_preceding_vowel():
    # UW S T R IY: T is flanked by consonants; the preceding vowel UW decides
    v = names(transcribe(track("UW S T R IY")))
    assert v[2] == "lingual_rounded"
    assert v[3] == "approximant_widened"   # R directly precedes IY: the following vowel
    v = names(transcribe(track("IY S T R UW")))
    assert v[2] == "lingual_widened"


def test_context_does_not_cross_silence_and_defaults_apply():
    # S alone between silences: no vowel in its phrase -> the class default (widened for S)
    v = names(transcribe(track("UW SIL S SIL")))
    assert v[2] == "lingual_widened"
    assert names(transcribe(track("SIL SH SIL")))[1] == "postalveolar_rounded"


def test_diphthong_context_uses_the_adjacent_monophthong():
    # AW = AA + UH: a consonant after it follows UH (rounded), not the diphthong's AA
    assert names(transcribe(track("AW T IY")))[2] == "lingual_rounded"
    # OY = AO + IY: after it, IY (widened) decides
    assert names(transcribe(track("OY T UW")))[2] == "lingual_widened"
    # before a diphthong (nothing before): its first part decides
    assert names(transcribe(track("SIL T OW")))[1] == "lingual_rounded"    # AO
    assert names(transcribe(track("SIL T AY")))[1] == "lingual_widened"    # AA
    assert names(transcribe(track("SIL T OY")))[1] == "lingual_rounded"    # AO, not IY


def test_phrase_initial_cluster_takes_the_nearest_following_vowel():
    # S has no vowel before it in its phrase and a consonant after it: UW further on decides
    v = names(transcribe(track("SIL S T UW")))
    assert v[1:3] == ["lingual_rounded", "lingual_rounded"]
    v = names(transcribe(track("SIL S T R IY")))
    assert v[1:4] == ["lingual_widened", "lingual_widened", "approximant_widened"]


def test_a_gap_is_silence_for_the_context_rule():
    # UW, then 0.2 s with no phone, then S: the gap ends the phrase, so S gets its default
    phones = [Phone("UW", 0.0, 0.1), Phone("S", 0.3, 0.4), Phone("SIL", 0.4, 0.5)]
    tr = transcribe(PhonemeTrack(phones))
    assert names(tr) == ["vowel_close_rounded", "neutral", "lingual_widened", "neutral"]
    joined = transcribe(PhonemeTrack([Phone("UW", 0.0, 0.1), Phone("S", 0.1, 0.2)]))
    assert names(joined)[1] == "lingual_rounded"


def test_silence_and_gaps_become_one_neutral():
    phones = [Phone("SIL", 0, 0.2), Phone("AA", 0.2, 0.4), Phone("SIL", 0.5, 0.6),
              Phone("SIL", 0.6, 0.7), Phone("IY", 0.7, 0.8)]
    tr = transcribe(PhonemeTrack(phones))
    assert names(tr) == ["neutral", "vowel_open", "neutral", "vowel_close_front"]
    assert tr.visemes[2].start == pytest.approx(0.4) and tr.visemes[2].end == pytest.approx(0.7)
    assert tr.visemes[2].phoneme == ""


def test_min_pause_drops_aligner_micro_gaps_only():
    phones = [Phone("SIL", 0.0, 0.2), Phone("UW", 0.2, 0.3), Phone("SIL", 0.3, 0.33),
              Phone("S", 0.33, 0.4), Phone("AA", 0.4, 0.5), Phone("SIL", 0.5, 0.7),
              Phone("T", 0.7, 0.8), Phone("SIL", 0.8, 0.82)]
    track_ = PhonemeTrack(phones)
    every = transcribe(track_, bilabial_lead=0)
    assert names(every) == ["neutral", "vowel_close_rounded", "neutral", "lingual_widened",
                            "vowel_open", "neutral", "lingual_widened", "neutral"]
    tr = transcribe(track_, bilabial_lead=0, min_pause=0.08)
    # the 30 ms gap is gone, UW holds through it and S now follows UW directly (rounded);
    # the 200 ms pause and the silences at the ends stay, however short
    assert names(tr) == ["neutral", "vowel_close_rounded", "lingual_rounded", "vowel_open",
                         "neutral", "lingual_widened", "neutral"]
    assert tr.visemes[1].end == pytest.approx(0.33) and tr.visemes[2].start == pytest.approx(0.33)
    assert tr.tongue == every.tongue                # the tongue keeps its acoustic times
    back = Transcription.from_json(json.loads(json.dumps(tr.to_json())))
    assert back.min_pause == 0.08
    with pytest.raises(UserError, match="minimum pause"):
        transcribe(track_, min_pause=-1)


def test_bilabial_starts_early_and_previous_shrinks():
    base = transcribe(track("AA B AA"), bilabial_lead=0)
    led = transcribe(track("AA B AA"), bilabial_lead=0.03)
    assert led.visemes[1].start == pytest.approx(base.visemes[1].start - 0.03)
    assert led.visemes[1].end == pytest.approx(base.visemes[1].end)
    assert led.visemes[0].end == pytest.approx(led.visemes[1].start)
    assert led.visemes[1].time < base.visemes[1].time
    # non-bilabials do not move
    assert transcribe(track("AA T AA")).visemes[1].start == pytest.approx(0.1)


def test_only_p_b_m_are_anticipated_and_they_lead_into_silence():
    for c in ("F", "V", "W", "TH", "SH"):   # labial-looking but not bilabial: no shift
        tr = transcribe(track(f"AA {c} AA"), bilabial_lead=0.03)
        assert tr.visemes[1].start == pytest.approx(0.1), c
    for c in ("P", "B", "M"):
        tr = transcribe(track(f"AA {c} AA"), bilabial_lead=0.03)
        assert tr.visemes[1].start == pytest.approx(0.07), c
    # after a pause the neutral viseme gives the time (here a gap, not a SIL phone)
    phones = [Phone("AA", 0.0, 0.1), Phone("B", 0.3, 0.4), Phone("AA", 0.4, 0.5)]
    tr = transcribe(PhonemeTrack(phones), bilabial_lead=0.04)
    assert names(tr)[:3] == ["vowel_open", "neutral", "bilabial_widened"]
    assert tr.visemes[2].start == pytest.approx(0.26)
    assert tr.visemes[1].end == pytest.approx(0.26) and tr.visemes[2].end == pytest.approx(0.4)


def test_tongue_track_stays_at_acoustic_times_when_bilabials_lead():
    tr = transcribe(track("AA N M AA"), bilabial_lead=0.04)
    n_vis = tr.visemes[1]
    assert n_vis.end == pytest.approx(0.16)         # the N viseme gave 40 ms to M
    assert tr.tongue == [(pytest.approx(0.1), pytest.approx(0.2))]   # the tongue did not


def test_bilabial_lead_is_bounded():
    # a huge lead never takes more than half of the previous unit, never goes below the start
    tr = transcribe(track("AA M", dur=0.04), bilabial_lead=0.5)
    assert tr.visemes[0].duration >= 0.02 - 1e-9
    tr = transcribe(track("M AA"), bilabial_lead=0.1)
    assert tr.visemes[0].start == 0.0
    with pytest.raises(UserError):
        transcribe(track("AA"), bilabial_lead=-0.01)


def test_output_is_sorted_contiguous_and_covers_the_track():
    rng = random.Random(3)
    labels = list(ARPABET) + ["SIL"]
    phones, t = [], 0.0
    for _ in range(400):
        d = rng.uniform(0.02, 0.2)
        phones.append(Phone(rng.choice(labels), t, t + d))
        t += d + (0.1 if rng.random() < 0.05 else 0.0)
    tr = transcribe(PhonemeTrack(phones), bilabial_lead=0.04)
    vis = tr.visemes
    assert vis[0].start == pytest.approx(0.0) and vis[-1].end == pytest.approx(t, abs=0.11)
    for a, b in zip(vis, vis[1:]):
        assert a.end == pytest.approx(b.start, abs=1e-9)
        assert a.end > a.start
        assert not (a.viseme == b.viseme == "neutral")
    for (s, e), (s2, _) in zip(tr.tongue, tr.tongue[1:]):
        assert s < e < s2 + 1e-9
    tongue_time = sum(e - s for s, e in tr.tongue)
    expected = sum(p.duration for p in phones if p.label in tongue_phones())
    assert tongue_time == pytest.approx(expected)


def test_tongue_intervals_merge_touching_phones():
    tr = transcribe(track("AA N T AA L"))
    assert tr.tongue == [(pytest.approx(0.1), pytest.approx(0.3)), (pytest.approx(0.4),
                                                                     pytest.approx(0.5))]


def test_json_round_trip_is_exact():
    tr = transcribe(track("SIL P AY N T S AO SIL"))
    back = Transcription.from_json(json.loads(json.dumps(tr.to_json())))
    assert back.visemes == tr.visemes and back.tongue == tr.tongue
    assert back.phonemes.phones == tr.phonemes.phones
    bad = tr.to_json()
    bad["visemes"][1][0] = "kiss"
    with pytest.raises(UserError, match="unknown viseme"):
        Transcription.from_json(bad)


def test_one_hour_track_transcribes_fast():
    rng = random.Random(0)
    phones, t = [], 0.0
    while t < 3600:
        d = rng.uniform(0.04, 0.16)
        phones.append(Phone(rng.choice(ARPABET), t, t + d))
        t += d
    tr0 = time.perf_counter()
    tr = transcribe(PhonemeTrack(phones))
    assert time.perf_counter() - tr0 < 3.0
    assert len(tr.visemes) >= len(phones)


# ------------------------------------------------------------------------------- track & labels
def test_track_validation_names_the_phone():
    with pytest.raises(TrackError, match="overlaps") as e:
        PhonemeTrack([Phone("AA", 0, 0.2), Phone("B", 0.1, 0.3)])
    assert e.value.index == 1
    with pytest.raises(TrackError, match="not sorted"):
        PhonemeTrack([Phone("AA", 0.5, 0.6), Phone("B", 0.1, 0.3)])
    with pytest.raises(TrackError, match="empty"):
        PhonemeTrack([])
    with pytest.raises(TrackError, match="not an internal phone"):
        PhonemeTrack([Phone("AA1", 0, 0.1)])
    with pytest.raises(TrackError, match="ends before"):
        PhonemeTrack([Phone("AA", 0.2, 0.1)])


@pytest.mark.parametrize("label,alphabet,expected", [
    ("AH0", "auto", ("AH",)), ("ey1", "auto", ("EY",)), ("sp", "auto", ("SIL",)),
    ("", "auto", ("SIL",)), ("tʲ", "ipa", ("T",)), ("ɫ", "ipa", ("L",)), ("aj", "ipa", ("AY",)),
    ("ɚ", "ipa", ("ER",)), ("ʔ", "ipa", ()), ("EL", "arpabet", ("AH", "L")),
    ("p'i:t#3", "espeak", ("P", "IY", "T", "ER")), ("dZ", "espeak", ("JH",)),
    ("p_h", "mbrola", ("P",)), ("r=", "mbrola", ("ER",)), ("{", "mbrola", ("AE",)),
    ("@U", "mbrola", ("OW",)), ("_", "mbrola", ("SIL",)),
    ("ɒ", "ipa", ("AO",)), ("Q", "mbrola", ("AO",)),     # open back rounded: rounded lips
])
def test_label_tables(label, alphabet, expected):
    assert to_arpabet(label, alphabet) == expected


def test_unknown_labels_raise():
    with pytest.raises(UnknownPhone):
        to_arpabet("QQ7", "arpabet")
    with pytest.raises(UnknownPhone):
        to_arpabet("★", "ipa")
    with pytest.raises(UnknownPhone) as e:
        expand_labels([("AA", 0, 0.1), ("XYZ", 0.1, 0.2)])
    assert e.value.index == 1


def test_expand_labels_splits_and_absorbs():
    out = expand_labels([("AA", 0, 0.1), ("ʔ", 0.1, 0.15), ("EL", 0.15, 0.35)], "auto")
    phones = [p for p, _ in out]
    assert [p.label for p in phones] == ["AA", "AH", "L"]
    assert phones[0].end == pytest.approx(0.15)           # the glottal stop's time went left
    assert phones[1].end == pytest.approx(0.25) and phones[2].end == pytest.approx(0.35)


def test_boundary_differences_measures_shifts_and_pairs_substitutions():
    ref = track("SIL DH AH K AE T SIL")
    shifted = PhonemeTrack([Phone(p.label, p.start + 0.015, p.end + 0.015) for p in ref.phones])
    m = boundary_differences(ref, shifted)
    assert m["median_abs"] == pytest.approx(0.015)
    assert m["within_20ms"] == 1.0 and m["matched"] == 5
    sub = track("SIL DH IH K AE T SIL")
    assert boundary_differences(ref, sub)["same_label"] == pytest.approx(0.8)
