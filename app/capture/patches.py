"""Per-dot measurements on one grey frame, batched over the dots: centre refinement, darkness,
appearance (NCC) and a local blob search.

Everything works on small patches gathered around the dots (one fancy-indexing gather per
batch), never on the whole frame: a dot's darkness is how much darker it is than the skin
around it, ``max(0, background - grey)``, the background being the 75th percentile of a ring of
1.8 to 2.6 dot radii around the patch centre (skin, also beside a lip line). This is what the
black-hat image (closing minus image) measures, at the cost of a few thousand pixels per frame
instead of a morphological closing of the whole face.
"""

from __future__ import annotations

import numpy as np


class FrameMeasure:
    """Measurements on one (h, w) uint8 grey frame for dots of about ``radius_px``."""

    robust: bool = True

    def __init__(self, gray: np.ndarray, radius_px: float):
        self.gray = gray
        self.h, self.w = gray.shape
        self._flat = gray.reshape(-1)
        self.__dict__.update(_geometry(float(radius_px)))

    # ------------------------------------------------------------------ helpers
    def inside(self, p: np.ndarray, margin: int) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (np.isfinite(p).all(1) & (p[:, 0] >= margin) & (p[:, 1] >= margin)
                    & (p[:, 0] < self.w - 1 - margin) & (p[:, 1] < self.h - 1 - margin))

    def _take(self, c: np.ndarray, ou: np.ndarray, ov: np.ndarray) -> np.ndarray:
        """Grey levels at integer centres ``c`` (n, 2) plus offsets (any shape, the same for
        ``ou`` and ``ov``) -> (n, *offsets.shape) float32. The centres must be inside the
        frame by the offsets' reach (callers check with :meth:`inside`)."""
        base = (c[:, 1] * self.w + c[:, 0]).reshape((-1,) + (1,) * ou.ndim)
        return self._flat.take(base + (ov * self.w + ou)[None]).astype(np.float32)

    def _gather(self, c: np.ndarray, R: int) -> np.ndarray:
        """(n, 2) int centres -> (n, 2R+1, 2R+1) float32 grey patches (indices clipped)."""
        o = np.arange(-R, R + 1)
        return self._take(c, np.broadcast_to(o[None, :], (2 * R + 1, 2 * R + 1)),
                          np.broadcast_to(o[:, None], (2 * R + 1, 2 * R + 1)))

    def background(self, c: np.ndarray) -> np.ndarray:
        """(n, 2) int centres -> (n, 3) plane ``a + b du + c dv`` of the skin's shading around
        them, fitted to the ring of 1.8-2.6 radii (least squares, refitted on the brighter
        half of the ring so that a lip line or a neighbouring dot crossing it does not pull)."""
        ring = self._take(c, self.ring_u, self.ring_v)                         # (n, Nr)
        A = self._A
        coef = ring @ self._pinv.T
        if self.robust and len(ring):
            keep = (ring + 0.5 >= coef @ A.T).astype(np.float32)             # brighter half
            AtA = (keep @ self._AA).reshape(-1, 3, 3) + self._eps
            coef = np.linalg.solve(AtA, ((keep * ring) @ A)[..., None])[..., 0]
        return coef

    def darkness(self, c: np.ndarray, R: int) -> np.ndarray:
        """(n, 2R+1, 2R+1) darkness ``max(0, background - grey)`` around integer centres."""
        G = self._gather(c, R)
        coef = self.background(c)
        o = np.arange(-R, R + 1, dtype=np.float32)
        plane = coef[:, 0, None, None] + coef[:, 1, None, None] * o[None, None, :] + \
            coef[:, 2, None, None] * o[None, :, None]
        return np.maximum(plane - G, 0.0)

    # ------------------------------------------------------------------ measurements
    def refine(self, p: np.ndarray, iters: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 2) -> refined (n, 2), contrast (n,) grey levels, ok (n,) bool (inside image).

        The centre is the darkness-weighted centroid on a disc of 1.2 radii, ``iters`` times
        (at most ``max_shift`` px from the start); the contrast is the mean darkness of the
        3 x 3 pixels at the refined centre.
        """
        p = np.array(p, dtype=np.float64).reshape(-1, 2)
        n = len(p)
        ok = self.inside(p, self.R + 2)
        contrast = np.zeros(n)
        if not ok.any():
            return p, contrast, ok
        q = p[ok]
        c = np.round(q).astype(np.int64)
        D = self.darkness(c, self.rc)
        off = (q - c).astype(np.float32)
        o = self._o
        for _ in range(iters):
            fu = o[None, :] - off[:, 0, None]                                  # (n, S)
            fv = o[None, :] - off[:, 1, None]
            wts = D * ((fu[:, None, :] ** 2 + fv[:, :, None] ** 2) <= self.disc_r2)
            cols = wts.sum(1)                                                  # (n, S) over v
            rows_ = wts.sum(2)                                                 # (n, S) over u
            s = cols.sum(1)
            good = s > 1e-6
            sd = np.maximum(s, 1e-9)
            step = np.stack([(cols * fu).sum(1) / sd, (rows_ * fv).sum(1) / sd], 1)
            off = off + np.where(good[:, None], step, 0.0).astype(np.float32)
            np.clip(off, -self.max_shift, self.max_shift, out=off)
        q = c + off.astype(np.float64)
        ic = np.round(off).astype(np.int64) + self.rc
        rows = np.arange(len(q))[:, None, None]
        core = D[rows, ic[:, 1, None, None] + np.array([-1, 0, 1])[None, :, None],
                 ic[:, 0, None, None] + np.array([-1, 0, 1])[None, None, :]]
        contrast[ok] = core.mean(axis=(1, 2))
        p[ok] = q
        return p, contrast, ok

    def patches(self, p: np.ndarray) -> np.ndarray:
        """(n, 2) -> (n, S, S) float32 grey patches around the rounded positions (0 outside)."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        out = np.zeros((len(p), 2 * self.pr + 1, 2 * self.pr + 1), np.float32)
        ok = self.inside(p, self.pr + 1)
        if ok.any():
            out[ok] = self._take(np.round(p[ok]).astype(np.int64), self.pu, self.pv)
        return out

    def find_blob(self, guess: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """(n, 2) guesses, (n,) search radii px -> (n, 2) the darkest dot-sized blob within
        ``limit`` of each guess (the disc-summed darkness peak), NaN when there is none."""
        g = np.asarray(guess, dtype=np.float64).reshape(-1, 2)
        out = np.full(g.shape, np.nan)
        lim = np.asarray(limit, dtype=np.float64).reshape(-1)
        S = int(np.ceil(lim.max())) + 1 if len(g) else 0
        R = S + int(np.ceil(self.r)) + 1
        ok = self.inside(g, max(R, self.R) + 2)
        if not ok.any():
            return out
        c = np.round(g[ok]).astype(np.int64)
        D = self.darkness(c, R)                                       # (m, 2R+1, 2R+1)
        # disc-summed darkness by a box sum of side 2 ceil(r) + 1 (integral image)
        b = int(np.ceil(self.r))
        ii = np.pad(D.cumsum(1).cumsum(2), ((0, 0), (1, 0), (1, 0)))
        k = 2 * b + 1
        box = ii[:, k:, k:] - ii[:, :-k, k:] - ii[:, k:, :-k] + ii[:, :-k, :-k]   # centred at b..
        n_side = box.shape[1]
        cv_, cu_ = np.mgrid[0:n_side, 0:n_side]
        du = cu_ + b - R - (g[ok, 0] - c[:, 0])[:, None, None]
        dv = cv_ + b - R - (g[ok, 1] - c[:, 1])[:, None, None]
        far = (du * du + dv * dv) > lim[ok, None, None] ** 2
        box = np.where(far, -1.0, box)
        flat = box.reshape(len(c), -1).argmax(1)
        best = box.reshape(len(c), -1)[np.arange(len(c)), flat]
        bu = flat % n_side + b - R
        bv = flat // n_side + b - R
        found = best > 0
        pos = np.stack([c[:, 0] + bu, c[:, 1] + bv], 1).astype(np.float64)
        res = np.full((len(c), 2), np.nan)
        res[found] = pos[found]
        out[ok] = res
        return out


    def best_match(self, guess: np.ndarray, limit: np.ndarray, ref: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) guesses, (n,) search radii px, (n, S, S) reference patches (:meth:`patches`)
        -> (n, 2) the integer position within ``limit`` of each guess where the patch looks
        most like its reference (normalised cross-correlation), and (n,) that NCC (NaN / -1
        where the window leaves the frame). Meant for a few dots a frame."""
        import cv2

        g = np.asarray(guess, dtype=np.float64).reshape(-1, 2)
        lim = np.asarray(limit, dtype=np.float64).reshape(-1)
        out = np.full(g.shape, np.nan)
        score = np.full(len(g), -1.0)
        pr = self.pr
        for i in range(len(g)):
            L = int(np.ceil(lim[i]))
            if not self.inside(g[i], L + pr + 1)[0]:
                continue
            c = np.round(g[i]).astype(np.int64)
            win = self.gray[c[1] - L - pr:c[1] + L + pr + 1, c[0] - L - pr:c[0] + L + pr + 1]
            m = cv2.matchTemplate(win.astype(np.float32), ref[i].astype(np.float32),
                                  cv2.TM_CCOEFF_NORMED)                 # (2L+1, 2L+1)
            dv, du = np.mgrid[-L:L + 1, -L:L + 1]
            far = (c[0] + du - g[i, 0]) ** 2 + (c[1] + dv - g[i, 1]) ** 2 > lim[i] ** 2
            m = np.where(far | ~np.isfinite(m), -1.0, m)
            j = int(np.argmax(m))
            score[i] = float(m.flat[j])
            out[i] = (c[0] + du.flat[j], c[1] + dv.flat[j])
        return out, score

_GEOMETRY: dict[float, dict] = {}


def _geometry(r: float) -> dict:
    """The offsets, masks and ring fit of dots of radius ``r`` px (made once per radius)."""
    if r in _GEOMETRY:
        return _GEOMETRY[r]
    g: dict = {"r": r, "R": int(np.ceil(2.6 * r)) + 1}              # the ring's reach
    rc = int(np.ceil(1.2 * r)) + 3                                  # the core window
    g["rc"] = rc
    dv, du = np.mgrid[-rc:rc + 1, -rc:rc + 1]
    g["du"], g["dv"] = du.astype(np.float32), dv.astype(np.float32)
    g["_o"] = np.arange(-rc, rc + 1, dtype=np.float32)
    g["disc_r2"] = (1.2 * r) ** 2
    g["max_shift"] = 2.5
    R = g["R"]
    rv, ru = np.mgrid[-R:R + 1, -R:R + 1]
    dist = np.hypot(ru, rv)
    ring = (dist >= 1.8 * r) & (dist <= 2.6 * r)
    g["ring_u"], g["ring_v"] = ru[ring], rv[ring]
    A = np.stack([np.ones(ring.sum()), ru[ring], rv[ring]], 1).astype(np.float32)
    g["_A"] = A
    g["_pinv"] = np.linalg.pinv(A).astype(np.float32)
    g["_AA"] = (A[:, :, None] * A[:, None, :]).reshape(-1, 9)
    g["_eps"] = np.float32(1e-3) * np.eye(3, dtype=np.float32)
    pr = int(np.ceil(2 * r))
    g["pr"] = pr
    pv, pu = np.mgrid[-pr:pr + 1, -pr:pr + 1]
    g["pu"], g["pv"] = pu, pv
    _GEOMETRY[r] = g
    return g


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, S, S) x (n, S, S) -> (n,) normalised cross-correlation."""
    a = a.reshape(len(a), -1)
    b = b.reshape(len(b), -1)
    a = a - a.mean(1, keepdims=True)
    b = b - b.mean(1, keepdims=True)
    den = np.sqrt((a * a).sum(1) * (b * b).sum(1))
    return np.where(den > 1e-6, (a * b).sum(1) / np.maximum(den, 1e-6), 0.0)
