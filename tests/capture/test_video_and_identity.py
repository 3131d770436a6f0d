"""A plain face video without depth (made here with OpenCV: dark dots of the built-in layout
moving on a textured background, a bar passing over some of them) tracks in 2D with the message
that 3D needs depth; the identity check flags a dot that jumped onto its neighbour and the
repair puts it back on its own blob; the clean-up edits."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.capture.cleanup import delete_stretch, next_flagged, swap_identities
from app.capture.identity import IdentityChecker
from app.capture.patches import FrameMeasure, ncc
from app.capture.track import DOUBTFUL, FILLED, MISSING, TRACKED, Tracks, neighbour_graph

W, H, T = 480, 400, 30


def _paint(pts, rng_tex, occluder=None):
    img = rng_tex.copy()
    for u, v in pts:
        cv2.circle(img, (int(round(u * 4)), int(round(v * 4))), 14, (30, 25, 30), -1,
                   lineType=cv2.LINE_AA, shift=2)
    if occluder is not None:
        x0, x1 = occluder
        img[:, x0:x1] = (200, 170, 150)
    return img


def _video_points(layout, template):
    n = layout.positions(template.vertices, template.triangles())
    uv = np.stack([n[:, 0], -n[:, 1]], 1)
    uv = (uv - uv.mean(0)) / np.ptp(uv, axis=0).max() * 300 + [W / 2, H / 2]
    t = np.arange(T)[:, None, None]
    # the face sways and the lower half stretches (a mouth opening)
    low = (uv[:, 1] > H / 2 + 20)[None, :, None]
    pts = uv[None] + np.concatenate([2.0 * np.sin(t / 5.0), 1.0 * np.cos(t / 7.0)], 2)
    pts = pts + low * np.concatenate([0 * t, 6.0 * np.sin(t / 6.0) ** 2], 2)
    return pts


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    from app.io.template_io import load_builtin_template
    from app.model.head.dot_layout import make_dot_layout, save_dot_layout

    d = tmp_path_factory.mktemp("video")
    template = load_builtin_template()
    layout = make_dot_layout(template)
    save_dot_layout(layout, d / "dots.json")
    pts = _video_points(layout, template)
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.integers(150, 230, (H, W, 3)).astype(np.uint8), (0, 0), 2.0)
    tex = np.clip(tex.astype(int) + np.linspace(-20, 20, W)[None, :, None], 0, 255).astype(
        np.uint8)
    path = d / "face.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    for t in range(T):
        occ = (60 + 8 * t, 80 + 8 * t) if 8 <= t < 22 else None      # a bar sweeping across
        vw.write(_paint(pts[t], tex, occ))
    vw.release()
    return path, d / "dots.json", pts, layout


def test_plain_video_tracks_in_2d(video, tmp_path, capsys):
    from app.capture.frames import open_source
    from app.capture.pipeline import NO_DEPTH_NOTE, run_tracking
    from app.cli import main
    from app.io.template_io import load_builtin_template

    path, dots, pts, layout = video
    src = open_source(path)
    assert not src.has_depth and src.camera is None and src.n_frames == T
    res = run_tracking(src, template=load_builtin_template(), layout=layout, fill=None)
    assert res.notes == (NO_DEPTH_NOTE,) and "2D only" in NO_DEPTH_NOTE
    assert np.isnan(res.points_cam).all()
    tr = res.tracks
    assert res.assignment.n_assigned >= 100
    err = np.linalg.norm(tr.positions - pts, axis=2)
    ok = tr.flags == TRACKED
    assert np.median(err[ok]) < 0.6 and ok.mean() > 0.8
    # occluded dots (under the bar) are not reported as tracked where they are hidden
    hidden = np.zeros(ok.shape, bool)
    for t in range(8, 22):
        hidden[t] = (pts[t, :, 0] > 60 + 8 * t + 4) & (pts[t, :, 0] < 80 + 8 * t - 4)
    assert hidden.sum() > 20
    assert (ok & hidden).sum() <= 0.1 * hidden.sum()
    # no identity swaps among the tracked samples
    from scipy.spatial import cKDTree
    for t in range(T):
        d, j = cKDTree(pts[t]).query(np.nan_to_num(tr.positions[t], nan=-1e6))
        assert not np.any(ok[t] & (j != np.arange(len(j))) & (err[t] > d + 1.0))
    # the command line: 2D CSV, the note; C3D refused before any work with the reason
    out = tmp_path / "m.csv"
    assert main(["track", str(path), "--layout", str(dots), "--out", str(out),
                 "--frames", "12"]) == 0
    text = capsys.readouterr().out
    assert "3D needs registered depth" in text.replace("lifting them to ", "")
    head = out.read_text().splitlines()
    assert head[0].split(",")[2].endswith("_u") and len(head) == 13
    assert main(["track", str(path), "--layout", str(dots), "--out", str(tmp_path / "m.c3d")]) \
        == 2
    assert "second camera view" in capsys.readouterr().err


def _grid(n=6, step=20.0):
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2) * step + 40.0
    return g.astype(np.float64)


def _frame(pts, size=200):
    img = np.full((size, size), 200, np.uint8)
    for u, v in pts:
        cv2.circle(img, (int(round(u * 4)), int(round(v * 4))), 14, 40, -1, cv2.LINE_AA, 2)
    return img


def test_identity_check_flags_a_jump_and_the_repair_undoes_it():
    p0 = _grid()
    nb = neighbour_graph(p0, 6)
    chk = IdentityChecker.from_start(p0, nb, 3.5)
    have = np.ones(len(p0), bool)
    moved = p0 + [1.0, 0.5]                     # everyone moves a little: nothing in doubt
    doubt, _ = chk.check(p0, moved, have)
    assert not doubt.any()
    new = moved.copy()
    i, j = 14, 15                               # dot 14 jumps onto dot 15's blob
    new[i] = moved[j]
    doubt, why = chk.check(p0, new, have)
    assert doubt[i] and why["jump"][i] and why["merge"][j]
    assert doubt.sum() <= 3
    # the repair: dot 14's blob is found where its neighbours say it is
    img = _frame(moved)
    meas = FrameMeasure(img, 3.5)
    ref = FrameMeasure(_frame(p0), 3.5).patches(p0)

    def accept(ix, q):
        qq, con, ok = meas.refine(q)
        return qq, ok & (ncc(meas.patches(qq), ref[ix]) > 0.5)

    pred = p0 + [1.0, 0.5]
    pos, fixed, unsure = chk.repair(meas, pred, new, have, doubt, accept)
    assert fixed[i] or unsure[i]
    assert np.linalg.norm(pos[i] - moved[i]) < 0.5
    assert np.linalg.norm(pos[j] - moved[j]) < 0.5


def test_cleanup_edits_on_tracks():
    T_, K = 20, 5
    pos = np.cumsum(np.ones((T_, K, 2)), 0) + np.arange(K)[None, :, None] * 10.0
    flags = np.full((T_, K), TRACKED, np.uint8)
    flags[6:9, 2] = DOUBTFUL
    flags[12, 4] = DOUBTFUL
    tr = Tracks(pos, flags, np.array([f"d{k}" for k in range(K)]))
    p, f = swap_identities(tr, 1, 3, 10)
    np.testing.assert_array_equal(p[10:, 1], pos[10:, 3])
    np.testing.assert_array_equal(p[:10, 1], pos[:10, 1])
    p, f = delete_stretch(tr, 0, 5, 9, "linear")
    assert (f[5:10, 0] == FILLED).all()
    np.testing.assert_allclose(p[5:10, 0], pos[5:10, 0])          # straight motion: exact
    p, f = delete_stretch(tr, 0, 0, 3, "linear")                    # at the start: stays missing
    assert (f[0:4, 0] == MISSING).all() and np.isnan(p[0:4, 0]).all()
    assert next_flagged(flags, 0) == (6, 2)
    assert next_flagged(flags, 6) == (12, 4)
    assert next_flagged(flags, 12) == (6, 2)                        # wraps round
    assert next_flagged(flags, 6, backwards=True) == (12, 4)
    assert next_flagged(np.ones((3, 3), np.uint8), 0) is None
