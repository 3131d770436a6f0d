"""The tracker's speed-ups keep its results: Lucas-Kanade on a crop of the frames, the closed-form
3 x 3 solves of the skin's shading, blob searches that do not depend on the batch they are
asked in (and are answered again without work), the best NCC match on its own."""

from __future__ import annotations

import cv2
import numpy as np

from app.capture.patches import FrameMeasure, _solve_sym3
from app.capture.track import TrackerSettings, _lk_settings, lk_crop


def _dotted(seed: int = 0, shift=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A textured 480 x 640 grey frame with 60 dark dots (radius 3.5 px), moved by ``shift``."""
    rng = np.random.default_rng(seed)
    skin = cv2.GaussianBlur(rng.uniform(120, 200, (480, 640)).astype(np.float32), (0, 0), 6)
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    dots = np.stack([rng.uniform(200, 440, 60), rng.uniform(120, 360, 60)], 1)
    img = skin.copy()
    for u, v in dots + np.asarray(shift):
        img -= 70.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.0 ** 2))
    return np.clip(img, 0, 255).astype(np.uint8), dots


def test_lk_on_a_crop_matches_the_whole_frame():
    a, dots = _dotted(0)
    b, _ = _dotted(0, shift=(1.3, -0.7))
    p = dots.astype(np.float32).reshape(-1, 1, 2)
    for lv in (1, 3):
        kw = dict(_lk_settings(TrackerSettings()), maxLevel=lv)
        full, s_full, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, **kw)
        crop, s_crop, err = lk_crop(a, b, p, None, kw)
        assert s_crop.sum() >= s_full.sum() - 1
        both = s_crop & (s_full.ravel() == 1)
        d = np.linalg.norm((crop - full).reshape(-1, 2)[both], axis=1)
        assert np.median(d) < 0.01 and d.max() < 0.1
        # and it followed the motion
        moved = (crop.reshape(-1, 2) - dots)[both]
        assert np.median(np.linalg.norm(moved - [1.3, -0.7], axis=1)) < 0.2
        assert err.shape == (len(dots),)


def test_closed_form_symmetric_solve():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(40, 3, 3))
    M = M @ M.transpose(0, 2, 1) + 0.5 * np.eye(3)
    b = rng.normal(size=(40, 3))
    iu = np.triu_indices(3)
    x = _solve_sym3(M[:, iu[0], iu[1]], b)
    np.testing.assert_allclose(x, np.linalg.solve(M, b[..., None])[..., 0], rtol=1e-8,
                               atol=1e-8)


def test_blob_search_does_not_depend_on_its_batch():
    g, dots = _dotted(2)
    guesses = dots + np.random.default_rng(3).normal(0, 1.5, dots.shape)
    lim = np.where(np.arange(len(dots)) % 2 == 0, 3.0, 6.0)
    lim[5] = np.nan
    guesses[7] = [3.0, 3.0]                       # too near the frame's corner: nothing
    one = np.array([FrameMeasure(g, 3.5).find_blob(guesses[i:i + 1], lim[i:i + 1])[0]
                    for i in range(len(dots))])
    m = FrameMeasure(g, 3.5)
    batch = m.find_blob(guesses, lim)
    np.testing.assert_array_equal(np.isnan(one), np.isnan(batch))
    ok = np.isfinite(one).all(1)
    assert ok.sum() >= len(dots) - 4
    np.testing.assert_array_equal(one[ok], batch[ok])
    assert np.isnan(batch[[5, 7]]).all()
    # found blobs are the dots (within reach of the guess), and asking again gives the same
    near = np.linalg.norm(batch[ok] - dots[ok], axis=1)
    assert np.median(near) <= 1.0
    again = m.find_blob(guesses[::-1], lim[::-1])[::-1]
    np.testing.assert_array_equal(np.isnan(again), np.isnan(batch))
    np.testing.assert_array_equal(again[ok], batch[ok])


def test_best_match_finds_the_dot_it_was_shown():
    g, dots = _dotted(4)
    m = FrameMeasure(g, 3.5)
    ref = m.patches(dots)
    guess = dots + [2.0, -1.0]
    guess[0] = np.nan
    pos, score = m.best_match(guess, np.full(len(dots), 4.0), ref)
    assert np.isnan(pos[0]).all() and score[0] == -1.0
    d = np.linalg.norm(pos[1:] - np.round(dots[1:]), axis=1)
    assert np.median(d) <= 1.0 and np.median(score[1:]) > 0.9
