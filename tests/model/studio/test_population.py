"""The face population: determinism, plausibility, labels that predict shape, the ICT variant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from sklearn.decomposition import PCA
from sklearn.linear_model import LogisticRegression, Ridge
from sklearn.model_selection import StratifiedKFold, cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from app.model.studio import population as pop
from app.model.studio.library import build_library, simulate_performance


@pytest.fixture(scope="module")
def library(template):
    return build_library(template, seed=0)


def _shapes(lib) -> np.ndarray:
    return np.stack([p.shape for p in lib.persons])


def test_population_size_and_labels(library):
    assert len(library.persons) >= 40
    refs = library.references
    assert len(refs) == 10
    g = np.array([p.gender for p in library.persons])
    ages = np.array([p.age for p in library.persons])
    assert 0.4 < g.mean() < 0.6 and 0.4 < np.mean([p.gender for p in refs]) < 0.6
    assert ages.min() >= 18 and ages.max() <= 75 and np.ptp(ages) > 40
    assert len({p.id for p in library.persons}) == len(library.persons)


def test_same_seed_same_bytes_other_seed_other_faces(template, library):
    again = build_library(template, seed=0)
    assert _shapes(again).tobytes() == _shapes(library).tobytes()
    assert again.persons[3].texture.tobytes() == library.persons[3].texture.tobytes()
    other = build_library(template, seed=1, small=True)
    assert not np.allclose(_shapes(other)[0], _shapes(library)[0])


def test_variation_is_plausible_smooth_local_and_nearly_symmetric(template, library):
    v = template.vertices
    d = _shapes(library) - v[None]                                    # (N, n, 3)
    rms = np.sqrt((d ** 2).sum(-1).mean(-1))
    assert 1.5 < np.median(rms) < 10.0, rms                           # mm, face to template
    assert np.abs(d).max() < 25.0
    # smooth: neighbouring vertices move alike (displacement gradient well below 1)
    tri = template.triangles()
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    elen = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    ok = elen > 1e-6
    grad = np.linalg.norm(d[:, edges[ok, 0]] - d[:, edges[ok, 1]], axis=-1) / elen[ok]
    assert np.median(grad) < 0.1 and np.quantile(grad, 0.999) < 0.7
    # nearly symmetric: mirror every vertex (x -> -x) and compare the displacement
    mirror_pts = v * np.array([-1.0, 1.0, 1.0])
    dist, mirror = cKDTree(v).query(mirror_pts)
    good = dist < 1.0
    assert good.mean() > 0.8, "template should be symmetric about x = 0"
    dm = d[:, mirror] * np.array([-1.0, 1.0, 1.0])
    diff = np.linalg.norm(d[:, good] - dm[:, good], axis=-1)          # (N, k) mm
    ratio = diff.mean(-1) / np.linalg.norm(d[:, good], axis=-1).mean(-1)
    assert np.all(ratio < 0.3), ratio                                 # mostly symmetric ...
    assert np.median(diff.max(-1)) > 0.5                              # ... with a visible asymmetry
    assert np.median(diff.max(-1)) < 6.0


def _procrustes_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance (mm) of point sets after the best similarity transform of b onto a."""
    a0, b0 = a - a.mean(0), b - b.mean(0)
    u, s, vt = np.linalg.svd(b0.T @ a0)
    if np.linalg.det(u @ vt) < 0:
        u[:, -1] *= -1
        s[-1] *= -1
    r = u @ vt
    scale = s.sum() / (b0 ** 2).sum()
    return float(np.sqrt(((scale * b0 @ r - a0) ** 2).sum(1).mean()))


def test_faces_differ_as_much_as_real_faces_do(template, library):
    """Calibration: two random ICT identity-model faces differ by a median 4.0 mm RMS on their
    landmarks after similarity alignment (issue 2); our faces on the template's feature points
    should be of the same order (not near-copies, not caricatures)."""
    fp = np.array(sorted(set(template.feature_points.values())))
    x = [p.shape[fp] for p in library.persons]
    d = [_procrustes_rms(x[i], x[j]) for i in range(len(x)) for j in range(i + 1, len(x))]
    print(f"median pairwise feature-point RMS {np.median(d):.2f} mm")
    assert 2.5 < np.median(d) < 6.5


def test_variation_is_localised_on_face_features(template, library):
    """Displacement beyond the overall size change concentrates on the face, not the back of
    the head."""
    v = template.vertices
    shapes = _shapes(library)
    c = v.mean(axis=0)
    d = np.empty_like(shapes)
    for i, s in enumerate(shapes):                 # remove each face's best similarity fit
        sc = ((s - s.mean(0)) * (v - c)).sum() / ((v - c) ** 2).sum()
        d[i] = s - (s.mean(0) + sc * (v - c))
    d = d - d.mean(axis=0, keepdims=True)                             # population spread
    spread = np.sqrt((d ** 2).sum(-1).mean(0))                        # (n,)
    face = template.regions["face"]
    back = np.flatnonzero(v[:, 2] < np.quantile(v[:, 2], 0.15))
    assert spread[face].mean() > 1.3 * spread[back].mean()


def test_gender_and_age_predict_shape_cross_validated(library):
    """Labels correlate with shape: a cross-validated regression on PCA shape coordinates beats
    chance clearly (gender accuracy, age R^2), and shuffled labels do not."""
    # PCA is unsupervised (labels unused), so it is fitted once on all faces; the label
    # regressions are cross-validated on the 10 PCA coordinates
    x = PCA(n_components=10).fit_transform(_shapes(library).reshape(len(library.persons), -1))
    g = np.array([p.gender for p in library.persons]).astype(int)
    age = np.array([p.age for p in library.persons])
    cv = list(StratifiedKFold(n_splits=5, shuffle=True, random_state=0).split(x, g))
    clf = make_pipeline(StandardScaler(), LogisticRegression(C=1.0, max_iter=2000))
    acc = (cross_val_predict(clf, x, g, cv=cv) == g).mean()
    reg = make_pipeline(StandardScaler(), Ridge(alpha=1.0))
    pred = cross_val_predict(reg, x, age, cv=cv)
    r2 = 1 - ((pred - age) ** 2).sum() / ((age - age.mean()) ** 2).sum()
    rng = np.random.default_rng(0)
    g_shuf = rng.permutation(g)
    acc_shuf = (cross_val_predict(clf, x, g_shuf, cv=cv) == g_shuf).mean()
    print(f"gender CV accuracy {acc:.2f} (shuffled {acc_shuf:.2f}), age CV R^2 {r2:.2f}")
    assert acc >= 0.8
    assert r2 > 0.3
    assert acc > acc_shuf + 0.15


def test_round_vs_bony_axis(template, library):
    a = pop.FIELD_NAMES.index("cheek_fullness")
    r = np.array([p.roundness for p in library.persons])
    c = np.array([p.coefficients[a] for p in library.persons])
    assert np.corrcoef(r, c)[0, 1] > 0.5
    cheek = template.feature_points.get("5.1")
    if cheek is not None:   # rounder faces have fuller cheeks (further from the head axis)
        rad = np.array([np.hypot(p.shape[cheek, 0], p.shape[cheek, 2] + 80) for p in library.persons])
        assert np.corrcoef(r, rad)[0, 1] > 0.2


def test_textures_vary_in_tone_and_features(library):
    texs = [p.texture for p in library.persons[:12]]
    h, w, _ = texs[0].shape
    assert all(t.shape == (h, w, 3) and t.dtype == np.uint8 for t in texs)
    lum = np.array([t.mean() for t in texs])
    assert np.ptp(lum) > 40                                           # light to dark skin
    tones = np.array([p.texture_params["tone"] for p in library.persons[:12]])
    assert np.corrcoef(tones, lum)[0, 1] < -0.8                       # darker tone, darker image
    beards = [p for p in library.persons if p.texture_params["beard"] > 0]
    assert beards and all(p.gender == 1.0 for p in beards)


def test_parts_follow_the_face(library, template):
    p = library.persons[5]
    parts = p.parts
    assert set(parts) == set(template.parts)
    for name, verts in parts.items():
        assert verts.shape == template.parts[name].vertices.shape
        assert np.linalg.norm(verts - template.parts[name].vertices, axis=1).max() < 25
    pt = library.person_template(p.id)
    assert pt.n_vertices == template.n_vertices and np.array_equal(pt.vertices, p.shape)


# --------------------------------------------------------------------------------------- ICT
@pytest.fixture(scope="module")
def ict_library():
    from app.datasets import dataset

    d = dataset("ict-facekit")
    if d is None:
        pytest.skip("third-party data 'ict-facekit' not found (set VISEME_STUDIO_DATA or place "
                    "../shared/data/ict-facekit beside the checkout)")
    from app.io.library_io import build_ict_library

    return build_ict_library(d, n_faces=40, n_reference=10, seed=0)


def test_ict_population_builds_with_labels_that_predict_shape(ict_library):
    lib = ict_library
    assert len(lib.persons) == 40 and len(lib.references) == 10
    assert lib.shape_model.kind == "identity-modes" and lib.shape_model.modes.shape[0] == 100
    x = np.stack([p.shape for p in lib.persons])
    assert np.isfinite(x).all()
    rms = np.sqrt(((x - lib.template.vertices[None]) ** 2).sum(-1).mean(-1))
    assert 1.0 < np.median(rms) < 20.0
    g = np.array([p.gender for p in lib.persons]).astype(int)
    cv = StratifiedKFold(n_splits=5, shuffle=True, random_state=0)
    z = PCA(n_components=10).fit_transform(x.reshape(len(x), -1))
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    acc = (cross_val_predict(clf, z, g, cv=cv) == g).mean()
    print(f"ICT gender CV accuracy {acc:.2f}")
    assert acc >= 0.7


def test_ict_speech_uses_arkit_shapes(ict_library):
    lib = ict_library
    assert {"jawOpen", "mouthClose", "mouthFunnel", "mouthPucker"} <= set(lib.rig.shapes)
    s = lib.sentences[0]
    perf = simulate_performance(lib, lib.references[0].id, s.id)
    assert perf.skin.shape == (perf.n_frames, lib.template.n_vertices, 3)
    w = lib.rig.weights(perf.actions)
    assert w["jawOpen"].max() > 0.2 and w["mouthFunnel"].max() > 0.2
    moved = np.linalg.norm(perf.skin - lib.references[0].shape[None], axis=-1).max(axis=1)
    assert moved.max() > 5.0 and moved.min() < moved.max() / 3
    # the ground truth holds on the ICT face too: lips meet at p/b/m, open at a
    from app.model.studio.actions import mouth_measures

    m = mouth_measures(perf.skin, lib.template, lib.references[0].shape)
    lead = lib.table.bilabial_lead_s
    bil = [int(np.argmin(np.abs(perf.times - (0.5 * (a + b) - lead))))
           for lab, a, b in s.phones if lab in ("P", "B", "M")]
    vow = [int(np.argmin(np.abs(perf.times - 0.5 * (a + b))))
           for lab, a, b in s.phones if lab in ("AA", "AE", "AO")]
    assert bil and vow
    assert np.median(m["aperture"][bil]) < 0.5 and m["aperture"][bil].max() < 2.0
    assert m["aperture"][vow].min() > 5.0
