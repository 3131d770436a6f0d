"""Neighbour-assisted dot tracking: pyramidal Lucas-Kanade with forward-backward and appearance
checks, dot-centre refinement, prediction of lost dots from their neighbours, re-acquisition.

Per frame t (K dots, positions in px, (u, v)):

1. every dot that was tracked or predicted at t-1 is followed by ``cv2.calcOpticalFlowPyrLK``
   from its t-1 position; the result is tracked backwards, and a dot whose round trip misses by
   more than ``fb_px`` fails;
2. the new position is snapped to the dot's dark centre (black-hat-weighted centroid on a disc,
   twice), which removes the slow drift of template tracking; a dot whose centre is not dark
   enough (``min_contrast_share`` of its start contrast) or whose patch no longer looks like its
   start patch (normalised cross-correlation below ``min_ncc``) fails: it is hidden (rolled-in
   lips), blurred or out of view;
3. with neighbour help on, a failed dot is *predicted*: the affine map that carries its
   neighbours (the ``n_neighbours`` nearest dots on the neutral face, tracked both at the dot's
   last good frame and now) from that frame to t, applied to the dot's last good position;
   without neighbour help it is *missing*;
4. a predicted or missing dot is looked for near its predicted (or last) position every frame;
   a dark blob there that matches its patch makes it *tracked* again;
5. two tracked dots closer than a dot radius: the weaker one (lower NCC) fails (no identity swaps).

Flags: ``MISSING`` 0, ``TRACKED`` 1, ``PREDICTED`` 2, ``FILLED`` 3 (set later by gap filling).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from app.capture.dot_detect import blackhat
from app.errors import Cancelled

MISSING, TRACKED, PREDICTED, FILLED = 0, 1, 2, 3
FLAG_NAMES = {MISSING: "missing", TRACKED: "tracked", PREDICTED: "predicted", FILLED: "filled"}


@dataclass
class TrackerSettings:
    radius_px: float = 3.5          # dot radius in the image
    win: int = 15                   # Lucas-Kanade window, px
    levels: int = 3                 # pyramid levels above the full image
    fb_px: float = 1.0              # forward-backward round-trip tolerance, px
    min_ncc: float = 0.5            # appearance check against the dot's start patch
    min_contrast_share: float = 0.35
    neighbours: bool = True         # neighbour assistance on/off
    n_neighbours: int = 6
    search_px: float = 6.0          # re-acquisition radius around the predicted position, px


@dataclass
class Tracks:
    """Tracking result for T frames and K dots.

    positions: (T, K, 2) float64 px (u, v), NaN where missing.
    flags: (T, K) uint8, MISSING / TRACKED / PREDICTED / FILLED.
    names: (K,) str; fps: frames per second; start: the frame detection ran on.
    """

    positions: np.ndarray
    flags: np.ndarray
    names: np.ndarray
    fps: float = 25.0
    start: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    def flag_shares(self) -> dict[str, float]:
        return {FLAG_NAMES[f]: float((self.flags == f).mean()) for f in FLAG_NAMES}


def neighbour_graph(neutral: np.ndarray, k: int = 6) -> np.ndarray:
    """(K, k) indices of each dot's k nearest other dots on the neutral face ((K, 2|3) points)."""
    pts = np.asarray(neutral, dtype=np.float64)
    return cKDTree(pts).query(pts, k=k + 1)[1][:, 1:]


def _affine_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Least-squares (2, 3) affine map src -> dst ((n, 2) each, n >= 3); None when degenerate."""
    if src.shape[0] < 3:
        return None
    X = np.hstack([src, np.ones((src.shape[0], 1))])
    sol, _, rank, _ = np.linalg.lstsq(X, dst, rcond=None)
    if rank < 3:
        return None
    return sol.T


class _Patches:
    """Fast local measurements on one frame: dot centre refinement, contrast, NCC."""

    def __init__(self, gray: np.ndarray, radius_px: float, near: np.ndarray | None = None,
                 margin: int = 40):
        self.gray = gray
        if near is None or not np.isfinite(near).any():
            self.bh = blackhat(gray, radius_px)
        else:       # only around the dots (the face): the rest of the frame is never looked at
            f = near[np.isfinite(near).all(1)]
            h, w = gray.shape
            x0, y0 = np.maximum(np.floor(f.min(0)).astype(int) - margin, 0)
            x1, y1 = np.ceil(f.max(0)).astype(int) + margin + 1
            x1, y1 = min(x1, w), min(y1, h)
            self.bh = np.zeros(gray.shape, np.float32)
            if x1 > x0 and y1 > y0:
                self.bh[y0:y1, x0:x1] = blackhat(gray[y0:y1, x0:x1], radius_px)
        self.r = radius_px
        h, w = gray.shape
        self.h, self.w = h, w
        rr = int(np.ceil(1.3 * radius_px)) + 1
        dv, du = np.mgrid[-rr:rr + 1, -rr:rr + 1]
        self.rr, self.du, self.dv = rr, du, dv
        pr = int(np.ceil(2 * radius_px))
        self.pr = pr
        pv, pu = np.mgrid[-pr:pr + 1, -pr:pr + 1]
        self.pu, self.pv = pu, pv

    def _inside(self, p: np.ndarray, margin: int) -> np.ndarray:
        return (np.isfinite(p).all(1) & (p[:, 0] >= margin) & (p[:, 1] >= margin)
                & (p[:, 0] < self.w - 1 - margin) & (p[:, 1] < self.h - 1 - margin))

    def refine(self, p: np.ndarray, iters: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 2) -> refined (n, 2), contrast (n,) grey levels, ok (n,) bool (inside image)."""
        p = np.array(p, dtype=np.float64)
        ok = self._inside(p, max(self.rr, self.pr) + 1)
        contrast = np.zeros(len(p))
        if not ok.any():
            return p, contrast, ok
        q = p[ok]
        for _ in range(iters):
            iu, iv = np.round(q[:, 0]).astype(int), np.round(q[:, 1]).astype(int)
            patch = self.bh[iv[:, None, None] + self.dv[None], iu[:, None, None] + self.du[None]]
            fu = self.du[None] - (q[:, 0] - iu)[:, None, None]
            fv = self.dv[None] - (q[:, 1] - iv)[:, None, None]
            disc = (fu ** 2 + fv ** 2) <= (1.2 * self.r) ** 2
            wts = patch * disc
            s = wts.sum(axis=(1, 2))
            good = s > 1e-6
            du_ = np.where(good, (wts * fu).sum(axis=(1, 2)) / np.maximum(s, 1e-9), 0.0)
            dv_ = np.where(good, (wts * fv).sum(axis=(1, 2)) / np.maximum(s, 1e-9), 0.0)
            q = q + np.stack([du_, dv_], 1)
            q[:, 0] = np.clip(q[:, 0], self.rr + 1, self.w - self.rr - 2)
            q[:, 1] = np.clip(q[:, 1], self.rr + 1, self.h - self.rr - 2)
        iu, iv = np.round(q[:, 0]).astype(int), np.round(q[:, 1]).astype(int)
        core = self.bh[iv[:, None, None] + np.array([-1, 0, 1])[None, :, None],
                       iu[:, None, None] + np.array([-1, 0, 1])[None, None, :]]
        contrast[ok] = core.mean(axis=(1, 2))
        p[ok] = q
        return p, contrast, ok

    def patches(self, p: np.ndarray) -> np.ndarray:
        """(n, 2) -> (n, S, S) float32 grey patches around the rounded positions (0 outside)."""
        out = np.zeros((len(p), 2 * self.pr + 1, 2 * self.pr + 1), np.float32)
        ok = self._inside(p, self.pr + 1)
        if ok.any():
            iu, iv = np.round(p[ok, 0]).astype(int), np.round(p[ok, 1]).astype(int)
            out[ok] = self.gray[iv[:, None, None] + self.pv[None], iu[:, None, None] + self.pu[None]]
        return out


def _ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, S, S) x (n, S, S) -> (n,) normalised cross-correlation."""
    a = a.reshape(len(a), -1) - a.reshape(len(a), -1).mean(1, keepdims=True)
    b = b.reshape(len(b), -1) - b.reshape(len(b), -1).mean(1, keepdims=True)
    den = np.sqrt((a * a).sum(1) * (b * b).sum(1))
    return np.where(den > 1e-6, (a * b).sum(1) / np.maximum(den, 1e-6), 0.0)


def track_dots(source, start_positions: np.ndarray, names, *, neutral: np.ndarray | None = None,
               settings: TrackerSettings | None = None, start: int = 0, stop: int | None = None,
               progress: Callable[[float, str], None] | None = None,
               cancelled: Callable[[], bool] | None = None,
               frames: list[np.ndarray] | None = None) -> Tracks:
    """Track K dots forward from frame ``start`` of ``source`` (a FrameSource).

    ``start_positions`` (K, 2) px, NaN for dots not found at the start (they are looked for
    from their neighbours' motion); ``neutral`` (K, 2|3) dot positions on the neutral face for
    the neighbourhood graph (default: the start positions). ``frames`` (optional) are grey
    frames already in memory (benchmarks). ``cancelled()`` true -> :class:`Cancelled`.
    """
    st = settings or TrackerSettings()
    p0 = np.asarray(start_positions, dtype=np.float64)
    k = p0.shape[0]
    n_total = len(frames) if frames is not None else source.n_frames
    stop = n_total if stop is None else min(int(stop), n_total)
    T = stop - start
    get = (lambda i: frames[i]) if frames is not None else source.gray
    pos = np.full((T, k, 2), np.nan)
    flags = np.zeros((T, k), np.uint8)
    graph_pts = neutral if neutral is not None else np.where(np.isfinite(p0), p0, 0.0)
    nbrs = neighbour_graph(graph_pts, min(st.n_neighbours, k - 1))
    lk = dict(winSize=(st.win, st.win), maxLevel=st.levels,
              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))

    g = get(start)
    meas = _Patches(g, st.radius_px)
    found = np.isfinite(p0).all(1)
    p, contrast, ok = meas.refine(np.where(found[:, None], p0, 0.0))
    found &= ok
    pos[0, found] = p[found]
    flags[0, found] = TRACKED
    ref_patch = meas.patches(np.where(found[:, None], p, 0.0))
    ref_contrast = np.where(found, np.maximum(contrast, 1.0), np.nan)
    last_good = np.where(found, 0, -1)
    if st.neighbours and (~found).any():
        _predict(pos, flags, 0, ~found, nbrs, last_good)
    prev_g = g
    pyr_prev = prev_g
    for t in range(1, T):
        if cancelled is not None and cancelled():
            raise Cancelled()
        g = get(start + t)
        pyr = g
        meas = _Patches(g, st.radius_px, near=pos[t - 1])
        alive = flags[t - 1] == TRACKED
        idx = np.flatnonzero(alive)
        new = np.full((k, 2), np.nan)
        good = np.zeros(k, bool)
        if idx.size:
            a = pos[t - 1, idx].astype(np.float32).reshape(-1, 1, 2)
            guess = a.reshape(-1, 2).copy()
            if st.neighbours and t >= 2:
                # motion prior: the median velocity of the dot and its neighbours at t-1
                vel = pos[t - 1] - pos[t - 2]
                vel[~((flags[t - 1] == TRACKED) & (flags[t - 2] == TRACKED))] = np.nan
                grp = np.concatenate([vel[idx, None, :], vel[nbrs[idx]]], axis=1)
                has = np.isfinite(grp[..., 0]).any(1)
                if has.any():
                    guess[has] += np.nanmedian(grp[has], axis=1)
            # two hypotheses: a shallow pyramid from the motion prior first (coarse levels can
            # be pulled away by the mouth opening), and for the dots it loses, the full pyramid
            # from the last position (large motion); each must pass the round trip
            b = guess.astype(np.float32).reshape(-1, 1, 2)
            ok_lk = np.zeros(idx.size, bool)
            todo = np.arange(idx.size)
            for lv, from_prior in ((1, True), (st.levels, False)):
                if todo.size == 0:
                    break
                kw = dict(lk, maxLevel=lv)
                a_s = a[todo]
                if from_prior:
                    b_s, s1, _ = cv2.calcOpticalFlowPyrLK(pyr_prev, pyr, a_s, b[todo].copy(),
                                                          flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                          **kw)
                else:
                    b_s, s1, _ = cv2.calcOpticalFlowPyrLK(pyr_prev, pyr, a_s, None, **kw)
                c, s2, _ = cv2.calcOpticalFlowPyrLK(pyr, pyr_prev, b_s, None, **kw)
                fb = np.linalg.norm((c - a_s).reshape(-1, 2), axis=1)
                ok_h = (s1.ravel() == 1) & (s2.ravel() == 1) & (fb < st.fb_px)
                b[todo[ok_h]] = b_s[ok_h]
                ok_lk[todo[ok_h]] = True
                todo = todo[~ok_h]
            b = b.reshape(-1, 2).astype(np.float64)
            new[idx] = b
            good[idx] = ok_lk
        good &= np.isfinite(ref_contrast)
        # predicted dots: LK from a prediction is not evidence; they must be re-acquired
        good &= flags[t - 1] == TRACKED
        if good.any():
            gi = np.flatnonzero(good)
            q, con, okq = meas.refine(new[gi])
            ncc = _ncc(meas.patches(q), ref_patch[gi])
            passed = okq & (con >= st.min_contrast_share * ref_contrast[gi]) & (ncc >= st.min_ncc)
            passed &= np.linalg.norm(q - new[gi], axis=1) < 1.5 * st.radius_px
            new[gi] = q
            good[gi] = passed
            score = np.zeros(k)
            score[gi] = ncc
        else:
            score = np.zeros(k)
        # a collision is won by the dot that moved less (the other one jumped onto it)
        move = np.linalg.norm(new - pos[t - 1], axis=1)
        good = _resolve_collisions(new, good, -np.nan_to_num(move, nan=1e9), st.radius_px)
        pos[t, good] = new[good]
        flags[t, good] = TRACKED
        last_good[good] = t
        lost = ~good
        if lost.any():
            if st.neighbours:
                _predict(pos, flags, t, lost, nbrs, last_good)
                guess = pos[t].copy()
            else:
                guess = np.full((k, 2), np.nan)
                seen = last_good >= 0
                guess[seen] = pos[last_good[seen], np.flatnonzero(seen)]
            _reacquire(meas, pos, flags, t, lost & np.isfinite(guess).all(1), guess, ref_patch,
                       ref_contrast, st, last_good)
        prev_g, pyr_prev = g, pyr
        if progress is not None and (t % 10 == 0 or t == T - 1):
            progress(t / max(T - 1, 1), f"frame {start + t} of {stop}")
    return Tracks(pos, flags, np.asarray(names).astype(str), float(getattr(source, "fps", 25.0)
                                                                     if source is not None
                                                                     else 25.0), start)


def _predict(pos, flags, t, lost, nbrs, last_good) -> None:
    """Predict lost dots at frame t from their neighbours' motion since the dot's last good frame."""
    for i in np.flatnonzero(lost):
        a = last_good[i]
        if a < 0:
            continue
        nb = nbrs[i]
        ok = (flags[a, nb] == TRACKED) & (flags[t, nb] == TRACKED)
        if ok.sum() >= 3:
            M = _affine_fit(pos[a, nb[ok]], pos[t, nb[ok]])
        else:
            M = None
        if M is None:
            if ok.sum() >= 1:           # translation of whatever neighbours remain
                pos[t, i] = pos[a, i] + (pos[t, nb[ok]] - pos[a, nb[ok]]).mean(0)
                flags[t, i] = PREDICTED
            continue
        pos[t, i] = M[:, :2] @ pos[a, i] + M[:, 2]
        flags[t, i] = PREDICTED


def _reacquire(meas, pos, flags, t, want, guess, ref_patch, ref_contrast, st, last_good) -> None:
    """Look for lost dots near ``guess`` (K, 2) in frame t; found ones become TRACKED."""
    idx = np.flatnonzero(want & np.isfinite(ref_contrast))
    if idx.size == 0:
        return
    taken = pos[t][flags[t] == TRACKED]
    tree = cKDTree(taken) if len(taken) else None
    # candidate starts on a small grid around the guess, refined to the nearest dark centre
    offs = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], float) * (st.search_px / 2)
    # never further than 0.45 of the distance to the nearest other dot (at its last good frame)
    limit = np.full(idx.size, st.search_px)
    for j, i in enumerate(idx):
        a = last_good[i]
        if a >= 0:
            dd = np.linalg.norm(pos[a] - pos[a, i], axis=1)
            dd[i] = np.inf
            dd[~np.isfinite(dd)] = np.inf
            limit[j] = min(st.search_px, 0.45 * dd.min())
    best = np.full((idx.size, 2), np.nan)
    best_s = np.full(idx.size, -np.inf)
    for o in offs:
        q, con, okq = meas.refine(guess[idx] + o, iters=3)
        ncc = _ncc(meas.patches(q), ref_patch[idx])
        d = np.linalg.norm(q - guess[idx], axis=1)
        passed = (okq & (con >= st.min_contrast_share * 1.2 * ref_contrast[idx])
                  & (ncc >= st.min_ncc + 0.1) & (d <= limit))
        if tree is not None:
            passed &= tree.query(q)[0] > 1.5 * st.radius_px
        better = passed & (ncc > best_s)
        best[better], best_s[better] = q[better], ncc[better]
    hit = np.isfinite(best_s)
    # the blob must be nearer to this dot's guess than to any other dot's current place (tracked
    # or predicted): otherwise it is most likely that other dot
    others = pos[t].copy()
    for j, i in enumerate(idx):
        if not hit[j]:
            continue
        d_self = np.linalg.norm(best[j] - guess[i])
        d = np.linalg.norm(others - best[j], axis=1)
        d[i] = np.inf
        d[~np.isfinite(d)] = np.inf
        if d.min() < d_self:
            hit[j] = False
    for j, i in enumerate(idx):
        if hit[j]:
            pos[t, i] = best[j]
            flags[t, i] = TRACKED
            last_good[i] = t


def _resolve_collisions(new, good, score, radius_px) -> np.ndarray:
    """Two tracked dots within a radius of each other: keep the one with the higher score."""
    gi = np.flatnonzero(good)
    if gi.size < 2:
        return good
    pairs = cKDTree(new[gi]).query_pairs(radius_px)
    good = good.copy()
    for a, b in pairs:
        ia, ib = gi[a], gi[b]
        if score[ia] >= score[ib]:
            good[ib] = False
        else:
            good[ia] = False
    return good
