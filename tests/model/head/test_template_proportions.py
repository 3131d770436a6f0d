"""Done-when figure: the generic head's proportions are human, measured against the real ICT
face. After a similarity Procrustes on the FPs both share, the template's FPs lie within 6 mm RMS
of the ICT neutral's Multi-PIE 68 landmarks (two random ICT identities differ by a median of
about 4 mm on the same measure)."""

from __future__ import annotations

import numpy as np

from app.io.template_io import load_builtin_template
from app.model.head.template import FP_TO_MULTIPIE68, fp_landmark_rms, similarity_align


def test_fp_rms_to_ict_landmarks(ict_dir):
    raw = np.load(ict_dir / "ict_face_model_light.npz")
    lm_idx = raw["landmarks_multipie68"]
    neutral_lm = raw["neutral"][lm_idx].astype(np.float64) * 10.0
    t = load_builtin_template()
    rms, names = fp_landmark_rms(t, neutral_lm)

    # for scale: pairs of random ICT identities (unit-variance coefficients) on the same FPs
    deltas = raw["identity_deltas"][:, lm_idx].astype(np.float64) * 10.0   # (100, 68, 3)
    rng = np.random.default_rng(0)
    sel = [list(FP_TO_MULTIPIE68[n]) for n in names]

    def fp_of(lm):
        return np.array([lm[s].mean(axis=0) for s in sel])

    pair = []
    for _ in range(200):
        a = neutral_lm + np.tensordot(rng.standard_normal(100), deltas, axes=1)
        b = neutral_lm + np.tensordot(rng.standard_normal(100), deltas, axes=1)
        pair.append(similarity_align(fp_of(a), fp_of(b))[1])
    print(f"\ngeneric head vs ICT neutral: {rms:.2f} mm RMS on {len(names)} shared FPs "
          f"(two random ICT faces: median {np.median(pair):.2f} mm)")
    assert len(names) >= 35
    assert rms < 6.0


def test_face_surface_near_the_ict_face(ict_dir):
    """Beyond the FPs: after the same FP alignment (the ICT face mapped onto the template), the
    front of the template's face lies close to the real face's surface."""
    from scipy.spatial import cKDTree

    from app.io.ict import load_ict_template
    from app.model.head.template import quads_to_triangles

    raw = np.load(ict_dir / "ict_face_model_light.npz")
    lm = raw["neutral"][raw["landmarks_multipie68"]].astype(np.float64) * 10.0
    ict = load_ict_template(ict_dir / "ict_face_model_light.npz")
    t = load_builtin_template()
    names = [n for n in FP_TO_MULTIPIE68 if n in t.feature_points]
    ours = np.array([t.vertices[t.feature_points[n]] for n in names])
    theirs = np.array([lm[list(FP_TO_MULTIPIE68[n])].mean(axis=0) for n in names])
    # similarity transform ICT -> template from the shared FPs
    a, b = theirs - theirs.mean(0), ours - ours.mean(0)
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = np.sum(s * np.diag(d)) / np.sum(a * a)
    iv = scale * (ict.vertices - theirs.mean(0)) @ rot + ours.mean(0)
    # the ICT surface densely sampled: vertices plus triangle centroids
    tri = quads_to_triangles(ict.faces)
    dense = np.concatenate([iv, iv[tri].mean(axis=1)])
    face = np.asarray(t.regions["face"])
    face = face[(face < len(t.jaw.weights)) & (t.vertices[face, 2] > 30.0)]
    dist = cKDTree(dense).query(t.vertices[face])[0]
    print(f"\ngeneric head vs ICT face surface: median {np.median(dist):.2f} mm, 90th percentile "
          f"{np.percentile(dist, 90):.2f} mm over {len(face)} front face vertices")
    # the same without the cavities (inside of the mouth, nostrils, eye corners): their share of
    # the vertices moves the 90th percentile whenever the grid's columns change
    outer = ~np.isin(face, t.regions["cavities"])
    print(f"without the cavities: median {np.median(dist[outer]):.2f} mm, 90th percentile "
          f"{np.percentile(dist[outer], 90):.2f} mm over {int(outer.sum())} vertices")
    assert np.median(dist) < 2.0  # 2.23 before the nose, cheeks and chin were corrected
