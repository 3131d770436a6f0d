"""Neighbour-assisted dot tracking: pyramidal Lucas-Kanade with appearance checks, dot-centre
refinement, identity checks and their repair, prediction of lost dots from their neighbours,
re-acquisition.

Per frame t (K dots, positions in px, (u, v)):

1. every dot that was tracked (or doubtful) at t-1 is followed by ``cv2.calcOpticalFlowPyrLK``:
   first a shallow pyramid from a motion prior (the median velocity of the dot and its
   neighbours), then, for the dots that one loses, the full pyramid from the last position;
   with ``fb_px`` set, the result is tracked backwards and a dot whose round trip misses by
   more than ``fb_px`` fails;
2. the new position is snapped to the dot's dark centre (darkness-weighted centroid on a disc,
   twice; :mod:`app.capture.patches`), which removes the slow drift of template tracking; a dot
   whose centre is not dark enough (``min_contrast_share`` of its start contrast) or whose patch
   no longer looks like its start patch (normalised cross-correlation below ``min_ncc``) fails:
   it is hidden (rolled-in lips), blurred or out of view;
3. with ``check`` on, the dots are checked against the layout (:mod:`app.capture.identity`: a
   jump against the neighbours' motion, a turned-over triangle of the layout, two dots on one
   blob); a dot that fails is *doubtful*, and stays so while it is followed from a doubtful
   sample. With ``repair`` on too, the doubtful dots are re-assigned to the frame's blobs under
   their neighbours' motion (nearest first, one blob each); the ones without a blob are lost;
   before the checks, a dot that Lucas-Kanade pulled onto an edge is put back on its blob
   (``IdentityChecker.rescue``), and a tracked sample whose patch no longer looks like its start
   patch is shown doubtful (``IdentityChecker.looks_doubtful``).
   With ``check`` off, of two dots closer than a radius the one that moved more fails;
4. with neighbour help on, a failed dot is *predicted*: the affine map that carries its
   neighbours (the ``n_neighbours`` nearest dots on the neutral face, tracked both at the dot's
   last good frame and now) from that frame to t, applied to the dot's last good position;
   without neighbour help it is *missing*;
5. a predicted or missing dot is looked for near its predicted (or last) position every frame:
   the darkest dot-sized blob within reach (never further than 0.45 of the distance to its
   nearest dot), not on another dot, nearer to this dot's guess than to any other dot, that
   matches its patch makes it *tracked* again (one blob per dot).

Flags: ``MISSING`` 0, ``TRACKED`` 1, ``PREDICTED`` 2, ``FILLED`` 3 (set later by gap filling),
``DOUBTFUL`` 4 (a position whose identity is in doubt; left out of Viseme Space like the others
that are not tracked).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from app.capture.identity import IdentityChecker, affine_carry
from app.capture.patches import FrameMeasure, ncc
from app.errors import Cancelled

MISSING, TRACKED, PREDICTED, FILLED, DOUBTFUL = 0, 1, 2, 3, 4
FLAG_NAMES = {MISSING: "missing", TRACKED: "tracked", PREDICTED: "predicted", FILLED: "filled",
              DOUBTFUL: "doubtful"}


@dataclass
class TrackerSettings:
    radius_px: float = 3.5          # dot radius in the image
    win: int = 15                   # Lucas-Kanade window, px
    levels: int = 3                 # pyramid levels above the full image
    fb_px: float | None = 1.0       # forward-backward round-trip tolerance, px (None: no trip)
    min_ncc: float = 0.5            # appearance check against the dot's start patch
    min_contrast_share: float = 0.35
    neighbours: bool = True         # neighbour assistance on/off
    n_neighbours: int = 6
    search_px: float = 6.0          # re-acquisition radius around the predicted position, px
    check: bool = True              # identity check: doubtful samples are flagged
    repair: bool = True             # doubtful dots re-assigned to the frame's blobs


@dataclass
class Tracks:
    """Tracking result for T frames and K dots.

    positions: (T, K, 2) float64 px (u, v), NaN where missing.
    flags: (T, K) uint8, MISSING / TRACKED / PREDICTED / FILLED / DOUBTFUL.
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


def _row_median(a: np.ndarray) -> np.ndarray:
    """(n, m, 2) with NaN rows -> (n, 2) median over m of the finite entries (NaN if none)."""
    cnt = np.isfinite(a[..., 0]).sum(1)
    s = np.sort(a, axis=1)
    out = np.full((a.shape[0], 2), np.nan)
    ok = cnt > 0
    r = np.flatnonzero(ok)
    c = cnt[ok]
    out[ok] = 0.5 * (s[r, (c - 1) // 2] + s[r, c // 2])
    return out


def _lk_settings(st: TrackerSettings) -> dict:
    return dict(winSize=(st.win, st.win), maxLevel=st.levels,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))


def track_dots(source, start_positions: np.ndarray, names, *, neutral: np.ndarray | None = None,
               settings: TrackerSettings | None = None, start: int = 0, stop: int | None = None,
               progress: Callable[[float, str], None] | None = None,
               cancelled: Callable[[], bool] | None = None,
               frames: list[np.ndarray] | None = None,
               start_guess: np.ndarray | None = None) -> Tracks:
    """Track K dots forward from frame ``start`` of ``source`` (a FrameSource).

    ``start_positions`` (K, 2) px, NaN for dots not found at the start (they are looked for
    from their neighbours' motion); ``neutral`` (K, 2|3) dot positions on the neutral face for
    the neighbourhood graph (default: the start positions). ``frames`` (optional) are grey
    frames already in memory, indexed like the source. ``start_guess`` (K, 2): where the dots
    not found at the start should be (the layout through the assignment's fit); they start as
    predicted there, so that no other dot takes their blob unseen, and can be found later.
    ``cancelled()`` true -> :class:`Cancelled`. Each frame is read once.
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
    doubt_log = np.zeros((T, k), bool)            # check without repair: flags set at the end
    doubt_look = np.zeros((T, k), bool)           # tracked, but not looking like the dot
    graph_pts = neutral if neutral is not None else np.where(np.isfinite(p0), p0, 0.0)
    nbrs = neighbour_graph(graph_pts, min(st.n_neighbours, k - 1))
    lk = _lk_settings(st)
    r = st.radius_px

    g = get(start)
    meas = FrameMeasure(g, r)
    found = np.isfinite(p0).all(1)
    p, contrast, ok = meas.refine(np.where(found[:, None], p0, 0.0))
    found &= ok
    pos[0, found] = p[found]
    flags[0, found] = TRACKED
    ref_patch = meas.patches(np.where(found[:, None], p, 0.0))
    ref_contrast = np.where(found, np.maximum(contrast, 1.0), np.nan)
    if start_guess is not None and st.neighbours and found.any() and (~found).any():
        # dots not found at the start: the typical dot's look, placed where the layout says
        g0 = np.asarray(start_guess, dtype=np.float64)
        seen = ~found & np.isfinite(g0).all(1)
        ref_patch[~found] = np.median(ref_patch[found], axis=0)
        ref_contrast[~found] = float(np.median(ref_contrast[found]))
        pos[0, seen] = g0[seen]
        flags[0, seen] = PREDICTED
    checker = IdentityChecker.from_start(np.where(found[:, None], p, np.nan), nbrs, r)
    reach = np.minimum(st.search_px, 0.45 * checker.spacing)
    last_good = np.where(found | (flags[0] == PREDICTED), 0, -1)
    if st.neighbours and (~found & (last_good < 0)).any():
        _predict(pos, flags, 0, ~found & (last_good < 0), nbrs, last_good)
    prev_g = g

    def appearance(ix, q):
        """Appearance checks of candidate positions q (n, 2) for dots ix: refined, ok, NCC."""
        qq, con, okq = meas.refine(q)
        nc = ncc(meas.patches(qq), ref_patch[ix])
        return qq, okq & (con >= st.min_contrast_share * ref_contrast[ix]) & (nc >= st.min_ncc), nc

    def accept(ix, q):
        """Appearance checks of candidate positions q (n, 2) for dots ix: refined, ok."""
        return appearance(ix, q)[:2]

    for t in range(1, T):
        if cancelled is not None and cancelled():
            raise Cancelled()
        g = get(start + t)
        meas = FrameMeasure(g, r)
        fl = flags[t - 1]
        alive = ((fl == TRACKED) | (fl == DOUBTFUL)) & np.isfinite(ref_contrast)
        new = np.full((k, 2), np.nan)
        good = np.zeros(k, bool)
        idx = np.flatnonzero(alive)
        if idx.size:
            b, ok_lk = _follow(prev_g, g, pos, flags, t, idx, nbrs, st, lk)
            new[idx] = b
            good[idx] = ok_lk
        if good.any():
            gi = np.flatnonzero(good)
            q, passed, nc = appearance(gi, new[gi])
            passed &= np.linalg.norm(q - new[gi], axis=1) < 1.5 * r
            new[gi] = q
            good[gi] = passed
            if st.check and st.repair:      # a dot pulled off by an edge: back onto its blob
                checker.rescue(meas, pos[t - 1], new, good, gi, nc, appearance, ref_patch,
                               lost=fl == PREDICTED)
        unsure = np.zeros(k, bool)
        if st.check:
            # where the dots lost at t-1 should be now: moved with their neighbours
            ghosts = None
            res, med = checker.residuals(pos[t - 1], new, good)
            was_lost = (fl == PREDICTED) & np.isfinite(pos[t - 1]).all(1)
            if was_lost.any():
                ghosts = np.where(was_lost[:, None], pos[t - 1] + np.nan_to_num(med), np.nan)
            L = checker.drift_frames
            ref = ref_ok = None
            if L and t > L:
                ref, ref_ok = pos[t - L], flags[t - L] == TRACKED
            doubt, _ = checker.check(pos[t - 1], new, good, ghosts, ref, ref_ok, res=res)
            doubt |= good & (flags[t - 1] == DOUBTFUL if st.repair else doubt_log[t - 1])
        if st.check and st.repair:
            pred = _predicted_for(pos, flags, t, new, good, doubt, nbrs, last_good, checker)
            new, fixed, unsure = checker.repair(meas, pred, new, good, doubt, accept, ghosts,
                                                sticky=flags[t - 1] == DOUBTFUL)
            good = (good & ~doubt) | fixed | unsure
        else:
            move = np.linalg.norm(new - pos[t - 1], axis=1)
            good = _resolve_collisions(new, good, -np.nan_to_num(move, nan=1e9), r)
            if st.check:
                doubt_log[t] = doubt & good
        pos[t, good] = new[good]
        flags[t, good] = TRACKED
        flags[t, unsure] = DOUBTFUL
        last_good[good & ~unsure] = t
        lost = ~good
        last_before = last_good.copy()
        if lost.any():
            if st.neighbours:
                _predict(pos, flags, t, lost, nbrs, last_good)
                guess = pos[t].copy()
            else:
                guess = np.full((k, 2), np.nan)
                seen = last_good >= 0
                guess[seen] = pos[last_good[seen], np.flatnonzero(seen)]
            back = _reacquire(meas, pos, flags, t, lost & np.isfinite(guess).all(1), guess,
                              accept, reach, r, last_good,
                              checker.clear_share if st.check and st.repair else None)
            if st.check and st.repair and back.any():
                # a re-acquired dot must not turn the layout over or sit on another dot
                have = (flags[t] == TRACKED) | (flags[t] == DOUBTFUL)
                _, why = checker.check(pos[t], pos[t], have, blame=back)
                bad = back & (why["fold"] | why["merge"])
                if bad.any():
                    flags[t, bad] = PREDICTED
                    pos[t, bad] = guess[bad]
                    last_good[bad] = last_before[bad]
        if st.check:                        # tracked, but no longer looking like its dot
            doubt_look[t] = checker.looks_doubtful(meas, pos, flags, t, ref_patch, TRACKED)
        prev_g = g
        if progress is not None and (t % 10 == 0 or t == T - 1):
            progress(t / max(T - 1, 1), f"frame {start + t} of {stop}")
    flags[(doubt_log | doubt_look) & (flags == TRACKED)] = DOUBTFUL
    fps = float(getattr(source, "fps", 25.0)) if source is not None else 25.0
    return Tracks(pos, flags, np.asarray(names).astype(str), fps, start)


def _follow(prev_g, g, pos, flags, t, idx, nbrs, st, lk) -> tuple[np.ndarray, np.ndarray]:
    """Lucas-Kanade for dots ``idx`` from t-1 to t: (n, 2) new positions and (n,) success."""
    a = pos[t - 1, idx].astype(np.float32).reshape(-1, 1, 2)
    guess = a.reshape(-1, 2).copy()
    if st.neighbours and t >= 2:
        # motion prior: the median velocity of the dot and its neighbours at t-1
        vel = pos[t - 1] - pos[t - 2]
        vel[~((flags[t - 1] == TRACKED) & (flags[t - 2] == TRACKED))] = np.nan
        grp = np.concatenate([vel[idx, None, :], vel[nbrs[idx]]], axis=1)
        m = _row_median(grp)
        has = np.isfinite(m[:, 0])
        guess[has] += m[has].astype(np.float32)
    # two hypotheses: a shallow pyramid from the motion prior first (coarse levels can be
    # pulled away by the mouth opening), and for the dots it loses, the full pyramid from the
    # last position (large motion)
    b = guess.reshape(-1, 1, 2).copy()
    ok_lk = np.zeros(idx.size, bool)
    todo = np.arange(idx.size)
    for lv, from_prior in ((1, True), (st.levels, False)):
        if todo.size == 0:
            break
        kw = dict(lk, maxLevel=lv)
        a_s = a[todo]
        if from_prior:
            b_s, s1, _ = cv2.calcOpticalFlowPyrLK(prev_g, g, a_s, b[todo].copy(),
                                                  flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **kw)
        else:
            b_s, s1, _ = cv2.calcOpticalFlowPyrLK(prev_g, g, a_s, None, **kw)
        ok_h = s1.ravel() == 1
        if st.fb_px is not None and ok_h.any():
            c, s2, _ = cv2.calcOpticalFlowPyrLK(g, prev_g, b_s, None, **kw)
            fb = np.linalg.norm((c - a_s).reshape(-1, 2), axis=1)
            ok_h &= (s2.ravel() == 1) & (fb < st.fb_px)
        b[todo[ok_h]] = b_s[ok_h]
        ok_lk[todo[ok_h]] = True
        todo = todo[~ok_h]
    return b.reshape(-1, 2).astype(np.float64), ok_lk


def _predicted_for(pos, flags, t, new, good, doubt, nbrs, last_good, checker) -> np.ndarray:
    """Where the doubtful dots should be at t by their trusted neighbours: the median move of
    the neighbours since t-1 for a dot tracked at t-1, the neighbours' affine motion since the
    dot's last good frame for one that was already doubtful (its t-1 place is in doubt)."""
    trusted = good & ~doubt
    _, med = checker.residuals(pos[t - 1], new, good, trusted)
    out = pos[t - 1] + med
    was = doubt & (flags[t - 1] == DOUBTFUL)
    if was.any():           # _predict works on row t: fill it with the trusted dots for now
        save_p, save_f = pos[t].copy(), flags[t].copy()
        pos[t] = np.where(trusted[:, None], new, np.nan)
        flags[t] = np.where(trusted, TRACKED, MISSING)
        _predict(pos, flags, t, was, nbrs, last_good)
        got = was & (flags[t] == PREDICTED)
        out[got] = pos[t, got]
        pos[t], flags[t] = save_p, save_f
    return out


def _predict(pos, flags, t, lost, nbrs, last_good) -> None:
    """Predict lost dots at frame t from their neighbours' motion since the dot's last good
    frame (an affine map fitted to the neighbours tracked at both frames, batched; a
    translation with one or two of them)."""
    L = np.flatnonzero(lost & (last_good >= 0))
    if L.size == 0:
        return
    a = last_good[L]
    nb = nbrs[L]                                                        # (n, m)
    ok = (flags[a[:, None], nb] == TRACKED) & (flags[t, nb] == TRACKED)
    out = affine_carry(pos[a[:, None], nb], pos[t, nb], ok, pos[a, L])
    have = np.isfinite(out).all(1)
    pos[t, L[have]] = out[have]
    flags[t, L[have]] = PREDICTED


def _reacquire(meas, pos, flags, t, want, guess, accept, reach, radius_px, last_good,
               doubt_share: float | None = None) -> np.ndarray:
    """Look for lost dots near ``guess`` (K, 2) in frame t; found ones become TRACKED (or
    DOUBTFUL, with ``doubt_share``, when the blob is not that much nearer their guess than any
    other dot's place: it may be the other dot's). Returns the (K,) bool mask of the dots found."""
    back = np.zeros(len(want), bool)
    idx = np.flatnonzero(want)
    if idx.size == 0:
        return back
    cand = meas.find_blob(guess[idx], reach[idx])
    got = np.isfinite(cand).all(1)
    if not got.any():
        return back
    idx, cand = idx[got], cand[got]
    q, ok = accept(idx, cand)
    ok &= np.isfinite(q).all(1)
    d_self = np.linalg.norm(q - guess[idx], axis=1)
    ok &= d_self <= reach[idx]
    occupied = (flags[t] == TRACKED) | (flags[t] == DOUBTFUL)
    sep = 1.5 * radius_px
    if occupied.any() and ok.any():
        d, _ = cKDTree(pos[t, occupied]).query(q)
        ok &= d > sep
    # the blob must be nearer to this dot's guess than to any other dot's current place
    # (tracked or predicted): otherwise it is most likely that other dot
    others = np.where(np.isfinite(pos[t]), pos[t], 1e9)
    placed: list[np.ndarray] = []
    for j in np.argsort(np.where(ok, d_self, np.inf)):
        if not ok[j]:
            break
        i = idx[j]
        d = np.linalg.norm(others - q[j], axis=1)
        d[i] = np.inf
        if d.min() < d_self[j]:
            continue
        if placed and np.min(np.linalg.norm(np.asarray(placed) - q[j], axis=1)) <= sep:
            continue
        placed.append(q[j])
        pos[t, i] = q[j]
        if doubt_share is not None and d_self[j] > doubt_share * d.min():
            flags[t, i] = DOUBTFUL
        else:
            flags[t, i] = TRACKED
            last_good[i] = t
        back[i] = True
    return back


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
