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
        self._offs = _offsets(float(radius_px), self.w)
        self._blobs: dict[bytes, np.ndarray] = {}

    def _square(self, R: int) -> np.ndarray:
        """(2R+1, 2R+1) flat index offsets of the square of half-side R (cached)."""
        key = ("sq", R)
        o = self._offs.get(key)
        if o is None:
            v, u = np.mgrid[-R:R + 1, -R:R + 1]
            o = self._offs[key] = (v * self.w + u).astype(np.int64)
        return o

    # ------------------------------------------------------------------ helpers
    def inside(self, p: np.ndarray, margin: int) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        u, v = p[:, 0], p[:, 1]             # NaN and inf fail one of the comparisons
        return (u >= margin) & (v >= margin) & (u < self.w - 1 - margin) & (v < self.h - 1 - margin)

    def _take(self, c: np.ndarray, ou: np.ndarray, ov: np.ndarray) -> np.ndarray:
        """Grey levels at integer centres ``c`` (n, 2) plus offsets (any shape, the same for
        ``ou`` and ``ov``) -> (n, *offsets.shape) float32. The centres must be inside the
        frame by the offsets' reach (callers check with :meth:`inside`)."""
        return self._at(c, ov * self.w + ou)

    def _at(self, c: np.ndarray, offs: np.ndarray, clip: bool = False) -> np.ndarray:
        """Grey levels at integer centres ``c`` (n, 2) plus flat index offsets ``offs``."""
        base = (c[:, 1] * self.w + c[:, 0]).reshape((-1,) + (1,) * offs.ndim)
        return self._flat.take(base + offs, mode="clip" if clip else "raise"
                               ).astype(np.float32)

    def background(self, c: np.ndarray) -> np.ndarray:
        """(n, 2) int centres -> (n, 3) plane ``a + b du + c dv`` of the skin's shading around
        them, fitted to the ring of 1.8-2.6 radii (least squares, refitted on the brighter
        half of the ring so that a lip line or a neighbouring dot crossing it does not pull)."""
        ring = self._at(c, self._offs["ring"])                                # (n, Nr)
        A = self._A
        coef = ring @ self._pinv.T
        if self.robust and len(ring):
            keep = (ring + 0.5 >= coef @ A.T).astype(np.float32)             # brighter half
            coef = _solve_sym3((keep @ self._AA6) + self._eps6, (keep * ring) @ A)
        return coef

    def darkness(self, c: np.ndarray, R: int, clip: bool = False) -> np.ndarray:
        """(n, 2R+1, 2R+1) darkness ``max(0, background - grey)`` around integer centres
        (``clip``: indices past the frame's ends clipped, for windows wider than a centre's
        own margin; their values are then not the pixels around it and must not be used)."""
        S = 2 * R + 1
        G = self._at(c, self._square(R).reshape(-1), clip)                    # (n, S*S)
        plane = self.background(c) @ self._plane(R)                           # (n, S*S)
        np.subtract(plane, G, out=plane)
        return np.maximum(plane, 0.0, out=plane).reshape(-1, S, S)

    def _plane(self, R: int) -> np.ndarray:
        """(3, (2R+1)^2) float32 rows 1, du, dv of the square of half-side R (cached)."""
        key = ("plane", R)
        P = self._offs.get(key)
        if P is None:
            v, u = np.mgrid[-R:R + 1, -R:R + 1]
            P = self._offs[key] = np.stack([np.ones(u.size), u.ravel(), v.ravel()]
                                           ).astype(np.float32)
        return P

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
        r2 = np.float32(self.disc_r2)
        ms = self.max_shift
        P = self._plane(self.rc).T                                             # (S*S, 3)
        n_ok = len(q)
        for _ in range(iters):
            fu = o[None, :] - off[:, 0, None]                                  # (n, S)
            fv = o[None, :] - off[:, 1, None]
            wts = D * ((fu * fu)[:, None, :] + (fv * fv)[:, :, None] <= r2)
            # weight, and its first moments in u and v over the window: one product
            m = wts.reshape(n_ok, -1) @ P                                      # (n, 3)
            s = m[:, 0]
            good = s > 1e-6
            sd = np.where(good, 1.0 / np.maximum(s, 1e-9), 0.0).astype(np.float32)
            off += np.where(good[:, None], m[:, 1:] * sd[:, None] - off, 0.0)
            np.clip(off, -ms, ms, out=off)
        q = c + off.astype(np.float64)
        S = D.shape[1]
        ic = np.round(off).astype(np.int64) + self.rc
        core = np.take_along_axis(D.reshape(len(q), -1),
                                  (ic[:, 1] * S + ic[:, 0])[:, None] + self._core_offs(S), 1)
        contrast[ok] = core.mean(1)
        p[ok] = q
        return p, contrast, ok

    def _core_offs(self, S: int) -> np.ndarray:
        key = ("core", S)
        o = self._offs.get(key)
        if o is None:
            v, u = np.mgrid[-1:2, -1:2]
            o = self._offs[key] = (v * S + u).reshape(1, -1)
        return o

    def patches(self, p: np.ndarray) -> np.ndarray:
        """(n, 2) -> (n, S, S) float32 grey patches around the rounded positions (0 outside)."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        out = np.zeros((len(p), 2 * self.pr + 1, 2 * self.pr + 1), np.float32)
        ok = self.inside(p, self.pr + 1)
        if ok.any():
            out[ok] = self._at(np.round(p[ok]).astype(np.int64), self._square(self.pr))
        return out

    def find_blob(self, guess: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """(n, 2) guesses, (n,) search radii px -> (n, 2) the darkest dot-sized blob within
        ``limit`` of each guess (the disc-summed darkness peak), NaN when there is none.

        Each answer depends on its own guess and radius only (not on the others asked with
        it), and is kept for the frame: a later question with the same guess and radius is
        answered without work, so that one call can serve the searches of several steps."""
        g = np.asarray(guess, dtype=np.float64).reshape(-1, 2)
        lim = np.asarray(limit, dtype=np.float64).reshape(-1)
        out = np.full(g.shape, np.nan)
        if not len(g):
            return out
        keys = [k.tobytes() for k in np.concatenate([g, lim[:, None]], 1)]
        memo = self._blobs
        miss = [i for i, k in enumerate(keys) if k not in memo]
        if miss:
            mi = np.asarray(miss)
            res = self._find_blob(g[mi], lim[mi])
            for i, v in zip(miss, res):
                memo[keys[i]] = v
        for i, k in enumerate(keys):
            out[i] = memo[k]
        return out

    def _find_blob(self, g: np.ndarray, lim: np.ndarray) -> np.ndarray:
        out = np.full(g.shape, np.nan)
        rb = int(np.ceil(self.r)) + 1
        R_own = np.ceil(np.where(np.isfinite(lim), lim, 0.0)).astype(np.int64) + 1 + rb
        ok = self.inside(g, 0) & np.isfinite(lim)
        if ok.any():
            ok[ok] = _inside_by(g[ok], np.maximum(R_own[ok], self.R) + 2, self.w, self.h)
        if not ok.any():
            return out
        R = int(R_own[ok].max())
        c = np.round(g[ok]).astype(np.int64)
        D = self.darkness(c, R, clip=True)                             # (m, 2R+1, 2R+1)
        # disc-summed darkness by a box sum of side 2 ceil(r) + 1 (integral image)
        b = int(np.ceil(self.r))
        m, N = D.shape[0], D.shape[1]
        ii = np.zeros((m, N + 1, N + 1), np.float32)
        np.cumsum(D, axis=1, out=ii[:, 1:, 1:])
        np.cumsum(ii[:, 1:, 1:], axis=2, out=ii[:, 1:, 1:])
        k = 2 * b + 1
        box = ii[:, k:, k:] - ii[:, :-k, k:] - ii[:, k:, :-k] + ii[:, :-k, :-k]   # centred at b..
        n_side = box.shape[1]
        grid = np.arange(n_side) + (b - R)
        du = grid[None, :] - (g[ok, 0] - c[:, 0])[:, None]                       # (m, n_side)
        dv = grid[None, :] - (g[ok, 1] - c[:, 1])[:, None]
        far = (du[:, None, :] ** 2 + dv[:, :, None] ** 2) > (lim[ok] ** 2)[:, None, None]
        box[far] = -1.0
        flat = box.reshape(m, -1).argmax(1)
        best = box.reshape(m, -1)[np.arange(m), flat]
        pos = np.stack([c[:, 0] + grid[flat % n_side], c[:, 1] + grid[flat // n_side]], 1)
        res = np.where((best > 0)[:, None], pos.astype(np.float64), np.nan)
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
        if not len(g):
            return out, score
        pr = self.pr
        L = np.ceil(np.where(np.isfinite(lim), lim, 0.0)).astype(np.int64)
        ok = self.inside(g, 0) & np.isfinite(lim)
        ok[ok] = _inside_by(g[ok], L[ok] + pr + 1, self.w, self.h)
        c = np.round(np.where(ok[:, None], g, 0.0)).astype(np.int64)
        ref32 = np.asarray(ref, dtype=np.float32)
        for i in np.flatnonzero(ok):
            Li = int(L[i])
            u, v = int(c[i, 0]), int(c[i, 1])
            win = self.gray[v - Li - pr:v + Li + pr + 1, u - Li - pr:u + Li + pr + 1]
            m = cv2.matchTemplate(win.astype(np.float32), ref32[i],
                                  cv2.TM_CCOEFF_NORMED)                 # (2L+1, 2L+1)
            o = np.arange(-Li, Li + 1)
            far = ((u + o[None, :] - g[i, 0]) ** 2 + (v + o[:, None] - g[i, 1]) ** 2
                   > lim[i] ** 2)
            m[far | ~np.isfinite(m)] = -1.0
            j = int(np.argmax(m))
            score[i] = float(m.flat[j])
            out[i] = (u + o[j % (2 * Li + 1)], v + o[j // (2 * Li + 1)])
        return out, score


def _inside_by(p: np.ndarray, margin: np.ndarray, w: int, h: int) -> np.ndarray:
    """(n, 2) finite points, (n,) margins -> inside the frame by each one's margin."""
    return ((p[:, 0] >= margin) & (p[:, 1] >= margin) & (p[:, 0] < w - 1 - margin)
            & (p[:, 1] < h - 1 - margin))


_GEOMETRY: dict[float, dict] = {}


def _geometry(r: float) -> dict:
    """The offsets, masks and ring fit of dots of radius ``r`` px (made once per radius)."""
    if r in _GEOMETRY:
        return _GEOMETRY[r]
    g: dict = {"r": r, "R": int(np.ceil(2.6 * r)) + 1}              # the ring's reach
    # the core window: the disc of 1.2 radii around a centre up to max_shift from the start
    rc = int(np.ceil(1.2 * r + 2.5))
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
    # the upper triangle of A^T A per ring pixel: xx, xy, xz, yy, yz, zz
    iu = np.triu_indices(3)
    g["_AA6"] = (A[:, :, None] * A[:, None, :])[:, iu[0], iu[1]]
    g["_eps6"] = np.float32(1e-3) * np.array([1, 0, 0, 1, 0, 1], np.float32)
    pr = int(np.ceil(2 * r))
    g["pr"] = pr
    pv, pu = np.mgrid[-pr:pr + 1, -pr:pr + 1]
    g["pu"], g["pv"] = pu, pv
    _GEOMETRY[r] = g
    return g


_OFFSETS: dict[tuple[float, int], dict] = {}


def _offsets(r: float, w: int) -> dict:
    """Flat index offsets of the ring (and, filled on use, the squares) in frames of width w."""
    key = (r, w)
    if key not in _OFFSETS:
        g = _geometry(r)
        _OFFSETS[key] = {"ring": (g["ring_v"] * w + g["ring_u"]).astype(np.int64)}
    return _OFFSETS[key]


def _solve_sym3(m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched solve of symmetric 3 x 3 systems: ``m`` (n, 6) upper triangles (xx, xy, xz, yy,
    yz, zz), ``b`` (n, 3) -> (n, 3), by the adjugate (a few array operations instead of a
    LAPACK call per system)."""
    a, b_, c, d, e, f = m.T
    A0 = d * f - e * e
    A1 = c * e - b_ * f
    A2 = b_ * e - c * d
    A4 = a * f - c * c
    A5 = b_ * c - a * e
    A8 = a * d - b_ * b_
    det = a * A0 + b_ * A1 + c * A2
    x, y, z = b.T
    inv = 1.0 / det
    return np.stack([(A0 * x + A1 * y + A2 * z) * inv, (A1 * x + A4 * y + A5 * z) * inv,
                     (A2 * x + A5 * y + A8 * z) * inv], 1)


def unit_patches(b: np.ndarray) -> np.ndarray:
    """(n, S, S) patches -> (n, S*S) float32, mean removed and scaled to unit length (0 for a
    flat patch): the reference side of :func:`ncc_unit`, made once."""
    b = b.reshape(len(b), -1).astype(np.float32)
    b = b - b.mean(1, keepdims=True)
    nb = np.sqrt((b * b).sum(1, keepdims=True))
    return np.where(nb > 1e-3, b / np.maximum(nb, 1e-3), 0.0).astype(np.float32)


def ncc_unit(a: np.ndarray, bu: np.ndarray) -> np.ndarray:
    """(n, S, S) patches x (n, S*S) :func:`unit_patches` -> (n,) normalised cross-correlation
    (what :func:`ncc` gives, 0 for a flat patch)."""
    a = a.reshape(len(a), -1)
    a = a - a.mean(1, keepdims=True)
    na = np.sqrt(np.einsum("ij,ij->i", a, a))
    return np.where(na > 1e-3, np.einsum("ij,ij->i", a, bu) / np.maximum(na, 1e-3), 0.0)


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, S, S) x (n, S, S) -> (n,) normalised cross-correlation."""
    a = a.reshape(len(a), -1)
    b = b.reshape(len(b), -1)
    a = a - a.mean(1, keepdims=True)
    b = b - b.mean(1, keepdims=True)
    den = np.sqrt((a * a).sum(1) * (b * b).sum(1))
    return np.where(den > 1e-6, (a * b).sum(1) / np.maximum(den, 1e-6), 0.0)
