"""Find painted dots in a start frame and give each the identity of a template dot.

Detection: dark dots on skin are bright in the black-hat image (closing minus image); blobs of
that image above a contrast threshold, of a plausible area and roundness, are candidates, and
their centres are the black-hat-weighted centroids (sub-pixel).

Assignment: the dot layout on the neutral face, projected by the camera (``prior_2d``), is fitted
to the candidates by iterated robust affine alignment (nearest candidates, RANSAC), then matched
one-to-one (Hungarian method) inside a gate. The confidence of an assignment is how much closer
its candidate is than the next-best one, on a 0..1 scale: 1 when the runner-up is far, 0 when two
candidates are equally close.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from app.errors import UserError


def blackhat(gray: np.ndarray, radius_px: float) -> np.ndarray:
    """(h, w) float32 darkness of small dark features: closing(gray) - gray, grey levels."""
    k = int(2 * np.ceil(2.2 * radius_px) + 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    return cv2.morphologyEx(gray, cv2.MORPH_BLACKHAT, kernel).astype(np.float32)


@dataclass
class Detections:
    """N candidate dots: ``centres`` (N, 2) px (u, v); ``contrast`` (N,) grey levels;
    ``area`` (N,) px^2."""

    centres: np.ndarray
    contrast: np.ndarray
    area: np.ndarray


def detect_dots(gray: np.ndarray, radius_px: float = 3.5, min_contrast: float = 18.0
                ) -> Detections:
    """Candidate dark dots in a (h, w) uint8 frame whose dots have about ``radius_px``.

    Peaks of the smoothed black-hat image at least ``min_contrast`` grey levels deep, whose
    surrounding ring (1.6 to 2.4 radii) is clearly less dark than the dot (so lip lines, eyelids
    and nostril edges are not taken), centred by a black-hat-weighted centroid on the dot's disc.
    """
    bh = blackhat(gray, radius_px)
    sm = cv2.GaussianBlur(bh, (0, 0), max(radius_px * 0.5, 0.8))
    win = int(2 * np.ceil(radius_px) + 1)
    peaks = (sm >= cv2.dilate(sm, np.ones((win, win), np.uint8))) & (bh >= min_contrast)
    vs, us = np.nonzero(peaks)
    h, w = gray.shape
    rr = int(np.ceil(2.4 * radius_px))
    keep = (us >= rr) & (vs >= rr) & (us < w - rr) & (vs < h - rr)
    us, vs = us[keep], vs[keep]
    if us.size == 0:
        return Detections(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    dv, du = np.mgrid[-rr:rr + 1, -rr:rr + 1]
    dist = np.hypot(du, dv)
    disc = dist <= radius_px * 1.2
    ring = (dist >= 1.6 * radius_px) & (dist <= 2.4 * radius_px)
    patches = bh[vs[:, None, None] + dv[None], us[:, None, None] + du[None]]      # (N, S, S)
    core = np.percentile(patches[:, disc], 75, axis=1)
    ring_v = np.percentile(patches[:, ring], 50, axis=1)
    ok = ring_v < 0.5 * core
    wts = patches * disc[None]
    s = wts.sum(axis=(1, 2))
    ok &= s > 0
    cu = us + (wts * du[None]).sum(axis=(1, 2)) / np.maximum(s, 1e-9)
    cv_ = vs + (wts * dv[None]).sum(axis=(1, 2)) / np.maximum(s, 1e-9)
    area = (patches > 0.5 * core[:, None, None]).sum(axis=(1, 2)) * 1.0
    centres = np.stack([cu, cv_], 1)[ok]
    return Detections(centres, core[ok], area[ok])


def _icp_affine(prior, centres, tree, A, gate_px, iterations):
    for it in range(iterations):
        moved = prior @ A[:, :2].T + A[:, 2]
        d, j = tree.query(moved)
        ok = d < (gate_px * 3.0 if it < 2 else gate_px * 1.5)
        if ok.sum() < 3:
            break
        M, _ = cv2.estimateAffine2D(prior[ok].astype(np.float32), centres[j[ok]].astype(np.float32),
                                    method=cv2.RANSAC, ransacReprojThreshold=gate_px,
                                    maxIters=2000, confidence=0.999, refineIters=20)
        if M is None:
            break
        A = M.astype(np.float64)
    return A


@dataclass
class Assignment:
    """K template dots -> candidates: ``index`` (K,) int into the detections (-1: none found);
    ``positions`` (K, 2) px (NaN where none); ``confidence`` (K,) in [0, 1]; ``affine`` (2, 3)
    the fitted map from the prior to the image."""

    index: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    affine: np.ndarray

    @property
    def n_assigned(self) -> int:
        return int((self.index >= 0).sum())


def assign_dots(det: Detections, prior_2d: np.ndarray, *, gate_px: float | None = None,
                iterations: int = 8, min_share: float = 0.5, frame: int = 0) -> Assignment:
    """Assign candidates to the K dots whose expected image positions are ``prior_2d`` (K, 2).

    Raises :class:`UserError` naming ``frame`` when fewer than ``min_share`` of the dots are
    found (wrong start frame, dots not visible, wrong dot size).
    """
    prior = np.asarray(prior_2d, dtype=np.float64)
    k = prior.shape[0]
    if det.centres.shape[0] < max(3, int(min_share * k)):
        raise UserError(f"frame {frame}: only {det.centres.shape[0]} dots found, at least "
                        f"{max(3, int(min_share * k))} of {k} needed (pick a frame with the face "
                        f"neutral and in view, or check the dot size)")
    tree = cKDTree(det.centres)
    spacing = np.sort(cKDTree(prior).query(prior, k=2)[0][:, 1])
    if gate_px is None:
        gate_px = float(np.median(spacing)) * 0.6
    # two starts: the prior as it is (a calibrated camera), and centroids and spreads matched
    # (an uncalibrated one); keep the one whose final fit has more candidates inside the gate
    c_p, c_d = prior.mean(0), det.centres.mean(0)
    s = np.sqrt(np.median(((det.centres - c_d) ** 2).sum(1)) /
                max(np.median(((prior - c_p) ** 2).sum(1)), 1e-9))
    starts = [np.hstack([np.eye(2), np.zeros((2, 1))]),
              np.array([[s, 0.0, c_d[0] - s * c_p[0]], [0.0, s, c_d[1] - s * c_p[1]]])]
    best, best_n = starts[0], -1
    for A in starts:
        A = _icp_affine(prior, det.centres, tree, A, gate_px, iterations)
        n_in = int((tree.query(prior @ A[:, :2].T + A[:, 2])[0] < gate_px).sum())
        if n_in > best_n:
            best, best_n = A, n_in
    A = best
    moved = prior @ A[:, :2].T + A[:, 2]
    cost = np.linalg.norm(moved[:, None, :] - det.centres[None, :, :], axis=2)
    big = 1e6
    c = np.where(cost < gate_px, cost, big)
    rows, cols = linear_sum_assignment(c)
    index = np.full(k, -1, dtype=np.int64)
    good = c[rows, cols] < big
    index[rows[good]] = cols[good]
    if (index >= 0).sum() < max(3, int(min_share * k)):
        raise UserError(f"frame {frame}: only {(index >= 0).sum()} of {k} dots could be "
                        f"matched to the layout (is the whole face in view?)")
    pos = np.full((k, 2), np.nan)
    pos[index >= 0] = det.centres[index[index >= 0]]
    conf = np.zeros(k)
    srt = np.sort(cost, axis=1)
    for i in np.flatnonzero(index >= 0):
        d1 = cost[i, index[i]]
        d2 = srt[i, 1] if srt[i, 0] >= d1 - 1e-12 else srt[i, 0]
        conf[i] = float(np.clip(1.0 - d1 / max(d2, 1e-9), 0.0, 1.0))
    return Assignment(index, pos, conf, A)
