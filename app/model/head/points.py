"""Feature points (MPEG-4 FPs) and named vertex regions of the generic head."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from app.model.head.grid import _Grid
from app.model.head.shape import P, _brow_y, radius
from app.model.head.template import MPEG4_FP_PAIRS


# ----------------------------------------------------------------------------- feature points
def _nearest(verts, cand, target):
    cand = np.asarray(cand)
    d = np.linalg.norm(verts[cand] - np.asarray(target)[None, :], axis=1)
    return int(cand[np.argmin(d)])


def _feature_points(g: _Grid, info: dict, verts: np.ndarray, faces: np.ndarray,
                    regions: dict) -> dict[str, int]:
    """MPEG-4 FP name -> skin vertex index, by grid position (lips, lids) or as the vertex
    nearest to an anatomical target point."""
    fp: dict[str, int] = {}
    mid = g.nc // 2
    used = np.zeros(len(verts), bool)
    used[np.unique(faces)] = True
    front = np.where((verts[:, 2] > 0) & (np.arange(len(verts)) < g.nr * g.nc) & used)[0]

    def col_at(row: str, x_target: float) -> int:
        j = g.row(row)
        xs = g.pos[j, :, 0]
        cs = np.where(g.pos[j, :, 2] > 0)[0]
        return int(g.idx(j, cs[np.argmin(np.abs(xs[cs] - x_target))]))

    c_r, c_l = info["mouth"]
    # group 2: chin, jaw, inner lips
    # gnathion: the most anterior-inferior point of the chin on the midline
    chin_rows = np.array([g.idx(j, mid) for j in range(g.row("jaw_line") - 2, g.row("chin") + 1)])
    fp["2.1"] = int(chin_rows[np.argmax(verts[chin_rows, 2] - verts[chin_rows, 1])])
    fp["2.10"] = int(g.idx(g.row("chin"), mid))
    fp["2.2"] = int(g.idx(g.row("upper_seam"), mid))
    fp["2.3"] = int(g.idx(g.row("lower_seam"), mid))
    fp["2.4"] = int(g.idx(g.row("upper_seam"), c_l))
    fp["2.5"] = int(g.idx(g.row("upper_seam"), c_r))
    xh = 0.5 * g.pos[g.row("upper_seam"), c_l, 0]
    fp["2.6"] = col_at("upper_seam", xh)
    fp["2.7"] = col_at("upper_seam", -xh)
    fp["2.8"] = col_at("lower_seam", xh)
    fp["2.9"] = col_at("lower_seam", -xh)
    for name, sx in (("2.11", 1), ("2.12", -1)):
        fp[name] = _nearest(verts, front, (sx * 29.0, -74.0, 88.0))
    for name, sx in (("2.13", 1), ("2.14", -1)):
        fp[name] = _nearest(verts, front, (sx * P.x_gonion, P.y_gonion, 18.0))
    # group 3: eyes
    for side, sx, (inner, outer, pupil, up_in, lo_in, up_out, lo_out) in (
            ("l", 1, ("3.11", "3.7", "3.5", "3.1", "3.3", "3.13", "3.9")),
            ("r", -1, ("3.12", "3.8", "3.6", "3.2", "3.4", "3.14", "3.10"))):
        lo, hi, c_in, c_out = info["eyes"][side]
        j_pu = g.row("pupil")
        fp[inner] = int(g.idx(j_pu, c_in))
        fp[outer] = int(g.idx(j_pu, c_out))
        cands = [int(g.idx(j_pu, c)) for c in range(lo + 1, hi)]
        fp[pupil] = _nearest(verts, cands, (sx * P.x_pupil, P.y_pupil, 99.0))
        x_mid = 0.5 * (g.pos[j_pu, c_in, 0] + g.pos[j_pu, c_out, 0])
        cmid = min(range(lo + 1, hi), key=lambda c, xm=x_mid: abs(g.pos[j_pu, c, 0] - xm))
        fp[up_in] = int(g.idx(g.row("lid_upper"), cmid))
        fp[lo_in] = int(g.idx(g.row("lid_lower"), cmid))
        fp[up_out] = int(g.idx(g.row("lid_fold"), cmid))
        fp[lo_out] = int(g.idx(g.row("lid_lower") - 1, cmid))
    # group 4: eyebrows (on the brow line of the texture)
    for names, sx in ((("4.1", "4.3", "4.5"), 1), (("4.2", "4.4", "4.6"), -1)):
        for name, axv in zip(names, (13.0, 35.0, 54.0), strict=True):
            fp[name] = _nearest_xy(verts, front, sx * axv, float(_brow_y(axv)))
    # group 5: cheeks
    fp["5.1"] = _nearest_xy(verts, front, 40.0, -12.0)
    fp["5.2"] = _nearest_xy(verts, front, -40.0, -12.0)
    fp["5.3"] = _nearest_xy(verts, front, 50.0, 10.0)
    fp["5.4"] = _nearest_xy(verts, front, -50.0, 10.0)
    # group 8: outer lips
    xc = g.pos[g.row("upper_seam"), c_l, 0]
    fp["8.1"] = int(g.idx(g.row("upper_border"), mid))
    fp["8.2"] = int(g.idx(g.row("lower_border"), mid))
    fp["8.3"] = int(g.idx(g.row("upper_seam"), c_l + 1))
    fp["8.4"] = int(g.idx(g.row("upper_seam"), c_r - 1))
    fp["8.5"] = col_at("upper_border", 0.62 * xc)
    fp["8.6"] = col_at("upper_border", -0.62 * xc)
    fp["8.7"] = col_at("lower_border", 0.55 * xc)
    fp["8.8"] = col_at("lower_border", -0.55 * xc)
    fp["8.9"] = col_at("upper_border", -6.5)
    fp["8.10"] = col_at("upper_border", 6.5)
    # group 9: nose
    mids = np.array([g.idx(j, mid) for j in range(g.nr)])
    nose_rows = mids[(g.pos[:, mid, 1] > P.y_subnasale) & (g.pos[:, mid, 1] < P.y_nasion)]
    fp["9.3"] = int(nose_rows[np.argmax(verts[nose_rows, 2])])
    fp["9.15"] = int(g.idx(g.row("subnasale"), mid))
    fp["9.1"] = _nearest_xy(verts, front, P.x_alare, -9.0)
    fp["9.2"] = _nearest_xy(verts, front, -P.x_alare, -9.0)
    tip_z = verts[fp["9.3"], 2]
    fp["9.4"] = _nearest(verts, front, (-12.0, -16.0, tip_z - 20.0))  # subalare
    fp["9.5"] = _nearest(verts, front, (12.0, -16.0, tip_z - 20.0))
    fp["9.6"] = _nearest_xy(verts, front, -7.0, 27.0)
    fp["9.7"] = _nearest_xy(verts, front, 7.0, 27.0)
    fp["9.12"] = _nearest_xy(verts, front, 0.0, 12.0)
    fp["9.13"] = _nearest_xy(verts, front, 8.5, 8.0)
    fp["9.14"] = _nearest_xy(verts, front, -8.5, 8.0)
    # group 10: ears (extremes of the ear region)
    ears = regions["ears"]
    yc_e, zc_e = P.ear_centre
    for sx, (top, back, lobe, low_c, up_c) in ((1, ("10.1", "10.3", "10.5", "10.7", "10.9")),
                                              (-1, ("10.2", "10.4", "10.6", "10.8", "10.10"))):
        e = ears[np.sign(verts[ears, 0]) == sx]
        fp[top] = int(e[np.argmax(verts[e, 1])])
        fp[lobe] = int(e[np.argmin(verts[e, 1])])
        fp[back] = int(e[np.argmin(verts[e, 2] - 0.3 * verts[e, 1])])
        fp[low_c] = _nearest(verts, e, (sx * 70.0, yc_e - 22.0, zc_e + 8.0))
        fp[up_c] = _nearest(verts, e, (sx * 70.0, yc_e + 22.0, zc_e + 10.0))
    # group 11: head
    fp["11.4"] = g.nr * g.nc  # the pole
    fp["11.1"] = _nearest_xy(verts, front, 0.0, 92.0)
    fp["11.2"] = _nearest_xy(verts, front, -40.0, 86.0)
    fp["11.3"] = _nearest_xy(verts, front, 40.0, 86.0)
    j_back = int(np.argmin(np.abs(g.y_nominal - 40.0)))
    fp["11.6"] = int(g.idx(j_back, g.nc - 1))
    # exact mirror images: each right FP is the mirror vertex of its left partner
    mirror = cKDTree(verts).query(verts * np.array([-1.0, 1.0, 1.0]))[1]
    for left, right in MPEG4_FP_PAIRS:
        if left in fp:
            fp[right] = int(mirror[fp[left]])
    return fp


def _nearest_xy(verts, cand, x, y):
    """Front-most candidate vertex near (x, y) in the frontal projection."""
    d = np.hypot(verts[cand, 0] - x, verts[cand, 1] - y) - 1e-3 * verts[cand, 2]
    return int(cand[np.argmin(d)])


# ----------------------------------------------------------------------------- regions
def _regions(g: _Grid, info: dict, verts: np.ndarray, faces: np.ndarray, bag: np.ndarray,
             bag_rings, weights: np.ndarray) -> dict[str, np.ndarray]:
    nr, nc = g.nr, g.nc
    n_grid = nr * nc
    c_r, c_l = info["mouth"]
    cols = np.arange(c_r, c_l + 1)
    rows = {k: g.row(k) for k in ("lower_border", "lower_front", "lower_seam", "upper_seam",
                                  "upper_front", "upper_border")}
    upper = np.concatenate([g.idx(rows[k], cols) for k in ("upper_seam", "upper_front",
                                                          "upper_border")])
    lower = np.concatenate([g.idx(rows[k], cols) for k in ("lower_seam", "lower_front",
                                                          "lower_border")])
    upper = np.concatenate([upper, bag_rings[1][:len(cols)]])
    lower = np.concatenate([lower, bag_rings[1][len(cols):]])
    reg: dict[str, np.ndarray] = {}
    reg["upper_lip"] = np.sort(upper)
    reg["lower_lip"] = np.sort(lower)
    reg["lips"] = np.sort(np.concatenate([upper, lower]))
    reg["inner_lip_upper"] = g.idx(rows["upper_seam"], cols)          # ordered right -> left
    reg["inner_lip_lower"] = g.idx(rows["lower_seam"], cols)
    reg["outer_lip_upper"] = g.idx(rows["upper_border"], cols)
    reg["outer_lip_lower"] = g.idx(rows["lower_border"], cols)
    reg["inner_mouth"] = np.asarray(bag)
    # nostrils: the pits under the nose
    # nostrils: the two cavities under the nose (the lifted vertices) and their rims
    j_sub, j_ala = g.row("subnasale"), g.row("ala")
    z_tip = float(g.pos[:, g.nc // 2, 2].max())
    rows = np.arange(j_sub, j_ala + 1)
    cand = g.idx(rows[:, None], np.arange(g.nc)[None, :]).ravel()
    p = verts[cand]
    u = (np.abs(p[:, 0]) - P.x_nostril) / 4.6
    v = (p[:, 2] - (z_tip - 10.5)) / 6.5
    reg["nostrils"] = np.sort(cand[(u * u + v * v < 1.0) & (p[:, 2] > 60.0)])
    # eyes
    j_lo, j_pu, j_up = g.row("lid_lower"), g.row("pupil"), g.row("lid_upper")
    surf, corners, up_l, lo_l = [], [], [], []
    for side in ("r", "l"):
        lo, hi, c_in, c_out = info["eyes"][side]
        surf.append(g.idx(j_pu, np.arange(lo + 1, hi)))
        up_l.append(g.idx(j_up, np.arange(lo, hi + 1)))
        lo_l.append(g.idx(j_lo, np.arange(lo, hi + 1)))
        for cc in (c_in, c_out):
            corners.append(g.idx(np.array([j_lo, j_pu, j_up]), cc))
            step = 1 if cc == lo else -1
            corners.append(g.idx(np.array([j_lo, j_pu, j_up]), cc - step))
    reg["eye_surface"] = np.sort(np.concatenate(surf))
    reg["eye_corners"] = np.unique(np.concatenate(corners))
    reg["eyelid_upper"] = np.sort(np.concatenate(up_l))
    reg["eyelid_lower"] = np.sort(np.concatenate(lo_l))
    reg["cavities"] = np.unique(np.concatenate([reg["nostrils"], reg["inner_mouth"],
                                                reg["eye_corners"], reg["eye_surface"]]))
    reg["jaw"] = np.where(weights > 0.5)[0]
    x, y, z = verts[:n_grid, 0], verts[:n_grid, 1], verts[:n_grid, 2]
    theta = np.arctan2(x, z)
    yc_e, zc_e = P.ear_centre
    ear = np.zeros(n_grid, bool)
    for sx in (1.0, -1.0):
        base = radius(theta, y, with_eyes=False)
        e = (sx * x > 40) & (np.hypot((y - yc_e) / (P.ear_length / 2 + 3),
                                      (z - zc_e) / (P.ear_width / 2 + 3)) < 1.0)
        ear |= e & (base > 0)
    reg["ears"] = np.where(ear)[0]
    face = (np.abs(theta) < 1.25) & (y > P.y_menton - 6) & (y < 95) & (z > 20)
    face[g.idx(np.arange(nr), 0)] = False
    reg["face"] = np.sort(np.concatenate([np.where(face)[0], reg["inner_mouth"]]))
    j_jaw = g.row("jaw_line")
    neck = np.zeros(n_grid, bool)
    neck[: (j_jaw - 1) * nc] = True
    neck &= ~((np.abs(theta) < 0.8) & (y > P.y_menton - 12))
    cap = np.arange(bag[-1] + 1, len(verts))         # the cap closing the neck
    reg["neck_base"] = cap
    reg["neck"] = np.concatenate([np.where(neck)[0], cap])
    # the UV seam: the back column and its duplicate, from the cap of the neck to the crown
    cap_rows = cap[0] + nc * np.arange((len(cap) - 1) // nc)
    reg["back_seam_right"] = np.concatenate([cap_rows[::-1], g.idx(np.arange(nr), 0)])
    reg["back_seam_left"] = np.concatenate([cap_rows[::-1] + nc - 1, g.idx(np.arange(nr), nc - 1)])
    reg["midline"] = g.idx(np.arange(nr), nc // 2)
    return {k: np.asarray(v, dtype=np.int64) for k, v in reg.items()}
