"""Recording folders: camera model, writer/reader round trip, determinism and clear errors."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from app.capture.camera import CameraIntrinsics
from app.capture.recording import (
    GroundTruth,
    RecordingWriter,
    load_groundtruth,
    open_recording,
    save_groundtruth,
)
from app.errors import InputFileError

W, H, T, K, N = 48, 32, 3, 5, 7


def _camera(dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> CameraIntrinsics:
    return CameraIntrinsics.looking_at_face(np.array([0.0, 10.0, 90.0]), 600.0, width=W,
                                            height=H, focal_px=60.0, distortion=dist)


def _gt(seed=0) -> GroundTruth:
    rng = np.random.default_rng(seed)
    return GroundTruth(
        times=np.arange(T) / 25.0, vertices=rng.normal(size=(T, N, 3)).astype(np.float32),
        neutral_vertices=rng.normal(size=(N, 3)).astype(np.float32),
        head_to_camera=np.tile(np.eye(4), (T, 1, 1)), jaw_angle=rng.random(T),
        dots_3d=rng.normal(size=(T, K, 3)).astype(np.float32),
        dots_2d=rng.random((T, K, 2)).astype(np.float32) * 30,
        dots_visible=rng.random((T, K)) > 0.3,
        dots_visible_fraction=rng.random((T, K)).astype(np.float32),
        dot_names=np.array([f"d{i:03d}" for i in range(K)]),
        dot_triangles=np.arange(K), dot_bary=np.full((K, 3), 1 / 3),
        phones=np.array(["sil", "M", "AA"]), visemes=np.array(["neutral", "bilabial_w", "a"]),
        light_gain=np.ones(T, dtype=np.float32), blur_px=np.zeros(T, dtype=np.float32),
        meta={"person": "p00", "seed": seed})


def _write(out, seed=0, with_gt=True):
    rng = np.random.default_rng(seed)
    cam = _camera()
    with RecordingWriter(out, cam, fps=25, meta={"subject": "test"}) as w:
        for i in range(T):
            rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            depth = rng.uniform(500, 700, (H, W))
            depth[0, :5] = np.nan
            w.write_frame(i, rgb, depth)
        if with_gt:
            w.set_groundtruth(_gt(seed))
    return out


# --------------------------------------------------------------------------------------- camera
def test_camera_faces_target_and_projects_back():
    cam = _camera()
    target = cam.to_camera(np.array([0.0, 10.0, 90.0]))
    assert np.allclose(target, [0, 0, 600])
    assert np.allclose(cam.project(target), [cam.cx, cam.cy])
    # the person's left (+x) appears on the viewer's right, up appears up (smaller row)
    left = cam.project(cam.to_camera(np.array([20.0, 10.0, 90.0])))
    up = cam.project(cam.to_camera(np.array([0.0, 30.0, 90.0])))
    assert left[0] > cam.cx and up[1] < cam.cy


@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.12, 0.05, 0.001, -0.0008, 0.0)])
def test_project_unproject_round_trip(dist):
    cam = _camera(dist)
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-40, 40, 200), rng.uniform(-30, 30, 200),
                         rng.uniform(500, 800, 200)])
    uv = cam.project(p)
    back = cam.unproject(uv, p[:, 2])
    assert np.abs(back - p).max() < 1e-4


def test_undistortion_map_inverts_projection():
    cam = _camera((-0.2, 0.08, 0.0, 0.0, 0.0))
    mu, mv = cam.undistortion_source_map()
    p = np.array([[15.0, -10.0, 600.0]])
    ideal = cam.pinhole().project(p)[0]
    u, v = np.rint(cam.project(p)[0]).astype(int)
    # the distorted pixel looks up (almost) the ideal pixel of the same point
    assert abs(mu[v, u] - ideal[0]) < 1.5 and abs(mv[v, u] - ideal[1]) < 1.5


def test_camera_dict_validation(tmp_path):
    d = _camera().to_dict()
    assert CameraIntrinsics.from_dict(d).fx == 60.0
    for field, bad in [("fx", -1), ("width", 12.5), ("distortion", [1, 2]), ("cy", "x"),
                       ("world_to_camera", [[1, 0], [0, 1]]), ("fx", float("nan")),
                       ("distortion", [0.0, float("inf"), 0.0, 0.0])]:
        with pytest.raises(InputFileError, match=field):
            CameraIntrinsics.from_dict({**d, field: bad}, tmp_path / "camera.json")
    bad = dict(d)
    del bad["fy"]
    with pytest.raises(InputFileError, match="'fy': missing"):
        CameraIntrinsics.from_dict(bad)


# --------------------------------------------------------------------------------------- round trip
def test_round_trip_frames_depth_and_groundtruth(tmp_path):
    out = _write(tmp_path / "rec")
    rec = open_recording(out)
    assert rec.n_frames == T and rec.has_depth and rec.fps == 25
    assert rec.meta["subject"] == "test"
    rng = np.random.default_rng(0)
    rgb0 = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth0 = rng.uniform(500, 700, (H, W))
    assert np.array_equal(rec.color(0), rgb0)
    d = rec.depth_mm(0)
    assert np.all(np.isnan(d[0, :5]))
    ok = np.isfinite(d)
    assert np.abs(d[ok] - depth0[ok]).max() <= 0.5
    gt = rec.groundtruth
    ref = _gt(0)
    assert np.array_equal(gt.dots_visible, ref.dots_visible)
    assert np.array_equal(gt.dots_2d, ref.dots_2d)
    assert list(gt.phones) == ["sil", "M", "AA"] and gt.meta["person"] == "p00"
    assert np.allclose(gt.hidden_share(), 1 - ref.dots_visible.mean(1))
    assert rec.gray(1).shape == (H, W)
    with pytest.raises(IndexError):
        rec.color(T)


def test_same_seed_same_bytes(tmp_path):
    a, b = _write(tmp_path / "a", 3), _write(tmp_path / "b", 3)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) == 2 * T + 2
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    c = _write(tmp_path / "c", 4)
    assert (a / "groundtruth.npz").read_bytes() != (c / "groundtruth.npz").read_bytes()


def test_interrupted_writer_leaves_nothing(tmp_path):
    out = tmp_path / "rec"
    with pytest.raises(RuntimeError):
        with RecordingWriter(out, _camera(), fps=25) as w:
            w.write_frame(0, np.zeros((H, W, 3), np.uint8), np.full((H, W), 600.0))
            raise RuntimeError("cancelled")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_to_replace_foreign_folder(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    with pytest.raises(InputFileError, match="not a recording folder"):
        RecordingWriter(tmp_path / "mine", _camera(), fps=25, overwrite=True)
    _write(tmp_path / "rec")
    with pytest.raises(InputFileError, match="already exists"):
        RecordingWriter(tmp_path / "rec", _camera(), fps=25)


# --------------------------------------------------------------------------------------- errors
def test_error_not_a_folder_and_missing_camera(tmp_path):
    with pytest.raises(InputFileError, match="not a folder"):
        open_recording(tmp_path / "nope")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("hello")
    with pytest.raises(InputFileError, match=r"camera\.json: missing"):
        open_recording(tmp_path / "foreign")


def test_error_bad_camera_json(tmp_path):
    out = _write(tmp_path / "rec")
    cj = out / "camera.json"
    text = cj.read_text()
    cj.write_text(text.replace('"fps": 25.0', '"fps": 25.0,,'))
    with pytest.raises(InputFileError, match=r"camera\.json:\d+: invalid JSON"):
        open_recording(out)
    d = json.loads(text)
    cj.write_text(json.dumps({**d, "format": "someone-else"}))
    with pytest.raises(InputFileError, match="field 'format'"):
        open_recording(out)
    cj.write_text(json.dumps({**d, "fps": 0}))
    with pytest.raises(InputFileError, match="field 'fps'"):
        open_recording(out)


def test_error_truncated_recording(tmp_path):
    out = _write(tmp_path / "rec")
    (out / "frames" / f"{T - 1:06d}.png").unlink()
    with pytest.raises(InputFileError, match="says 3 frames but frames/ holds 2"):
        open_recording(out)
    (out / "frames" / "000001.png").rename(out / "frames" / f"{T - 1:06d}.png")
    with pytest.raises(InputFileError, match="000001.png: missing"):
        open_recording(out)


def test_error_depth_and_frame_mismatch(tmp_path):
    out = _write(tmp_path / "rec")
    (out / "depth" / f"{T - 1:06d}.png").unlink()
    with pytest.raises(InputFileError, match="holds 2 depth frames"):
        open_recording(out)
    out = _write(tmp_path / "rec2")
    cv2.imwrite(str(out / "frames" / "000000.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputFileError, match="image is 10x10 but camera.json says 48x32"):
        open_recording(out)
    out = _write(tmp_path / "rec3")
    (out / "depth" / "000000.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(InputFileError, match="depth/000000.png: not a readable PNG"):
        open_recording(out)
    cv2.imwrite(str(out / "depth" / "000000.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(InputFileError, match="16-bit"):
        open_recording(out)
    (out / "frames" / "frame_7.jpg").write_bytes(b"")
    with pytest.raises(InputFileError, match="frame_7.jpg: unexpected file"):
        open_recording(out)


def test_error_groundtruth_damaged(tmp_path):
    out = _write(tmp_path / "rec")
    p = out / "groundtruth.npz"
    p.write_bytes(p.read_bytes()[:200])
    with pytest.raises(InputFileError, match="groundtruth.npz"):
        _ = open_recording(out).groundtruth
    gt = _gt()
    gt.dots_2d = gt.dots_2d[:, :3]
    save_groundtruth(gt, p)
    with pytest.raises(InputFileError, match="field 'dots_2d'.*3 dots"):
        load_groundtruth(p, T)
    gt = _gt()
    save_groundtruth(gt, p)
    with pytest.raises(InputFileError, match="field 'times'.*3 frames.*expected 5"):
        load_groundtruth(p, 5)
    shutil.rmtree(out)
