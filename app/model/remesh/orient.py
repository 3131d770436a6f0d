"""Which way a head or face mesh faces: up and front found by fitting the head template's shape
in each of the 24 axis-aligned orientations (issue 26).

For every candidate frame (up along one of the file's six axis directions, the face towards one
of the four perpendicular ones) the mesh's surface samples, in millimetres, are aligned to the
template's skin by a trimmed similarity ICP (rotation free to turn a few degrees, scale within
0.7..1.4) from two starts: nose tip to nose tip (the frontmost point in that frame; a face-only
mask or a bust) and box centre to box centre (a full head). The score of a candidate is the share
of the mesh's surface that ends near the template (a Gaussian weight of the distance, 6 mm wide):
a head upside down, lying on its back or facing backwards leaves its nose, chin and eye sockets
where the template has none, and scores clearly lower.

The confidence compares the winner with the best candidate of a *different* frame (several
starts may converge to the same pose): ``(best - runner_up) / best`` over :data:`SURE_MARGIN`,
clipped to [0, 1]. How it was set, and what it means on the development and held-out sets, is in
docs (README, "Remesh on real scans"): a margin of :data:`SURE_MARGIN` was never reached by a
wrong answer on the development set.

Units: millimetres; rotations are (3, 3) matrices taking file axes to the head frame (rows: x to
the person's left, y up, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: The relative score margin over the runner-up frame that counts as sure (confidence 1).
SURE_MARGIN = 0.25
#: Width (mm) of the Gaussian weight that turns a mesh point's distance into its score.
MATCH_MM = 6.0
#: The most an alignment may turn away from its candidate frame (rad): 30 degrees, so that
#: every frame is scored as itself (a symmetric blob then scores alike in several frames).
MAX_TURN_RAD = np.radians(30.0)
_TRIM = 0.75                 # share of the closest correspondences an ICP step uses


def axis_vec(name: str) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(name[1])] = 1.0 if name[0] == "+" else -1.0
    return v


def frame_matrix(up: str, forward: str) -> np.ndarray:
    """(3, 3) rotation taking file coordinates to the head frame (rows: left, up, forward)."""
    u, f = axis_vec(up), axis_vec(forward)
    if abs(u @ f) > 0.5:
        raise ValueError(f"the up axis {up} and the forward axis {forward} must differ")
    return np.vstack([np.cross(u, f), u, f])


def candidate_frames() -> list[tuple[str, str]]:
    """The 24 (up, forward) pairs of file axes."""
    return [(u, f) for u in AXES for f in AXES if u[1] != f[1]]


def surface_samples(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0
                    ) -> np.ndarray:
    """(n, 3) points spread over a mesh's surface by area (``faces`` (m, 3|4), a triangle in a
    quad array repeating its last index)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if f.shape[1] == 4:
        quad = f[:, 3] != f[:, 2]
        f = np.concatenate([f[:, :3], f[quad][:, [0, 2, 3]]])
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if not np.isfinite(area).all() or area.sum() <= 0:
        return v[np.random.default_rng(seed).choice(len(v), min(n, len(v)), replace=False)]
    rng = np.random.default_rng(seed)
    k = rng.choice(len(f), n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return (1 - s)[:, None] * a[k] + (s * (1 - r2))[:, None] * b[k] + (s * r2)[:, None] * c[k]


@dataclass
class Orientation:
    """The answer: ``up`` / ``forward`` file axes, ``confidence`` in [0, 1], ``scale`` the
    ICP's size of the mesh relative to the template (1 = template-sized), ``tilt_deg`` how far
    the best alignment turned away from the axis-aligned frame, ``scores`` per (up, forward)."""

    up: str
    forward: str
    confidence: float
    score: float
    runner_up: float
    scale: float = 1.0
    tilt_deg: float = 0.0
    scores: dict[tuple[str, str], float] = field(default_factory=dict)


class TemplateShape:
    """The template skin as dense surface samples with a KD-tree (built once per template)."""

    def __init__(self, template, n: int = 12000):
        from scipy.spatial import cKDTree

        skin = np.asarray(template.vertices, dtype=np.float64)
        tris = template.triangles()
        drop = np.zeros(len(skin), dtype=bool)
        for reg in ("inner_mouth", "cavities"):
            if reg in template.regions:
                drop[template.regions[reg]] = True
        tris = tris[~drop[tris].all(axis=1)]
        pts = [surface_samples(skin, tris, n)]
        for name, part in template.parts.items():
            if name.startswith("eyeball"):
                pts.append(surface_samples(part.vertices, part.faces, n // 40, seed=1))
        self.points = np.vstack(pts)
        self.tree = cKDTree(self.points)
        self.nose = skin[template.feature_points["9.3"]].copy()
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        self.centre = 0.5 * (lo + hi)
        self.size = hi - lo


_SHAPES: dict = {}


def template_shape(template) -> TemplateShape:
    key = id(template)
    hit = _SHAPES.get(key)
    if hit is None or hit[0] is not template:
        if len(_SHAPES) > 4:
            _SHAPES.clear()
        hit = (template, TemplateShape(template))
        _SHAPES[key] = hit
    return hit[1]


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    u, sv, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    dm = np.diag([1.0, 1.0, d])
    r = u @ dm @ vt
    var = float((a ** 2).sum())
    s = float(np.trace(np.diag(sv) @ dm) / var) if var > 0 else 1.0
    return r, s, md - s * r @ ms


def _angle(r: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))


def _icp(p: np.ndarray, shape: TemplateShape, pose: tuple, iters: int) -> tuple:
    """Trimmed similarity ICP of points ``p`` (head frame guess) onto the template from
    ``pose`` (R, s, t). Returns (R, s, t, score) with ``s R p + t`` near the template."""
    r, s, t = pose
    for _ in range(iters):
        d, k = shape.tree.query(s * p @ r.T + t)
        keep = d <= np.quantile(d, _TRIM)
        src, dst = p[keep], shape.points[k[keep]]
        r, s, t = _similarity(src, dst)
        ang = _angle(r)
        if ang > MAX_TURN_RAD or not 0.7 <= s <= 1.4:
            # stay in this candidate's frame (a turn of at most MAX_TURN_RAD) and size
            if ang > MAX_TURN_RAD:
                from scipy.spatial.transform import Rotation

                r = Rotation.from_rotvec(Rotation.from_matrix(r).as_rotvec()
                                         * (MAX_TURN_RAD / ang)).as_matrix()
            s = float(np.clip(s, 0.7, 1.4))
            t = dst.mean(axis=0) - s * r @ src.mean(axis=0)
    d, _k = shape.tree.query(s * p @ r.T + t)
    score = float(np.mean(np.exp(-(d / MATCH_MM) ** 2)))
    return r, s, t, score


def orient_head(points_mm: np.ndarray, template, *, coarse_iters: int = 8,
                fine_iters: int = 20, keep: int = 3) -> Orientation:
    """Up and front of a head or face whose surface samples ``points_mm`` (n, 3) are in
    millimetres in the file's axes (see the module docstring)."""
    shape = template_shape(template)
    pts = np.asarray(points_mm, dtype=np.float64)
    # about the centroid: a turned copy of a symmetric shape then starts where the shape did
    pts = pts - pts.mean(axis=0)
    rng = np.random.default_rng(0)
    coarse = pts[rng.choice(len(pts), min(len(pts), 600), replace=False)]
    runs = []
    for up, fwd in candidate_frames():
        m = frame_matrix(up, fwd)
        p = coarse @ m.T
        lo, hi = p.min(axis=0), p.max(axis=0)
        mid = 0.5 * (lo + hi)
        # start 1: the frontmost point near the left-right middle is the nose tip
        band = np.abs(p[:, 0] - mid[0]) < 0.15 * (hi[0] - lo[0])
        tip = p[band][np.argmax(p[band, 2])] if band.any() else p[np.argmax(p[:, 2])]
        for t0 in (shape.nose - tip, shape.centre - mid):
            r, s, t, sc = _icp(p, shape, (np.eye(3), 1.0, t0), coarse_iters)
            runs.append((sc, up, fwd, (r, s, t)))
    runs.sort(key=lambda x: -x[0])
    # refine the best frames, then the fine winner's partners that a symmetric shape confuses
    # it with (facing backwards, upside down), also started where the winner ended (size and
    # place, unturned): a shape that looks the same that way round then scores the same
    top = []
    for _sc, up, fwd, _pose in runs:
        if (up, fwd) not in top:
            top.append((up, fwd))
    fine = pts[rng.choice(len(pts), min(len(pts), 2000), replace=False)]
    best: dict[tuple[str, str], tuple] = {}

    def refine(frames, extra=None):
        starts = [(u, f, pose) for _sc, u, f, pose in runs if (u, f) in frames]
        if extra is not None:
            starts += [(u, f, extra) for u, f in frames]
        for up, fwd, pose in starts:
            r, s, t, sc = _icp(fine @ frame_matrix(up, fwd).T, shape, pose, fine_iters)
            if (up, fwd) not in best or sc > best[(up, fwd)][0]:
                best[(up, fwd)] = (sc, s, float(np.degrees(_angle(r))), t)

    refine(top[:keep])
    up0, fwd0 = max(best, key=lambda k: best[k][0])
    flip = {"+": "-", "-": "+"}
    partners = [(up0, flip[fwd0[0]] + fwd0[1]), (flip[up0[0]] + up0[1], fwd0),
                (flip[up0[0]] + up0[1], flip[fwd0[0]] + fwd0[1])]
    lead = best[(up0, fwd0)]
    refine(partners, (np.eye(3), lead[1], lead[3]))
    scores = {k: v[0] for k, v in best.items()}
    for _sc, up, fwd, _t0 in runs:                   # coarse scores of the frames not refined
        scores.setdefault((up, fwd), 0.0)
    order = sorted(best, key=lambda k: -best[k][0])
    win = order[0]
    s1 = best[win][0]
    s2 = best[order[1]][0] if len(order) > 1 else max(
        (sc for sc, u, f, _ in runs if (u, f) != win), default=0.0)
    margin = (s1 - s2) / s1 if s1 > 0 else 0.0
    conf = float(np.clip(margin / SURE_MARGIN, 0.0, 1.0))
    return Orientation(win[0], win[1], conf, s1, s2, best[win][1], best[win][2], scores)
