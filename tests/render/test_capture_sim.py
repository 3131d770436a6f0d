"""The simulated capture studio: rendered dots are where the ground truth says, depth agrees with
the 3D ground truth, hidden dots are not seen, and the same seed gives the same bytes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.capture.camera import CameraIntrinsics
from app.capture.recording import open_recording
from app.render.capture_sim import (
    CaptureDefects,
    PosedSequence,
    _light_gains,
    default_camera,
    render_capture,
)


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    m = np.eye(4)
    m[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    m[:3, 3] = [1.5, -1.0, 2.0]
    return m


JAW = [0.0, 0.0, 0.32, 0.32]


def _sequence(template) -> PosedSequence:
    poses = np.stack([_yaw(4.0)] * 4)
    return PosedSequence(template, np.array(JAW), head_pose=poses,
                         phones=["SIL", "M", "AA", "AA"], visemes=["neutral", "bm", "a", "a"])


@pytest.fixture(scope="module")
def recording(template, tmp_path_factory):
    out = tmp_path_factory.mktemp("studio") / "rec"
    stats = render_capture(_sequence(template), template, None, out, seed=3)
    return open_recording(out), stats


def _dark_blobs(gray: np.ndarray, min_area: float, max_area: float) -> np.ndarray:
    """(b, 2) centroids of small dark round blobs (ink dots) in a grey image."""
    g = gray.astype(np.float32)
    background = cv2.GaussianBlur(g, (0, 0), 5.0)
    darkness = np.clip(background - g, 0, None)
    mask = (darkness > 22).astype(np.uint8)
    n, labels, st, cen = cv2.connectedComponentsWithStats(mask, connectivity=8)
    out = []
    for k in range(1, n):
        area = st[k, cv2.CC_STAT_AREA]
        w, h = st[k, cv2.CC_STAT_WIDTH], st[k, cv2.CC_STAT_HEIGHT]
        if not min_area <= area <= max_area or max(w, h) > 3.0 * min(w, h):
            continue
        ys, xs = np.nonzero(labels == k)
        wgt = darkness[ys, xs]
        out.append([np.sum(xs * wgt) / wgt.sum(), np.sum(ys * wgt) / wgt.sum()])
    return np.array(out).reshape(-1, 2)


def _expected_dot_area(rec, gt, frame: int) -> np.ndarray:
    r_mm = np.asarray(gt.meta["dot_radius_mm"])
    return np.pi * (r_mm * rec.camera.fx / gt.dots_3d[frame, :, 2]) ** 2


def test_recording_layout_and_groundtruth(recording, template):
    rec, stats = recording
    gt = rec.groundtruth
    assert rec.n_frames == 4 and rec.has_depth and rec.fps == 25
    assert (rec.camera.width, rec.camera.height) == (640, 480)
    assert gt.n_dots == 116 and gt.vertices.shape == (4, template.n_vertices, 3)
    assert list(gt.phones) == ["SIL", "M", "AA", "AA"]
    assert np.allclose(gt.jaw_angle, JAW)
    assert stats.n_frames == 4 and np.allclose(stats.hidden_share, gt.hidden_share())
    assert np.allclose(gt.neutral_vertices, template.vertices, atol=1e-4)
    # the ground-truth 3D dots are the skin anchors moved into the camera frame
    tris = template.triangles()
    i = 2
    head = np.einsum("kj,kjc->kc", gt.dot_bary, gt.vertices[i].astype(float)[tris[gt.dot_triangles]])
    cam = head @ gt.head_to_camera[i][:3, :3].T + gt.head_to_camera[i][:3, 3]
    assert np.abs(cam - gt.dots_3d[i]).max() < 1e-3
    assert np.allclose(rec.camera.project(gt.dots_3d[i]), gt.dots_2d[i], atol=1e-3)


def test_dots_are_seen_where_the_groundtruth_says(recording):
    rec, _ = recording
    gt = rec.groundtruth
    errors, found_share = [], []
    sharp = np.nonzero(gt.blur_px < CaptureDefects().blur_threshold_px)[0]
    assert len(sharp) >= 2
    for i in sharp:   # motion-blurred frames are checked in the blur test
        area = _expected_dot_area(rec, gt, i)
        blobs = _dark_blobs(rec.gray(i), 0.3 * area.min(), 2.5 * area.max())
        vis = gt.dots_visible_fraction[i] > 0.99
        d = np.linalg.norm(gt.dots_2d[i][vis, None] - blobs[None], axis=2).min(axis=1)
        found = d < 2.5
        found_share.append(found.mean())
        errors.extend(d[found])
    errors = np.array(errors)
    print(f"\ndark blobs vs ground-truth 2D dots (sharp frames): {100 * min(found_share):.0f}% "
          f"or more of the visible dots found; error median {np.median(errors):.2f} px, "
          f"90th percentile {np.percentile(errors, 90):.2f} px")
    assert min(found_share) > 0.89, found_share   # 87 % before the dots kept off brows and hair
    assert np.median(errors) < 0.6 and np.percentile(errors, 90) < 1.2


def test_hidden_dots_are_not_seen(recording):
    rec, _ = recording
    gt = rec.groundtruth
    i = 3   # the mouth is wide open (and still)
    hidden = gt.dots_visible_fraction[i] == 0
    assert hidden.sum() >= 1, "the open mouth should hide some lip dots"
    assert gt.dots_visible[0].mean() > 0.97, "nearly all dots are visible on the neutral face"
    # the dots the opened mouth hides are around it: on the lips or on the chin under the
    # lower lip (which stands out when the jaw drops); the neutral face hides none there
    mouth = np.char.startswith(gt.dot_names, "lips") | np.char.startswith(gt.dot_names, "chin")
    assert (hidden & mouth).sum() > (~gt.dots_visible[0] & mouth).sum()
    area = _expected_dot_area(rec, gt, i)
    blobs = _dark_blobs(rec.gray(i), 0.3 * area.min(), 2.5 * area.max())
    others = gt.dots_2d[i][gt.dots_visible[i]]
    for p in gt.dots_2d[i][hidden]:
        if np.linalg.norm(others - p, axis=1).min() < 4.0:
            continue   # a visible neighbour sits right there
        if len(blobs):
            assert np.linalg.norm(blobs - p, axis=1).min() > 1.5


def test_depth_agrees_with_groundtruth(recording):
    rec, _ = recording
    gt = rec.groundtruth
    diffs, holes = [], []
    for i in range(rec.n_frames):
        d = rec.depth_mm(i)
        vis = gt.dots_visible_fraction[i] > 0.99
        uv = np.rint(gt.dots_2d[i][vis]).astype(int)
        z = d[uv[:, 1], uv[:, 0]]
        holes.append(np.isnan(z).mean())
        diffs.extend(np.abs(z - gt.dots_3d[i][vis, 2])[np.isfinite(z)])
        # unprojecting the depth pixel lands next to the 3D dot (distortion and all)
        ok = np.isfinite(z)
        back = rec.camera.unproject(gt.dots_2d[i][vis][ok], z[ok])
        assert np.median(np.linalg.norm(back - gt.dots_3d[i][vis][ok], axis=1)) < 1.5
    diffs = np.array(diffs)
    print(f"\ndepth at the visible dots vs ground-truth z: median {np.median(diffs):.2f} mm, "
          f"90th percentile {np.percentile(diffs, 90):.2f} mm, holes up to {100 * max(holes):.1f}%")
    assert np.median(diffs) < 1.2 and np.percentile(diffs, 90) < 3.0
    assert max(holes) < 0.15


def test_same_seed_same_bytes(recording, template, tmp_path):
    rec, _ = recording
    again = tmp_path / "again"
    render_capture(_sequence(template), template, None, again, seed=3)
    files = sorted(p.relative_to(rec.path) for p in rec.path.rglob("*") if p.is_file())
    assert len(files) == 2 * 4 + 2
    for f in files:
        assert (rec.path / f).read_bytes() == (again / f).read_bytes(), f
    other = tmp_path / "other"
    render_capture(_sequence(template), template, None, other, seed=4, n_frames=1)
    assert (other / "frames/000000.png").read_bytes() != (rec.path / "frames/000000.png").read_bytes()
    a = cv2.GaussianBlur(open_recording(other).color(0).astype(np.float32), (0, 0), 3.0)
    b = cv2.GaussianBlur(rec.color(0).astype(np.float32), (0, 0), 3.0)
    assert np.abs(a - b).mean() < 1.0      # only the noise differs


def test_motion_blur_and_lighting_are_recorded(recording):
    rec, _ = recording
    gt = rec.groundtruth
    # frame 1 -> 2 opens the jaw by 0.32 rad in 40 ms: both frames get motion blur
    blurred = gt.blur_px > CaptureDefects().blur_threshold_px
    assert list(blurred) == [False, True, True, False]
    assert gt.blur_px[2] > 3.0
    times = np.arange(250) / 25.0
    g = _light_gains(times, CaptureDefects(), np.random.default_rng(0))
    steps = np.diff(g)
    assert np.all(steps <= 1e-12) or np.all(steps >= -1e-12), "one monotone change"
    assert 0.05 < abs(g[-1] - g[0]) < 0.5 and g[0] == 1.0


def test_lighting_change_darkens_the_frames(template, tmp_path):
    seq = PosedSequence(template, np.zeros(3))
    cam = default_camera(template, size=(320, 240))
    d = CaptureDefects(light_change_duration_s=0.001, light_change_gain=(0.6, 0.6))
    rng_ok = None
    for seed in range(10):   # find a seed whose change darkens (most do)
        g = _light_gains(seq.times, d, np.random.default_rng(np.random.SeedSequence([seed, 77])))
        if g[-1] < 0.9:
            rng_ok = seed
            break
    assert rng_ok is not None
    render_capture(seq, template, None, tmp_path / "light", camera=cam, defects=d, seed=rng_ok)
    rec = open_recording(tmp_path / "light")
    gt = rec.groundtruth
    face = rec.color(0).mean(axis=2) > 100
    lum = [rec.color(i).mean(axis=2)[face].mean() for i in range(3)]
    assert gt.light_gain[-1] < 0.9
    assert lum[-1] < lum[0] * (1 - 0.3 * (1 - gt.light_gain[-1]))


def test_rejects_non_square_pixels(template, tmp_path):
    cam = CameraIntrinsics(64, 48, 100.0, 120.0, 31.5, 23.5)
    with pytest.raises(ValueError, match="square pixels"):
        render_capture(PosedSequence(template, np.zeros(1)), template, None, tmp_path / "x",
                       camera=cam)
    assert not (tmp_path / "x").exists()


def test_cancel_leaves_nothing_behind(template, tmp_path):
    from app.errors import Cancelled

    def progress(fraction, message):
        if message.startswith("frame 2/"):
            raise Cancelled()

    seq = PosedSequence(template, np.linspace(0, 0.2, 5))
    with pytest.raises(Cancelled):
        render_capture(seq, template, None, tmp_path / "take", size=(160, 120),
                       progress=progress)
    assert list(tmp_path.iterdir()) == []


def test_subframe_motion_blur_mode(template, tmp_path):
    seq = PosedSequence(template, np.array([0.0, 0.3, 0.3]))
    d = CaptureDefects(motion_blur="render")
    st = render_capture(seq, template, None, tmp_path / "take", size=(160, 120), defects=d)
    assert list(st.subframes) == [3, 3, 1]
    gt = open_recording(tmp_path / "take").groundtruth
    assert gt.blur_px[1] > d.blur_threshold_px > gt.blur_px[2]


# --------------------------------------------------------------------------------------- CLI
def test_cli_render_and_export_scan(tmp_path, capsys):
    from app.cli import main
    from app.io.scans.cylindrical import load_scan

    out = tmp_path / "take"
    assert main(["library", "render", "--small", "--sentence", "s02", "--frames", "3",
                 "--size", "320x240", "--out", str(out), "--strip", str(tmp_path / "s.png")]) == 0
    text = capsys.readouterr().out
    assert "ref00 reading s02: 3 frames" in text and "hidden dots per frame" in text
    rec = open_recording(out)
    assert rec.n_frames == 3 and rec.camera.width == 320
    assert rec.groundtruth.meta["person"] == "ref00" and (tmp_path / "s.png").exists()
    # an existing recording is not replaced silently; bad input is one clear line, exit 2
    assert main(["library", "render", "--small", "--frames", "1", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["library", "render", "--small", "--person", "nobody", "--out",
                 str(tmp_path / "x")]) == 2
    assert "no person 'nobody'" in capsys.readouterr().err
    assert main(["library", "render", "--small", "--size", "big", "--out", str(tmp_path / "y")]) == 2
    assert "--size" in capsys.readouterr().err
    assert main(["library", "render", "--small", "--frames", "0", "--out", str(tmp_path / "z")]) == 2
    assert "--frames" in capsys.readouterr().err and not (tmp_path / "z").exists()
    assert main(["library", "capture-stats", "--small", "--seconds", "0"]) == 2
    assert "--seconds" in capsys.readouterr().err
    assert main(["library", "export-scan", "--small", "--person", "ref01", "--out",
                 str(tmp_path / "p.scan.npz"), "--preview", str(tmp_path / "p.png")]) == 0
    scan = load_scan(tmp_path / "p.scan.npz")
    assert scan.meta["person"] == "ref01" and 0.8 < scan.coverage() < 1.0
    assert main(["library", "export-scan", "--small", "--clean", "--out",
                 str(tmp_path / "clean")]) == 0
    clean = load_scan(tmp_path / "clean")
    assert clean.coverage() > scan.coverage()


def test_ict_face_model_goes_through_the_same_studio(ict_dir, tmp_path):
    """A reference person of the ICT-based library (real artist-made face model)."""
    from app.io.library_io import build_ict_library
    from app.model.remesh.scan import simulate_neutral_scan
    from app.model.studio.library import simulate_performance

    lib = build_ict_library(ict_dir, small=True)
    pid = lib.references[0].id
    perf = simulate_performance(lib, pid, lib.sentences[0].id)
    tmpl = lib.person_template(pid)
    st = render_capture(perf, tmpl, tmpl.texture, tmp_path / "ict", n_frames=2,
                        size=(320, 240))
    gt = open_recording(tmp_path / "ict").groundtruth
    assert gt.n_dots == 116 and gt.vertices.shape[1] == tmpl.n_vertices
    assert st.hidden_share.max() < 0.1
    inside = (gt.dots_2d[..., 0] > 0) & (gt.dots_2d[..., 0] < 320) & (gt.dots_2d[..., 1] > 0) \
        & (gt.dots_2d[..., 1] < 240)
    assert inside.all()
    scan = simulate_neutral_scan(tmpl, seed=1)
    assert scan.coverage() > 0.6 and scan.valid[scan.cavity].mean() < 0.4


def test_concatenated_performance_and_strip_frames(template):
    from app.render.capture_sim import ConcatenatedPerformance, strip_frames

    a = PosedSequence(template, np.zeros(3), phones=["SIL", "P", "AA"])
    b = PosedSequence(template, np.full(4, 0.2), phones=["UW", "UW", "F", "SIL"])
    c = ConcatenatedPerformance([a, b])
    assert c.n_frames == 7 and np.allclose(c.times, np.arange(7) / 25.0)
    assert c.phones == ["SIL", "P", "AA", "UW", "UW", "F", "SIL"]
    assert np.allclose(c.frame(4)["skin"], b.frame(1)["skin"])
    assert np.allclose(c.jaw_angle, [0, 0, 0, 0.2, 0.2, 0.2, 0.2])
    with pytest.raises(ValueError, match="frame rates"):
        ConcatenatedPerformance([a, PosedSequence(template, np.zeros(2), fps=30)])

    class _GT:
        phones = np.array(["SIL"] * 5 + ["B"] * 3 + ["AA"] * 4 + ["T"] * 2 + ["UW"] * 4
                          + ["F"] * 2 + ["IY"] * 3 + ["SIL"] * 5)

    picked = strip_frames(_GT(), 6)
    labels = [_GT.phones[i] for i in picked]
    assert labels == ["SIL", "B", "AA", "UW", "F", "IY"]


class _Frames:
    """Some frames of a performance, rendered as a take of their own."""

    def __init__(self, perf, idx):
        self.perf, self.idx = perf, list(idx)
        self.fps, self.n_frames = perf.fps, len(self.idx)
        self.times = np.arange(self.n_frames) / perf.fps
        self.head_pose = np.asarray(perf.head_pose)[self.idx]
        self.skin = np.asarray(perf.skin)[self.idx]
        self.jaw_angle = np.asarray(perf.jaw_angle)[self.idx]
        self.phones = [perf.phones[i] for i in self.idx]
        self.visemes = [perf.visemes[i] for i in self.idx]

    def frame(self, i, *, world=False):
        return self.perf.frame(self.idx[i], world=world)


def test_pressed_lips_hide_the_lip_line_dots(tmp_path):
    """At a bilabial closure the lips press together: the contact flattens the strip of red lip
    next to the lip line into it (a few mm, see ``LipRoll.displacement``), so the dots painted
    there face the other lip; the render's visibility test (z-buffer, and a dot seen edge-on
    counts as hidden) hides them on both lips. The silent face before shows them all."""
    from app.io.library_io import build_default_library
    from app.model.studio.library import simulate_performance

    lib = build_default_library(small=True)
    sent = lib.sentence("s01")                       # "Mama wants a blue boat."
    perf = simulate_performance(lib, "ref00", "s01")
    from app.model.studio.actions import lip_roll_amounts

    b0, b1 = [(s, e) for lab, s, e in sent.phones if lab == "B"][-1]      # the b of "boat"
    inside = np.nonzero((perf.times >= b0 - 0.04) & (perf.times <= b1))[0]
    i_b = int(inside[np.argmax(lip_roll_amounts(perf.actions[inside])[0])])   # firmest press
    tmpl = lib.person_template("ref00")
    render_capture(_Frames(perf, [0, i_b]), tmpl, tmpl.texture, tmp_path / "b", size=(320, 240))
    gt = open_recording(tmp_path / "b").groundtruth
    assert gt.phones[1] == "B"
    groups = np.asarray(gt.meta["dot_groups"])
    hidden = ~gt.dots_visible
    lips = groups == "lips"
    assert hidden[0].sum() <= 1, "the silent face shows (nearly) every dot"
    assert not (hidden[0] & lips).any()
    assert (hidden[1] & lips).sum() >= 4, "pressed lips hide the dots at the lip line"
    # on both lips: the upper and the lower lip roll in (rest height above / below the lip line)
    tris = tmpl.triangles()
    rest = np.einsum("kj,kjc->kc", gt.dot_bary, gt.neutral_vertices.astype(float)[tris[gt.dot_triangles]])
    fp = tmpl.feature_points
    line = 0.5 * (tmpl.vertices[fp["2.2"], 1] + tmpl.vertices[fp["2.3"], 1])
    assert (hidden[1] & lips & (rest[:, 1] > line)).sum() >= 2
    assert (hidden[1] & lips & (rest[:, 1] < line)).sum() >= 2
