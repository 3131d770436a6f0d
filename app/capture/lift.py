"""Tracked pixels -> 3D dots through registered depth frames, and removal of rigid head motion."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from app.capture.track import MISSING, Tracks

STABLE_GROUPS = ("forehead", "nose")        # move with the skull, not with speech


def lift_tracks(source, tracks: Tracks, *, window: int = 2,
                progress: Callable[[float, str], None] | None = None) -> np.ndarray:
    """(T, K, 3) camera-frame dot centres in mm from the tracked pixels and the depth frames.

    The depth of a dot is the median of the valid depths in a (2 * window + 1)^2 neighbourhood
    of its pixel (robust to the holes and noise of a depth sensor); NaN where the dot is missing
    or no depth was measured around it.
    """
    cam = source.camera
    T, K = tracks.flags.shape
    out = np.full((T, K, 3), np.nan)
    if cam is None or not source.has_depth:
        return out
    h, w = cam.height, cam.width
    off = np.arange(-window, window + 1)
    for t in range(T):
        have = (tracks.flags[t] != MISSING) & np.isfinite(tracks.positions[t]).all(1)
        if not have.any():
            continue
        d = source.depth_mm(tracks.start + t)
        p = tracks.positions[t, have]
        iu = np.clip(np.round(p[:, 0]).astype(int)[:, None, None] + off[None, None, :], 0, w - 1)
        iv = np.clip(np.round(p[:, 1]).astype(int)[:, None, None] + off[None, :, None], 0, h - 1)
        with np.errstate(all="ignore"):
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                z = np.nanmedian(d[iv, iu].reshape(len(p), -1), axis=1)
        ok = np.isfinite(z)
        if ok.any():
            pts = np.full((len(p), 3), np.nan)
            pts[ok] = cam.unproject(p[ok], z[ok])
            out[t, np.flatnonzero(have)] = pts
        if progress is not None and t % 25 == 0:
            progress(t / max(T - 1, 1), f"depth of frame {tracks.start + t}")
    return out


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3) and translation t (3,) minimising |R a + t - b| over (n, 3) points."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ s @ u.T
    return r, cb - r @ ca


def head_motion(points: np.ndarray, stable: np.ndarray, ref: int = 0, *, trim: float = 2.5
                ) -> np.ndarray:
    """(T, 4, 4) rigid transform of each frame's stable dots relative to frame ``ref``.

    ``points`` (T, K, 3) mm; ``stable`` (K,) bool. Each frame is fitted by Kabsch on the stable
    dots present in both frames, then refitted without dots whose residual exceeds ``trim``
    times the median (a dot on a moving brow). Frames with fewer than 3 stable dots repeat the
    previous transform.
    """
    T = points.shape[0]
    out = np.repeat(np.eye(4)[None], T, axis=0)
    base = points[ref]
    for t in range(T):
        ok = stable & np.isfinite(points[t]).all(1) & np.isfinite(base).all(1)
        if ok.sum() < 3:
            if t > 0:
                out[t] = out[t - 1]
            continue
        a, b = base[ok], points[t, ok]
        r, tr = kabsch(a, b)
        res = np.linalg.norm(a @ r.T + tr - b, axis=1)
        keep = res <= trim * max(np.median(res), 0.5)
        if keep.sum() >= 3 and not keep.all():
            r, tr = kabsch(a[keep], b[keep])
        out[t, :3, :3], out[t, :3, 3] = r, tr
    return out


def remove_head_motion(points: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """(T, K, 3) dots with each frame's rigid motion (T, 4, 4) undone (back to frame ``ref``)."""
    r = motion[:, :3, :3]
    t = motion[:, :3, 3]
    return np.einsum("tji,tkj->tki", r, points - t[:, None, :])
