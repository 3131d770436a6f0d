"""Track stage on a short simulated take: detection, assignment, tracking, 3D, gaps, markers."""

from __future__ import annotations

import numpy as np
import pytest

from app.capture.frames import open_source
from app.capture.gaps import fill_gaps, find_gaps
from app.capture.pipeline import run_tracking
from app.capture.track import FILLED, TRACKED, TrackerSettings
from app.capture.track_eval import evaluate_2d, evaluate_3d
from app.errors import InputFileError, UserError
from app.io.markers import MarkerSet, read_c3d, read_csv, write_c3d, write_csv
from app.io.template_io import load_builtin_template


@pytest.fixture(scope="session")
def take(track_take):
    return track_take


@pytest.fixture(scope="session")
def result(take):
    return run_tracking(open_source(take), template=load_builtin_template())


def test_assignment_and_tracking_accuracy(take, result):
    gt = open_source(take).groundtruth
    a = result.assignment
    assert a.n_assigned >= 100
    err0 = np.linalg.norm(a.positions - gt.dots_2d[0], axis=1)
    assert np.nanmedian(err0) < 0.5 and np.nanmax(err0) < 4.0
    e2 = evaluate_2d(result.tracks, gt.dots_2d, gt.dots_visible)
    assert e2["median_px"] < 0.5
    assert e2["visible_tracked_share"] > 0.8
    e3 = evaluate_3d(result.points_cam, gt.dots_3d, gt.dots_visible)
    assert e3["median_mm"] < 1.0 and e3["lifted_share"] > 0.85


def test_head_motion_removed(take, result):
    gt = open_source(take).groundtruth
    for t in range(0, result.tracks.n_frames, 5):
        rel = gt.head_to_camera[t] @ np.linalg.inv(gt.head_to_camera[0])
        c = (np.trace(rel[:3, :3].T @ result.head_motion[t][:3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(c, -1, 1))) < 1.0


def test_neighbours_help_reacquire(take):
    src = open_source(take)
    on = run_tracking(src, template=load_builtin_template(),
                      settings=TrackerSettings(neighbours=True), fill=None)
    off = run_tracking(src, template=load_builtin_template(),
                       settings=TrackerSettings(neighbours=False), fill=None)
    assert (off.tracks.flags == 2).sum() == 0
    assert (on.tracks.flags == 0).mean() <= (off.tracks.flags == 0).mean()


def test_gap_filling_methods_on_smooth_motion():
    T, K = 60, 8
    t = np.arange(T)[:, None, None]
    base = np.random.default_rng(0).normal(size=(1, K, 3)) * 20
    pts = base + np.concatenate([np.sin(t / 6.0) * 5, np.cos(t / 9.0) * 3, t * 0.1], axis=2)
    valid = np.ones((T, K), bool)
    valid[20:45, 3] = False
    assert find_gaps(valid) == [(3, 20, 44)]
    errs = {}
    for m in ("linear", "spline", "relational"):
        out, filled = fill_gaps(pts, valid, m)
        assert filled[20:45, 3].all() and filled.sum() == 25
        errs[m] = np.abs(out[20:45, 3] - pts[20:45, 3]).max()
    assert errs["relational"] < 1e-6            # rigid common motion: exact
    assert errs["spline"] < errs["linear"]


def test_markers_round_trip(tmp_path, result):
    ms = MarkerSet(list(result.names), result.points_cam, result.tracks.flags, 25.0)
    assert (ms.flags == TRACKED).any()
    for write, read, name in ((write_c3d, read_c3d, "m.c3d"), (write_csv, read_csv, "m.csv")):
        p = write(ms, tmp_path / name)
        back = read(p)
        assert back.labels == ms.labels
        np.testing.assert_array_equal(back.flags, ms.flags)
        np.testing.assert_array_equal(np.isnan(back.points), np.isnan(ms.points))
        tol = 1e-3 if name.endswith("c3d") else 0.0
        np.testing.assert_allclose(back.points, ms.points, atol=tol, equal_nan=True)
        assert abs(back.rate - 25.0) < 1e-6
    if (ms.flags == FILLED).any():
        assert (read_c3d(tmp_path / "m.c3d").flags == FILLED).any()


def test_bad_inputs(tmp_path):
    with pytest.raises(InputFileError, match="no such C3D"):
        read_c3d(tmp_path / "none.c3d")
    (tmp_path / "bad.c3d").write_bytes(b"not a c3d file at all" * 10)
    with pytest.raises(InputFileError):
        read_c3d(tmp_path / "bad.c3d")
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InputFileError, match="header"):
        read_csv(tmp_path / "bad.csv")
    (tmp_path / "v.mp4").write_bytes(b"\0" * 100)
    with pytest.raises(InputFileError, match="cannot open"):
        open_source(tmp_path / "v.mp4")
    from app.capture.dot_detect import Detections, assign_dots
    with pytest.raises(UserError, match="frame 7: only 2 dots"):
        assign_dots(Detections(np.zeros((2, 2)), np.zeros(2), np.zeros(2)),
                    np.random.default_rng(0).normal(size=(116, 2)), frame=7)


def test_cli_track(take, tmp_path, capsys):
    from app.cli import main

    out = tmp_path / "m.c3d"
    assert main(["track", str(take), "--out", str(out), "--frames", "10"]) == 0
    text = capsys.readouterr().out
    assert "vs ground truth" in text and "identity swaps" in text
    assert read_c3d(out).n_frames == 10
    assert main(["track", str(take), "--out", str(tmp_path / "m.txt")]) == 2


def test_cli_fill_gaps_round_trip(tmp_path, capsys):
    from app.cli import main

    T, K = 40, 6
    rng = np.random.default_rng(1)
    t = np.arange(T)[:, None, None]
    pts = rng.normal(size=(1, K, 3)) * 30 + np.concatenate(
        [np.sin(t / 5.0) * 4, t * 0.2, np.cos(t / 7.0) * 2], axis=2)
    flags = np.ones((T, K), np.uint8)
    flags[10:22, 2] = 0
    pts_gap = pts.copy()
    pts_gap[10:22, 2] = np.nan
    write_c3d(MarkerSet([f"m{i}" for i in range(K)], pts_gap, flags, 100.0), tmp_path / "in.c3d")
    assert main(["fill-gaps", str(tmp_path / "in.c3d"), "--out", str(tmp_path / "o.csv")]) == 0
    assert "12 samples filled" in capsys.readouterr().out
    back = read_csv(tmp_path / "o.csv")
    assert (back.flags[10:22, 2] == FILLED).all() and (back.flags[:10] == TRACKED).all()
    np.testing.assert_allclose(back.points[10:22, 2], pts[10:22, 2], atol=1e-3)   # rigid: exact
    assert main(["fill-gaps", str(tmp_path / "none.c3d"), "--out", str(tmp_path / "o.c3d")]) == 2


def test_fill_gaps_on_real_animface(animface_dir, tmp_path, capsys):
    from app.cli import main

    out = tmp_path / "jaw.c3d"
    assert main(["fill-gaps", str(animface_dir / "JawMoCap.npz"), "--out", str(out)]) == 0
    back = read_c3d(out)
    assert back.n_frames == 1590 and len(back.labels) == 41


def test_video_source_reads_lazily(tmp_path):
    import cv2

    p = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    if not w.isOpened():
        pytest.skip("OpenCV has no MJPG writer here")
    for i in range(12):
        img = np.full((48, 64, 3), 20 * i, np.uint8)
        w.write(img)
    w.release()
    src = open_source(p)
    assert src.n_frames == 12 and src.size == (64, 48) and abs(src.fps - 25.0) < 1e-6
    assert abs(int(src.gray(7).mean()) - 140) <= 3            # seek forward
    assert abs(int(src.gray(2).mean()) - 40) <= 3             # and back
    with pytest.raises(IndexError):
        src.gray(12)
