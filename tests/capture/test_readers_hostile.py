"""Hostile camera.json, recording folders, ground truth and dot layouts: one clear error each
(cases found by benchmarks/fuzz_readers.py, reduced to minimal inputs)."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from app.capture.recording import load_groundtruth, open_recording, read_camera_json
from app.errors import InputFileError
from app.model.head.dot_layout import DotLayout, load_dot_layout, save_dot_layout

CAMERA = {"format": "viseme-studio-recording", "version": 1, "width": 32, "height": 24,
          "fx": 40.0, "fy": 40.0, "cx": 15.5, "cy": 11.5, "distortion": [0, 0, 0, 0, 0],
          "depth_unit_mm": 1.0, "fps": 25, "n_frames": 2}


@pytest.mark.parametrize("field, value, problem", [
    ("fy", 9e18, "out of range"), ("cx", -1e308, "out of range"),
    ("depth_unit_mm", 5e-324, "out of range"), ("fps", 2.5e-8, "out of range"),
    ("fps", 0.5, "out of range"), ("n_frames", 0.5, "whole number"),
    ("n_frames", -1, "out of range"), ("n_frames", "3", "expected a whole number"),
    ("width", 10 ** 18, "out of range"), ("width", 12.5, "whole number"),
    ("distortion", [0, 0, 0, 9e18, 0], "out of range"), ("distortion", [0, 0, "a", 0], "item 2"),
    ("world_to_camera", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 5, 1]], "last row"),
    ("world_to_camera", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "rotation"),
    ("version", True, "unsupported version"),
])
def test_camera_json_bounds(tmp_path, field, value, problem):
    d = dict(CAMERA, **{field: value})
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputFileError, match=f"field '{field}'") as err:
        read_camera_json(p)
    assert problem in str(err.value)


@pytest.mark.parametrize("text, problem", [
    ('{"fx": ' + "9" * 5000 + "}", "digits"),
    ('{"fx": 1e999}', "overflows"),
    ('{"a": ' + "[" * 100_000, "nested"),
])
def test_camera_json_parsing_limits(tmp_path, text, problem):
    p = tmp_path / "camera.json"
    p.write_text(text)
    with pytest.raises(InputFileError, match=problem):
        read_camera_json(p)


def test_camera_json_fifo(tmp_path):
    p = tmp_path / "camera.json"
    os.mkfifo(p)
    with pytest.raises(InputFileError, match="named pipe"):
        read_camera_json(p)


@pytest.fixture
def recording(tmp_path):
    """A tiny recording with ground truth (2 frames of 32 x 24, the fuzz harness's seed)."""
    from tests._fuzz_harness import harness

    return harness()._recording_seed(tmp_path)


def _rewrite_gt(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(path, **arrays)
    return arrays


@pytest.mark.parametrize("change, problem", [
    (lambda a: {"times": -a["times"] - 1}, "lie outside"),
    (lambda a: {"times": a["times"][::-1].copy()}, "must increase"),
    (lambda a: {"head_to_camera": a["head_to_camera"] * 2}, "rigid"),
    (lambda a: {"dot_bary": a["dot_bary"] * 0.5}, "sum to 1"),
    (lambda a: {"dots_visible_fraction": a["dots_visible_fraction"] + 1}, "lie outside"),
    (lambda a: {"vertices": a["vertices"].astype(np.float64) * 1e300}, "lie outside"),
    (lambda a: {"light_gain": np.full_like(a["light_gain"], np.nan)}, "NaN"),
    (lambda a: {"head_to_camera": np.array(1.0)}, "dimensions"),
    (lambda a: {"meta_json": np.array("[" * 100_000 + "]" * 100_000)}, "nested"),
])
def test_groundtruth_checks(recording, change, problem):
    p = recording / "groundtruth.npz"
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    _rewrite_gt(p, **change(arrays))
    with pytest.raises(InputFileError, match=problem):
        load_groundtruth(p)
    rec = open_recording(recording)
    with pytest.raises(InputFileError, match=problem):
        rec.groundtruth  # noqa: B018 - the property reads and validates


def test_groundtruth_forged_header_and_damage(recording):
    p = recording / "groundtruth.npz"
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1099511627776,), }"
    header += " " * ((-(10 + len(header) + 1)) % 64) + "\n"
    raw = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()
    with zipfile.ZipFile(p, "a") as zf:
        zf.writestr("aaa.npy", b"")  # ignored member
    with zipfile.ZipFile(p) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    members["times.npy"] = raw + b"\0" * 16
    with zipfile.ZipFile(p, "w") as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    with pytest.raises(InputFileError, match="field 'times'.*declares 1099511627776"):
        load_groundtruth(p)
    members["times.npy"] = raw[:40]
    with zipfile.ZipFile(p, "w") as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    with pytest.raises(InputFileError, match="field 'times': damaged"):
        load_groundtruth(p)


def test_frames_that_are_fifos_or_forged(recording):
    f = recording / "frames" / "000001.png"
    raw = bytearray(f.read_bytes())
    raw[16:24] = (2 ** 31 - 1).to_bytes(4, "big") * 2  # a header claiming 2^31 x 2^31 pixels
    f.write_bytes(bytes(raw))
    rec = open_recording(recording)
    with pytest.raises(InputFileError, match="image is 2147483647x2147483647"):
        rec.color(1)
    f.unlink()
    os.mkfifo(f)
    with pytest.raises(InputFileError, match="named pipe"):
        rec.color(1)
    (recording / "groundtruth.npz").unlink()
    os.mkfifo(recording / "groundtruth.npz")
    with pytest.raises(InputFileError, match="named pipe"):
        rec.groundtruth  # noqa: B018


def _layout():
    return DotLayout(names=np.array(["a", "b"]), triangles=np.array([1, 2]),
                     bary=np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0]]),
                     groups=np.array(["lips", "lips"]), radius_mm=np.array([1.2, 1.5]))


@pytest.mark.parametrize("edit, problem", [
    (lambda d: d["dots"][0].update(triangle=2 ** 62), "out of range"),
    (lambda d: d["dots"][0].update(triangle=1e300), "expected a whole number"),
    (lambda d: d["dots"][0].update(radius_mm=-0.5), "out of range"),
    (lambda d: d["dots"][0].update(radius_mm=None), "expected a number"),
    (lambda d: d["dots"][1].update(name="a"), "unique"),
    (lambda d: d["dots"][0].update(bary=[0.5, 0.5, "x"]), "not a number"),
    (lambda d: d["dots"][0].update(bary=[2.0, -0.5, -0.5]), "out of range"),
    (lambda d: d["dots"].__setitem__(0, 3), "expected an object"),
])
def test_dot_layout_checks(tmp_path, edit, problem):
    p = tmp_path / "dots.json"
    save_dot_layout(_layout(), p)
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))
    with pytest.raises(InputFileError, match=r"dots\[\d\]") as err:
        load_dot_layout(p, n_triangles=100)
    assert problem in str(err.value)


def test_dot_layout_nan_and_round_trip(tmp_path):
    p = tmp_path / "dots.json"
    save_dot_layout(_layout(), p)
    assert load_dot_layout(p).n_dots == 2
    p.write_text(p.read_text().replace("1.2", "NaN", 1))
    with pytest.raises(InputFileError, match="NaN is not valid JSON"):
        load_dot_layout(p)


def test_camera_json_whole_float_frame_count_becomes_an_int(tmp_path):
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(dict(CAMERA, n_frames=2.0)))
    _, fps, d = read_camera_json(p)
    assert d["n_frames"] == 2 and type(d["n_frames"]) is int and fps == 25.0
