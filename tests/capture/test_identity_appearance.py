"""The appearance side of the identity check: a dot pulled off its blob by an edge is put back
(rescue by the best match of its start patch near its neighbours' motion), a tracked dot that no
longer looks like its dot is shown doubtful, and the ground truth's occlusion-checked visibility
(a dot another skin surface lies in front of is hidden)."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np

from app.capture.identity import IdentityChecker
from app.capture.patches import FrameMeasure, ncc
from app.capture.track import DOUBTFUL, TRACKED, TrackerSettings, neighbour_graph, track_dots
from app.capture.track_eval import strict_visibility


def _grid(n=6, step=20.0):
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2) * step + 40.0
    return g.astype(np.float64)


def _frame(pts, size=200, bar=None):
    img = np.full((size, size), 200, np.uint8)
    for u, v in pts:
        cv2.circle(img, (int(round(u * 4)), int(round(v * 4))), 14, 40, -1, cv2.LINE_AA, 2)
    if bar is not None:           # a dark edge (a lip line), (u0, v0, u1, v1)
        cv2.line(img, bar[:2], bar[2:], 60, 3, cv2.LINE_AA)
    return img


def test_best_match_finds_the_dot():
    p = _grid()
    meas = FrameMeasure(_frame(p), 3.5)
    ref = meas.patches(p[[14]])
    q, score = meas.best_match(p[[14]] + [2.6, -1.8], np.array([5.0]), ref)
    assert np.linalg.norm(q[0] - p[14]) <= 1.0 and score[0] > 0.95
    # too far to reach: nothing as good within the radius
    q, score = meas.best_match(p[[14]] + [9.0, 0.0], np.array([3.0]), ref)
    assert np.linalg.norm(q[0] - p[14]) > 5.0 and score[0] < 0.9


def test_rescue_puts_a_dot_back_from_an_edge_and_leaves_good_ones():
    p0 = _grid()
    chk = IdentityChecker.from_start(p0, neighbour_graph(p0, 6), 3.5)
    ref = FrameMeasure(_frame(p0), 3.5).patches(p0)
    moved = p0 + [3.0, 2.0]
    i = 14
    edge = (int(moved[i, 0] - 10), int(moved[i, 1] - 11), int(moved[i, 0] + 10),
            int(moved[i, 1] - 11))
    meas = FrameMeasure(_frame(moved, bar=edge), 3.5)

    def appearance(ix, q):
        qq, con, ok = meas.refine(q)
        return qq, ok, ncc(meas.patches(qq), ref[ix])

    new = moved.copy()
    new[i] = moved[i] + [0.0, -11.0]             # Lucas-Kanade went onto the edge above the dot
    good = np.ones(len(p0), bool)
    nc = np.ones(len(p0))
    nc[i] = ncc(meas.patches(new[[i]]), ref[[i]])[0]
    assert nc[i] < chk.rescue_ncc
    moved_mask = chk.rescue(meas, p0, new, good, np.arange(len(p0)), nc, appearance, ref)
    assert moved_mask[i] and moved_mask.sum() == 1
    assert np.linalg.norm(new[i] - moved[i]) < 0.6
    # a dot that went where its neighbours say is never moved away onto another blob, even
    # when its patch looks poor there
    new2 = moved.copy()
    nc2 = np.ones(len(p0))
    nc2[i] = 0.5
    assert not chk.rescue(meas, p0, new2, good, np.arange(len(p0)), nc2, appearance,
                         ref).any()
    assert np.allclose(new2, moved)


def test_a_dot_that_turns_into_an_edge_is_not_reported_tracked():
    # the skin moves 1.5 px a frame; from frame 5 dot 14 is gone (rolled in) and a dark edge
    # that does not move with the skin (a teeth edge) lies where it was
    p0 = _grid()
    n = 14
    frames, truth = [], []
    i = 14
    for t in range(n):
        p = p0 + [1.2 * t, 0.9 * t]
        truth.append(p)
        if t >= 5:
            u, v = truth[4][i]
            frames.append(_frame(np.delete(p, i, axis=0),
                                 bar=(int(u - 9), int(v - 1), int(u + 9), int(v - 1))))
        else:
            frames.append(_frame(p))
    truth = np.asarray(truth)
    names = [f"d{k}" for k in range(len(p0))]
    tr = track_dots(None, p0, names, frames=frames, settings=TrackerSettings())
    err = np.linalg.norm(tr.positions - truth, axis=2)
    spacing = 20.0
    # never reported tracked away from where the dot is (within the carry tolerance), and not
    # tracked at all once the skin has moved on
    assert np.all(err[5:, i][tr.flags[5:, i] == TRACKED] < 0.25 * spacing + 1.0)
    assert not np.any(tr.flags[10:, i] == TRACKED)
    others = np.delete(np.arange(len(p0)), i)
    ok = tr.flags[:, others] == TRACKED
    assert ok.mean() > 0.95 and np.median(err[:, others][ok]) < 0.5
    # without the check the dot is followed onto the edge as if it were the dot
    tr0 = track_dots(None, p0, names, frames=frames,
                     settings=TrackerSettings(check=False, repair=False))
    assert not np.any(tr0.flags == DOUBTFUL)
    stuck = (tr0.flags[10:, i] == TRACKED) & (err[10:, i] > 0.25 * spacing + 1.0)
    assert stuck.any()


def _plane(z, x0, x1, y0, y1, n=6, flip=False):
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    v = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], 1)
    tris = []
    for r in range(n - 1):
        for c in range(n - 1):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            tris += [(a, d, b), (b, d, e)] if not flip else [(a, b, d), (b, e, d)]
    return v, np.array(tris)


def test_strict_visibility_hides_a_dot_under_a_lip_close_in_front():
    # a "lower lip" plane at z = 650 mm facing the camera (normal -z), an "upper lip" flap
    # 1.2 mm in front of its left half: inside the renderer's 2 mm tolerance
    back, tb = _plane(650.0, -20, 20, -10, 10, n=9)
    flap, tf = _plane(648.8, -22, -2, -12, 12, n=5)
    V = np.concatenate([back, flap])
    tris = np.concatenate([tb, tf + len(back)])
    n_b = np.cross(V[tris[0, 1]] - V[tris[0, 0]], V[tris[0, 2]] - V[tris[0, 0]])
    assert n_b[2] < 0                           # faces the camera at the origin
    cen = V[tris].mean(1)

    def tri_at(x, y):
        d = np.linalg.norm(cen[:len(tb)] - [x, y, 650.0], axis=1)
        return int(np.argmin(d))

    dts = np.array([tri_at(-10, 0), tri_at(10, 0)])
    bary = np.full((2, 3), 1 / 3)
    T = 2
    gt = SimpleNamespace(
        n_dots=2, n_frames=T, dot_names=np.array(["hidden", "seen"]), dot_triangles=dts,
        dot_bary=bary, neutral_vertices=V.astype(np.float32),
        vertices=np.repeat(V[None].astype(np.float32), T, 0),
        head_to_camera=np.repeat(np.eye(4)[None], T, 0),
        dots_visible=np.ones((T, 2), bool), meta={"dot_radius_mm": [1.5, 1.5]})
    vis = strict_visibility(gt, tris)
    assert vis.shape == (T, 2)
    assert not vis[:, 0].any() and vis[:, 1].all()
    # the recorded rule is kept where it already says hidden
    gt.dots_visible[1, 1] = False
    assert not strict_visibility(gt, tris)[1, 1]
    # a surface facing away from the camera counts as hidden
    gt.vertices = np.repeat(V[None].astype(np.float32), T, 0)
    gt.dots_visible[:] = True
    gt.dot_triangles = np.array([tri_at(10, 0), tri_at(10, 0)])
    flipped = tris.copy()
    flipped[:, [1, 2]] = flipped[:, [2, 1]]
    assert not strict_visibility(gt, flipped).any()


def test_a_group_landing_one_dot_over_in_a_big_step_is_flagged():
    p0 = _grid(n=9)
    chk = IdentityChecker.from_start(p0, neighbour_graph(p0, 6), 3.5)
    have = np.ones(len(p0), bool)
    new = p0 + [12.0, 0.0]                      # the whole face moves 12 px in one frame
    rc = np.stack(np.meshgrid(np.arange(9), np.arange(9)), -1).reshape(-1, 2)
    group = np.flatnonzero((np.abs(rc[:, 0] - 4) <= 1) & (np.abs(rc[:, 1] - 4) <= 1))
    new[group] += [20.0, 0.0]                   # a 3 x 3 group lands one dot over, together
    _, why = chk.check(p0, new, have)
    assert why["jump"][group].all()
    assert why["jump"].sum() <= len(group) + 6
    # against the nearest neighbours alone the group's centre agrees with its neighbours
    narrow = IdentityChecker.from_start(p0, neighbour_graph(p0, 6), 3.5, n_wide=len(p0))
    assert narrow.wide is None
    _, why_n = narrow.check(p0, new, have)
    assert not why_n["jump"][group].all()
    # a small step of the whole face does not switch the wide check on
    _, why_s = chk.check(p0, p0 + [2.0, 0.0], have)
    assert not why_s["jump"].any()
