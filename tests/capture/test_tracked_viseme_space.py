"""Viseme Space from tracked takes: the tracked source against the ground-truth dots, the
lost-sample rule, bad marker files and ``viseme-space build --takes``."""

from __future__ import annotations

import numpy as np
import pytest

from app.cli import main
from app.errors import InputFileError, UserError
from app.io.library_io import build_default_library
from app.io.markers import MarkerSet, write_c3d
from app.io.takes import ground_truth_take, load_take
from app.model.viseme_space.tracked import PREDICTED, TakeDots, tracked_person_frames
from app.model.viseme_space.training import WarpErrors, library_training_data, person_dot_layout


@pytest.fixture(scope="session")
def lib():
    return build_default_library(small=True)


@pytest.fixture(scope="session")
def tracked(track_take):
    """The shared 16-frame take of ref00 reading s01, tracked once."""
    return load_take(track_take, person="ref00")


def _frames(lib, take, **rule):
    we = WarpErrors()
    reps: list = []
    pf = tracked_person_frames("ref00", lib.template, lib.person("ref00").shape,
                               person_dot_layout(lib, "ref00"), [take], warp_errors=we,
                               reports=reps, **rule)
    return pf, we.summary(), reps[0]


def test_ground_truth_take_matches_the_library_dot_path(lib, track_take):
    """The camera-frame true dots through the takes path give the library's own dot warp (with
    the same inner-lip correction, fitted on the other reference persons)."""
    from app.model.viseme_space.training import library_lip_corrections

    corr = library_lip_corrections(lib, {"ref00": person_dot_layout(lib, "ref00")})["ref00"]
    pf, _, rep = _frames(lib, ground_truth_take(track_take), outlier_mm=None,
                         lip_correction=corr)
    ref = library_training_data(lib, persons=["ref00", "ref01"], sentences=["s01"])[0]
    assert rep.kept == 16 and rep.lost_share == 0
    assert np.abs(pf.deformations - ref.deformations[:16]).max() < 0.01     # mm
    assert pf.visemes == ref.visemes[:16]


def test_tracked_take_reproduces_the_ground_truth_warp(lib, track_take, tracked):
    gt_pf, gt_err, _ = _frames(lib, ground_truth_take(track_take))
    pf, err, rep = _frames(lib, tracked)
    assert rep.kept >= 14 and rep.frames == 16
    assert 0 < rep.lost_share < 0.25
    # the tracked warp against the true skin, and against the ground-truth-dot warp
    # (this take: face 0.48 / 0.28 mm, lips 2.05 / 1.14 mm, lip vertex error 5.7 / 3.6 mm;
    # head motion left in the dots would be tens of mm)
    assert err["face_mean_mm"] < gt_err["face_mean_mm"] + 0.4
    assert err["lips_mean_mm"] < gt_err["lips_mean_mm"] + 1.5
    assert err["lip_vertex_error_mm"] < gt_err["lip_vertex_error_mm"] + 3.5
    keep = [i for i in range(16) if i not in rep.dropped]
    lips = lib.template.regions["lips"]
    diff = np.linalg.norm(pf.deformations - gt_pf.deformations[keep], axis=-1)
    assert diff[:, lips].mean() < 1.5


def test_lost_samples_rule(lib, tracked):
    # predicted samples are lost by default: counting them leaves fewer dots out
    _, _, rep = _frames(lib, tracked)
    _, _, rep_p = _frames(lib, tracked, use_predicted=True)
    if (tracked.flags == PREDICTED).any():
        assert rep_p.lost_share < rep.lost_share
    # a slip (one lip dot 8 mm off in one frame) is left out of that frame
    pts = tracked.points.copy()
    k = tracked.labels.index("lips_05")
    pts[5, k, 1] += 8.0
    flags = tracked.flags.copy()
    flags[5, k] = 1
    slipped = TakeDots(tracked.name, tracked.labels, pts, flags, tracked.visemes,
                       truth_skin=tracked.truth_skin)
    _, _, rep_s = _frames(lib, slipped)
    assert rep_s.slips >= rep.slips + 1
    # a frame with most dots lost is dropped, not warped
    flags[7, :80] = 0
    _, _, rep_d = _frames(lib, TakeDots(tracked.name, tracked.labels, pts, flags,
                                        tracked.visemes))
    assert 7 in rep_d.dropped and 7 not in rep_s.dropped


def test_marker_file_with_wrong_labels_is_refused_naming_it(lib, tmp_path, tracked, track_take):
    labels = list(tracked.labels)
    labels[3] = "LeftCheek"
    bad = write_c3d(MarkerSet(labels, tracked.points, tracked.flags, 25.0), tmp_path / "bad.c3d")
    take = load_take(bad, phones=track_take, person="ref00")
    with pytest.raises(InputFileError) as err:
        _frames(lib, take)
    msg = str(err.value)
    assert "bad.c3d" in msg and "do not match the dot layout" in msg and "LeftCheek" in msg


def _errors(capsys) -> list[str]:
    """The error lines on stderr (progress lines aside)."""
    return [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]


def test_build_takes_cli_errors_name_the_file(tmp_path, tracked, track_take, capsys):
    good = write_c3d(MarkerSet(tracked.labels, tracked.points, tracked.flags, 25.0),
                     tmp_path / "ref00_s01.c3d")
    # a marker file without phonemes
    assert main(["viseme-space", "build", "--small", "--takes", f"ref00={good}",
                 f"ref01={good}"]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and "ref00_s01.c3d" in err[0] and "phonemes" in err[0]
    # too few frames
    short = write_c3d(MarkerSet(tracked.labels, tracked.points[:3], tracked.flags[:3], 25.0),
                      tmp_path / "short.c3d")
    assert main(["viseme-space", "build", "--small", "--takes", f"ref00={short}",
                 f"ref01={good}", "--phones", str(track_take), str(track_take)]) == 2
    err = _errors(capsys)
    assert len(err) == 1 and "short.c3d" in err[0] and "3 frames" in err[0]
    # a person who is not in the library
    assert main(["viseme-space", "build", "--small", "--takes", f"nobody={good}",
                 f"ref01={good}", "--phones", str(track_take), str(track_take)]) == 2
    assert "nobody is neither" in capsys.readouterr().err


def test_build_from_tracked_takes_into_a_project(tmp_path, track_take, tracked, ref01_take,
                                                capsys):
    """Three persons (two of the library, one --actor) from recordings tracked on the fly and
    C3D / CSV files -> a stored space."""
    from app.io.project.document import Project
    from app.io.project.viseme_space import has_viseme_space, load_viseme_space
    from app.model.head.dot_layout import save_dot_layout

    lib = build_default_library(small=True)
    c3d = write_c3d(MarkerSet(tracked.labels, tracked.points, tracked.flags, 25.0),
                    tmp_path / "t.c3d")
    assert main(["track", str(ref01_take), "--out", str(tmp_path / "r1.csv")]) == 0
    # an actor outside the library: ref00's neutral face as an OBJ and its dot layout
    obj = tmp_path / "actor.obj"
    obj.write_text("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in
                           lib.person("ref00").shape))
    save_dot_layout(person_dot_layout(lib, "ref00"), tmp_path / "dots.json")
    proj = tmp_path / "v.vsproj"
    # each 16-frame take read four times (128 frames, of which frames with most lip dots hidden
    # are dropped: still enough for 16 modes)
    takes = [str(track_take), f"actor1={c3d}", str(ref01_take), f"ref01={tmp_path / 'r1.csv'}"]
    phones = ["-", str(track_take), "-", str(ref01_take)]
    assert main(["viseme-space", "build", "--small", "--no-heldout", "--project", str(proj),
                 "--takes", *takes, *takes, "--phones", *phones, *phones,
                 "--actor", f"actor1={obj},{tmp_path / 'dots.json'}"]) == 0
    out = capsys.readouterr().out
    assert "3 persons x 8 tracked takes" in out and "dot warp vs ground-truth skin" in out
    space, vis, neutrals = load_viseme_space(Project.load(proj))
    assert has_viseme_space(Project.load(proj))
    assert space.info["source"] == "tracked" and len(space.info["takes"]) == 8
    assert vis.person_ids == ["ref00", "actor1", "ref01"] and neutrals.shape[0] == 3
    assert np.allclose(neutrals[1], lib.person("ref00").shape, atol=1e-5)


def test_takes_of_one_person_are_refused(tmp_path, tracked, track_take):
    from app.io.takes import takes_training_data

    lib = build_default_library(small=True)
    c3d = write_c3d(MarkerSet(tracked.labels, tracked.points, tracked.flags, 25.0),
                    tmp_path / "t.c3d")
    with pytest.raises(UserError, match="at least 2 persons"):
        takes_training_data([("ref00", c3d, track_take)],
                            lambda p: (lib.person(p).shape, person_dot_layout(lib, p)),
                            lib.template)


def test_head_frame_markers_give_the_same_frames(lib, tmp_path, track_take, tracked):
    """``track --head-frame`` writes the dots in another rigid frame: the build fits the head
    motion again, so the frames are the same as from the camera-frame markers."""
    out = tmp_path / "head.c3d"
    assert main(["track", str(track_take), "--head-frame", "--out", str(out)]) == 0
    head = load_take(out, phones=track_take, person="ref00")
    a, _, rep_a = _frames(lib, tracked)
    b, _, rep_b = _frames(lib, head)
    assert rep_a.dropped == rep_b.dropped
    assert np.abs(a.deformations - b.deformations).max() < 0.05        # mm (C3D is float32)


def test_frame_visemes_from_a_phoneme_file_match_the_library_labels(lib, tmp_path):
    """A take's TextGrid gives the frames the same visemes as the library's own labelling."""
    from app.io.phoneme_files import write_textgrid
    from app.io.takes import take_visemes
    from app.model.studio.library import simulate_performance

    perf = simulate_performance(lib, "ref00", "s01")
    tg = write_textgrid(lib.sentence("s01").phoneme_track(), tmp_path / "s01.TextGrid")
    assert take_visemes(tg, "take", perf.n_frames, perf.fps) == list(perf.visemes)
    assert take_visemes(tg, "take", 10, perf.fps, start=20) == list(perf.visemes[20:30])
    with pytest.raises(InputFileError, match="the phonemes end at"):
        take_visemes(tg, "take", 400, perf.fps)
