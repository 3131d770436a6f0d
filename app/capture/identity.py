"""Identity checks of tracked dots without ground truth, and their repair.

Painted dots all look alike, so Lucas-Kanade can follow a dot onto its neighbour's blob (the lips
rolling in or parting fast), two dots can end on one blob (one of them hidden behind the other's
surface), and a lost dot can be re-acquired on another dot's blob. Each frame, every dot that has
a new position is checked against the layout:

* **jump**: its move since the last frame differs from the median move of its neighbours (the
  nearest dots on the neutral face) by more than ``jump_share`` of its distance to the nearest
  other dot at the start frame; when the whole face moved more than ``wide_step_share`` of the
  dot spacing in the frame (a quick head movement), also against its ``n_wide`` nearest dots at
  the start (a small group that landed one dot over together agrees with its nearest
  neighbours);
* **fold**: a triangle of the start frame's Delaunay triangulation (long, thin ones left out)
  turned over, the dot being the one of its three corners that moved most against its
  neighbours: the layout's topology on the face was violated;
* **merge**: it is within ``merge_radii`` dot radii of another dot, or of where a lost dot
  should be (two identities on one blob);
* **slide**: it is more than ``drift_share`` of the dot spacing from where its neighbours'
  affine motion over the last ``drift_frames`` frames carries it (a slow slide onto another dot
  that no single frame's jump shows).

* **look**: a tracked dot whose patch looks less like its start patch than ``doubt_ncc``
  (normalised cross-correlation) is doubtful too (:meth:`IdentityChecker.looks_doubtful`): the
  tracker goes on following it, but it is shown in doubt rather than followed onto a lip or teeth
  edge or the mouth's gap as if it were the dot.

Before the checks, :meth:`IdentityChecker.rescue` puts back a dot that Lucas-Kanade followed
onto such an edge (it looks less like its dot than ``rescue_ncc``, and went elsewhere than its
neighbours' median move says): the place near that move where its start patch matches best
(:meth:`app.capture.patches.FrameMeasure.best_match`), if it looks like the dot and no other dot
sits there.

A dot that fails a check is *doubtful*. :func:`repair` then re-assigns the doubtful dots the way
the start frame is assigned: each one's position is predicted from its trusted neighbours' motion,
the darkest dot-sized blob near the prediction (within ``gate_share`` of the dot spacing) that
no trusted dot sits on is its candidate, and the candidates are given out one-to-one, nearest
first; a dot whose blob is not clearly nearer its own prediction than any other dot's (``clear_share``)
stays doubtful (and a dot doubtful since an earlier frame needs twice that margin), as does a
dot without a blob that Lucas-Kanade followed (it stays where it went); the rest are lost (predicted from its neighbours, looked for again every frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from app.capture.patches import ncc


@dataclass
class IdentityChecker:
    """The layout-derived data the checks need, made once from the start frame."""

    nbrs: np.ndarray               # (K, n) neighbour indices on the neutral face
    spacing: np.ndarray            # (K,) px, distance to the nearest other dot at the start
    tris: np.ndarray               # (M, 3) start-frame triangles
    tri_sign: np.ndarray           # (M,) orientation at the start (+1 / -1)
    radius_px: float
    p0: np.ndarray | None = None   # (K, 2) start-frame positions (NaN: not found)
    jump_share: float = 0.45
    fold_share: float = 0.2
    merge_radii: float = 1.6
    gate_share: float = 0.45
    clear_share: float = 0.35
    sticky_share: float = 0.0       # margin share for clearing a dot doubtful since before
    drift_frames: int = 0           # the slide check (0: off; it flagged mostly good dots)
    drift_share: float = 0.6
    rescue_ncc: float = 0.75         # a followed dot that looks less like its start patch...
    rescue_gain: float = 0.15        # ...moves to a blob that looks this much more like it
    doubt_ncc: float = 0.65          # a tracked sample that looks less like its dot: doubtful
    carry_share: float = 0.25        # ...unless its neighbours carry it there (share of spacing)
    wide: np.ndarray | None = None  # (K, n_wide) nearest dots at the start, for big steps
    wide_step_share: float = 0.4     # the wide check when the face moved this much of a spacing
    _last_look: np.ndarray | None = None

    @classmethod
    def from_start(cls, p0: np.ndarray, nbrs: np.ndarray, radius_px: float, n_wide: int = 16,
                   **kw) -> IdentityChecker:
        p0 = np.asarray(p0, dtype=np.float64)
        K = len(p0)
        ok = np.isfinite(p0).all(1)
        spacing = np.full(K, np.nan)
        idx = np.flatnonzero(ok)
        if idx.size >= 2:
            d, _ = cKDTree(p0[idx]).query(p0[idx], k=2)
            spacing[idx] = d[:, 1]
        med = float(np.nanmedian(spacing)) if np.isfinite(spacing).any() else 10.0
        spacing = np.where(np.isfinite(spacing), spacing, med)
        tris = np.zeros((0, 3), np.int64)
        sign = np.zeros(0)
        if idx.size >= 3:
            tri = idx[Delaunay(p0[idx]).simplices]
            a, b, c = p0[tri[:, 0]], p0[tri[:, 1]], p0[tri[:, 2]]
            e = np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                          np.linalg.norm(a - c, axis=1)], 1)
            area2 = _cross(b - a, c - a)
            # long edges span the mouth or the face's outline; thin triangles turn over when
            # the skin just foreshortens
            keep = (e.max(1) < 2.5 * med) & (np.abs(area2) > 0.25 * e.max(1) ** 2)
            tris, sign = tri[keep], np.sign(area2[keep])
        wide = None
        if idx.size > n_wide:
            q = np.where(ok[:, None], p0, 1e9)
            wide = idx[cKDTree(p0[idx]).query(q, k=n_wide + 1)[1][:, 1:]]
        return cls(np.asarray(nbrs), spacing, tris, sign, float(radius_px), p0.copy(), wide=wide,
                   **kw)

    def compression(self, now: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """(K,) area ratio of each dot's neighbourhood now against the start frame (the
        determinant of the neighbours' affine motion; NaN where it cannot be fitted). A dot on
        skin that turns away from the camera (about to be hidden behind the chin or a lip) has
        a small one."""
        nb = self.nbrs
        w = ok[nb] & np.isfinite(self.p0[nb]).all(2)
        M = affine_maps(self.p0[nb], now[nb], w)
        return np.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])

    # ------------------------------------------------------------------ the checks
    def residuals(self, prev: np.ndarray, new: np.ndarray, have: np.ndarray,
                  trusted: np.ndarray | None = None, nbrs: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """(K,) move of each dot against the median move of its neighbours (px; NaN without
        two moving neighbours) and (K, 2) that median move. ``have`` (K,) dots with a position
        at both frames; ``trusted`` (K,) restricts the neighbours used (default ``have``);
        ``nbrs`` (K, n) other neighbours than the layout's nearest."""
        nb = self.nbrs if nbrs is None else nbrs
        disp = np.where(have[:, None], new - prev, np.nan)
        use = have if trusted is None else (have & trusted)
        nd = np.where(use[nb][..., None], disp[nb], np.nan)                    # (K, n, 2)
        cnt = use[nb].sum(1)
        med = np.full((len(prev), 2), np.nan)
        ok = cnt >= 2
        if ok.any():
            s = np.sort(nd[ok], axis=1)          # NaNs sort last
            c = cnt[ok]
            lo, hi = (c - 1) // 2, c // 2
            r = np.arange(ok.sum())
            med[ok] = 0.5 * (s[r, lo] + s[r, hi])
        res = np.linalg.norm(disp - med, axis=1)
        return res, med

    def drift(self, ref: np.ndarray, ref_ok: np.ndarray, new: np.ndarray, have: np.ndarray
              ) -> np.ndarray:
        """(K,) px: how far each dot is from where its neighbours' affine motion since a frame
        ``drift_frames`` back (``ref`` (K, 2), ``ref_ok`` tracked there) puts it (NaN where it
        cannot be told): a slow slide onto another dot that no single frame's jump shows."""
        ok = ref_ok[self.nbrs] & have[self.nbrs]
        pred = affine_carry(ref[self.nbrs], new[self.nbrs], ok, ref)
        out = np.linalg.norm(new - pred, axis=1)
        out[~(have & ref_ok)] = np.nan
        return out

    def check(self, prev: np.ndarray, new: np.ndarray, have: np.ndarray,
              ghosts: np.ndarray | None = None, ref: np.ndarray | None = None,
              ref_ok: np.ndarray | None = None, blame: np.ndarray | None = None,
              res: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(K,) bool doubtful dots among ``have`` (a position at t-1 ``prev`` and at t
        ``new``), and the (K,) bool mask of each check. ``ghosts`` (K, 2): where the dots that
        are lost should be now (NaN for the others); a dot on a lost dot's place is doubtful
        too (it may have taken that dot's blob). ``blame`` (K,) bool: check only the layout
        (no jumps), a turned-over triangle being blamed on its ``blame`` corner (re-acquired
        dots). ``res``: :meth:`residuals` of these positions when already at hand."""
        K = len(prev)
        if blame is None:
            if res is None:
                res, _ = self.residuals(prev, new, have)
            r = np.nan_to_num(res, nan=0.0)
            jump = have & (r > self.jump_share * self.spacing)
            if self.wide is not None and have.sum() >= 3:
                # the whole face moved far in one frame (a quick head movement): a small group
                # of dots can land one dot over together, each agreeing with its nearest
                # neighbours; against a wider neighbourhood they stand out
                step = np.nanmedian(np.linalg.norm(new[have] - prev[have], axis=1))
                if step > self.wide_step_share * float(np.median(self.spacing)):
                    rw, _ = self.residuals(prev, new, have, nbrs=self.wide)
                    wide_jump = have & (np.nan_to_num(rw, nan=0.0) > self.jump_share * self.spacing)
                    r = np.maximum(r, np.nan_to_num(rw, nan=0.0))
                    jump |= wide_jump
        else:
            r = np.where(blame, np.inf, 0.0)
            jump = np.zeros(K, bool)
        fold = np.zeros(K, bool)
        if len(self.tris):
            t = self.tris
            on = have[t].all(1)
            if on.any():
                tt = t[on]
                p = new[tt]
                s = np.sign(_cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
                flip = s != self.tri_sign[on]
                if flip.any():
                    ft = tt[flip]
                    worst = ft[np.arange(len(ft)), np.argmax(r[ft], axis=1)]
                    fold[worst] = True
                    fold &= r > self.fold_share * self.spacing
        merge = np.zeros(K, bool)
        hi = np.flatnonzero(have)
        if hi.size >= 2:
            pairs = cKDTree(new[hi]).query_pairs(self.merge_radii * self.radius_px,
                                                 output_type="ndarray")
            if len(pairs):
                merge[hi[pairs.ravel()]] = True
            if ghosts is not None:
                gh = np.isfinite(ghosts).all(1) & ~have
                if gh.any():
                    d, _ = cKDTree(ghosts[gh]).query(new[hi])
                    merge[hi[d < self.merge_radii * self.radius_px]] = True
        slide = np.zeros(K, bool)
        if ref is not None:
            dr = np.nan_to_num(self.drift(ref, ref_ok, new, have), nan=0.0)
            slide = have & (dr > self.drift_share * self.spacing)
        return jump | fold | merge | slide, {"jump": jump, "fold": fold, "merge": merge,
                                             "slide": slide}

    # ------------------------------------------------------------------ appearance
    def rescue(self, meas, prev: np.ndarray, new: np.ndarray, good: np.ndarray,
               idx: np.ndarray, nc: np.ndarray, appearance, ref_patch: np.ndarray,
               lost: np.ndarray | None = None) -> np.ndarray:
        """Dots that Lucas-Kanade followed onto something that no longer looks like their dot
        (NCC against the start patch below ``rescue_ncc``: a lip or teeth edge pulled the
        window while the dot moved on with the skin) are looked for where their neighbours'
        median move puts them: the place within ``gate_share`` of the dot spacing that looks
        most like the dot's start patch replaces the position when it looks like the dot (NCC
        at least ``rescue_ncc`` and ``rescue_gain`` better than where Lucas-Kanade went, after
        the appearance checks), sits on no other dot (tracked, or lost and where ``ghosts``
        puts it) and is nearer this dot's prediction than any other dot's place.
        ``nc`` (n,) NCC of the dots ``idx`` at ``new`` (the others count as looking right);
        ``appearance(idx, q) -> (q_refined, ok, ncc)``; ``lost`` (K,) the dots lost at t-1
        (predicted at ``prev``). Returns the (K,) bool mask of the dots moved (``new`` is
        updated)."""
        moved = np.zeros(len(new), bool)
        nc_all = np.ones(len(new))
        nc_all[idx] = nc
        nc = nc_all
        ci = np.flatnonzero(good & (nc < self.rescue_ncc))
        if ci.size == 0:
            return moved
        _, med = self.residuals(prev, new, good)
        ghosts = None
        if lost is not None:
            gl = lost & np.isfinite(prev).all(1)
            ghosts = np.where(gl[:, None], prev + np.nan_to_num(med), np.nan)
        pred = prev[ci] + med[ci]
        # only a dot that went elsewhere than its neighbours say can be put back
        d_lk = np.linalg.norm(new[ci] - pred, axis=1)
        has = np.isfinite(pred).all(1) & (d_lk >= 1.0)
        ci, pred, d_lk = ci[has], pred[has], d_lk[has]
        if ci.size == 0:
            return moved
        cand, score = meas.best_match(pred, self.gate_share * self.spacing[ci], ref_patch[ci])
        got = np.isfinite(cand).all(1) & (score >= self.rescue_ncc)
        if not got.any():
            return moved
        ci, cand, pred, d_lk = ci[got], cand[got], pred[got], d_lk[got]
        q, ok, ncq = appearance(ci, cand)
        ok &= np.isfinite(q).all(1) & (ncq >= self.rescue_ncc) & (ncq >= nc[ci] + self.rescue_gain)
        # every other dot's place now: the followed ones where they went, the lost ones where
        # their neighbours carry them
        place = np.where(good[:, None], new, np.nan)
        if ghosts is not None:
            place = np.where(np.isfinite(place), place, ghosts)
        # the new place must agree better with the neighbours' motion than Lucas-Kanade's
        ok &= np.linalg.norm(q - pred, axis=1) + 0.5 <= d_lk
        for j in np.flatnonzero(ok):
            i = ci[j]
            d = np.linalg.norm(place - q[j], axis=1)
            d[i] = np.inf
            d = np.nan_to_num(d, nan=np.inf)
            if d.min() < max(self.merge_radii * self.radius_px, np.linalg.norm(q[j] - pred[j])):
                ok[j] = False
        new[ci[ok]] = q[ok]
        moved[ci[ok]] = True
        return moved

    def looks_doubtful(self, meas, pos: np.ndarray, flags: np.ndarray, t: int,
                       ref_patch: np.ndarray, tracked: int = 1) -> np.ndarray:
        """(K,) bool: the dots tracked at frame ``t`` (``flags[t] == tracked``; ``pos`` (T, K,
        2), ``flags`` (T, K) the tracks so far) whose patch looks less like their start patch
        than ``doubt_ncc`` (NCC: a lip or teeth edge, the gap of the mouth, a dot half rolled
        in), unless the dot is where its neighbours' affine motion since the last frame it
        looked like itself carries it (within ``carry_share`` of the dot spacing: the skin
        around it changed, not its identity). They are shown doubtful while the tracker goes
        on following them. Call once per frame, in order (it remembers when each dot last
        looked like itself)."""
        K = pos.shape[1]
        if self._last_look is None or len(self._last_look) != K:
            self._last_look = np.zeros(K, np.int64)
        out = np.zeros(K, bool)
        now = flags[t] == tracked
        ti = np.flatnonzero(now)
        if ti.size == 0:
            return out
        nc = ncc(meas.patches(pos[t, ti]), ref_patch[ti])
        li = ti[nc < self.doubt_ncc]
        self._last_look[ti[nc >= self.rescue_ncc]] = t
        if li.size:
            a = self._last_look[li]
            nb = self.nbrs[li]
            w = (flags[a[:, None], nb] == tracked) & now[nb]
            pred = affine_carry(pos[a[:, None], nb], pos[t, nb], w, pos[a, li])
            dev = np.linalg.norm(pos[t, li] - pred, axis=1)
            out[li] = ~(dev <= self.carry_share * self.spacing[li])
        return out

    # ------------------------------------------------------------------ the repair
    def repair(self, meas, predicted: np.ndarray, new: np.ndarray, have: np.ndarray,
               doubt: np.ndarray, accept, ghosts: np.ndarray | None = None,
               sticky: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Re-assign the ``doubt`` dots to blobs of the frame (``meas``, a FrameMeasure).

        ``predicted`` (K, 2): where each doubtful dot should be by its trusted neighbours'
        motion (the tracker's prediction); ``new`` (K, 2) the dots' positions now, ``have``
        which of them have one; ``ghosts`` (K, 2) where the lost dots should be (a blob nearer
        one of them than to the dot's prediction is not given out). ``accept(idx, q) ->
        (q_refined, ok)`` runs the tracker's appearance checks on
        candidate positions. Returns (positions (K, 2), re-assigned (K,) bool, still doubtful
        (K,) bool): re-assigned dots sit on their blob, still doubtful ones on the blob they
        could not be told apart from another dot's, the rest of ``doubt`` are lost.
        """
        pos = new.copy()
        trusted = have & ~doubt
        di = np.flatnonzero(doubt)
        fixed = np.zeros(len(new), bool)
        unsure = np.zeros(len(new), bool)
        if di.size == 0:
            return pos, fixed, unsure
        pred = predicted[di]
        # a dot already doubtful at t-1 is cleared only on a blob where LK followed it too
        was_ok = np.ones(di.size, bool) if sticky is None else ~sticky[di]
        gate = self.gate_share * self.spacing[di]
        cand = meas.find_blob(pred, gate)
        got = np.isfinite(cand).all(1) & np.isfinite(pred).all(1)
        q = np.full_like(cand, np.nan)
        if got.any():
            qq, okq = accept(di[got], cand[got])
            q[got] = np.where(okq[:, None], qq, np.nan)
        got = np.isfinite(q).all(1)
        taken = pos[trusted]
        tree = cKDTree(taken) if len(taken) else None
        min_sep = self.merge_radii * self.radius_px
        if tree is not None and got.any():
            d, _ = tree.query(q[got])
            got[np.flatnonzero(got)[d < min_sep]] = False
        # one blob per dot, nearest first; the blob must be nearer this dot's prediction than
        # any other doubtful dot's prediction or trusted dot's place
        d_own = np.linalg.norm(q - pred, axis=1)
        placed: list[np.ndarray] = []
        others_ref = np.concatenate([pred, taken]) if len(taken) else pred
        ref_idx = np.concatenate([di, np.flatnonzero(trusted)])
        if ghosts is not None:
            gi_ = np.flatnonzero(np.isfinite(ghosts).all(1) & ~have & ~doubt)
            others_ref = np.concatenate([others_ref, ghosts[gi_]])
            ref_idx = np.concatenate([ref_idx, gi_])
        comp = comp_ref = None
        if self.p0 is not None:
            now = np.where(trusted[:, None], new, np.nan)
            if ghosts is not None:
                now = np.where(np.isfinite(now), now, ghosts)
            c_all = self.compression(now, np.isfinite(now).all(1))
            comp, comp_ref = c_all[di], c_all[ref_idx]
        for j in np.argsort(np.where(got, d_own, np.inf)):
            if not got[j]:
                break
            if placed and np.min(np.linalg.norm(np.asarray(placed) - q[j], axis=1)) < min_sep:
                continue
            d_o = np.linalg.norm(others_ref - q[j], axis=1)
            d_o[j] = np.inf
            if d_o.min() <= d_own[j]:
                continue
            if comp is not None:
                # another dot should be on this blob too: the one whose skin turns away from
                # the camera (its neighbourhood shrinks) is the one hidden behind the other
                near = d_o < 2 * min_sep
                if near.any() and np.isfinite(comp_ref[near]).any() and np.isfinite(comp[j]) \
                        and comp[j] < 0.7 * np.nanmax(comp_ref[near]):
                    continue
            i = di[j]
            if not was_ok[j] and have[i] and np.linalg.norm(new[i] - q[j]) < self.radius_px:
                was_ok[j] = d_own[j] <= self.sticky_share * self.clear_share * d_o.min()
            pos[i] = q[j]
            placed.append(q[j])
            if d_own[j] > self.clear_share * d_o.min() or not was_ok[j]:
                unsure[i] = True
            else:
                fixed[i] = True
        # no blob for it: a dot that Lucas-Kanade followed stays where it went, in doubt (shown
        # to the technician); one without a position is lost
        left = doubt & have & ~fixed & ~unsure
        unsure[left] = True
        return pos, fixed, unsure


def affine_maps(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Batched least-squares affine maps (n, 3, 2) of ``src`` -> ``dst`` ((n, m, 2), mask or
    weights ``w`` (n, m)), applied as ``[x, y, 1] @ M``; NaN where fewer than 3 points or
    degenerate."""
    w = np.asarray(w, dtype=np.float64)
    src = np.where(w[..., None] > 0, src, 0.0)
    dst = np.where(w[..., None] > 0, dst, 0.0)
    X = np.concatenate([src, np.ones(src.shape[:2] + (1,))], axis=2)
    Xw = X * w[..., None]
    XtX = Xw.transpose(0, 2, 1) @ X
    XtY = Xw.transpose(0, 2, 1) @ dst
    det = np.linalg.det(XtX)
    scale = np.maximum(np.einsum("nii->n", XtX[:, :2, :2]), 1e-9)
    aff = ((w > 0).sum(1) >= 3) & (np.abs(det) > 1e-6 * scale ** 2)
    out = np.full((len(src), 3, 2), np.nan)
    if aff.any():
        out[aff] = np.linalg.solve(XtX[aff], XtY[aff])
    return out


def affine_carry(src: np.ndarray, dst: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Batched: for each of n dots, the least-squares affine map of its neighbours ``src`` ->
    ``dst`` ((n, m, 2), a mask ``w`` (n, m)) applied to ``p`` (n, 2); the neighbours' mean
    translation with one or two of them (or points on a line), NaN with none."""
    w = np.asarray(w, dtype=np.float64)
    M = affine_maps(src, dst, w)
    aff = np.isfinite(M).all((1, 2))
    out = np.full(p.shape, np.nan)
    if aff.any():
        out[aff] = np.einsum("ni,nij->nj", np.concatenate([p[aff], np.ones((aff.sum(), 1))], 1),
                             M[aff])
    tr = ~aff & ((w > 0).sum(1) >= 1)
    if tr.any():
        d = np.where(w[tr][..., None] > 0, dst[tr] - src[tr], 0.0)
        out[tr] = p[tr] + (d * w[tr][..., None]).sum(1) / w[tr].sum(1)[:, None]
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
