"""The 116-dot layout: placement rules, determinism, symmetry, density, painting and anchors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.errors import InputFileError
from app.model.head.dot_layout import (
    MID_TOL_MM,
    MIN_SPACING_MM,
    N_DOTS,
    DotLayout,
    closest_points_on_triangles,
    dot_samples,
    load_dot_layout,
    make_dot_layout,
    paint_dots,
    save_dot_layout,
)


@pytest.fixture(scope="module")
def layout(template):
    return make_dot_layout(template)


def test_count_names_and_anchors(layout, template):
    assert layout.n_dots == N_DOTS == 116
    assert len(set(layout.names)) == N_DOTS
    tris = template.triangles()
    assert layout.triangles.min() >= 0 and layout.triangles.max() < len(tris)
    assert np.allclose(layout.bary.sum(1), 1) and layout.bary.min() >= 0
    assert set(layout.groups) <= {"lips", "perioral", "nose", "cheek", "forehead", "chin", "jaw"}


def test_deterministic(layout, template):
    again = make_dot_layout(template)
    assert np.array_equal(again.triangles, layout.triangles)
    assert np.array_equal(again.bary, layout.bary)
    assert list(again.names) == list(layout.names)


def test_dots_stay_off_cavities_eyes_and_ears(layout, template):
    tris = template.triangles()
    corners = tris[layout.triangles]
    for region in ("cavities", "nostrils", "inner_mouth", "eye_corners", "ears"):
        idx = template.regions.get(region, np.zeros(0, int))
        assert not np.isin(corners, idx).any(), region
    assert np.isin(corners, template.regions["face"]).all()
    # dots may sit on the vermilion right next to the lip line (that is where pressing and
    # rolling the lips hides them), but never on a triangle bridging the mouth slit, and the
    # whole disc stays on its own lip
    iu, il = template.regions["inner_lip_upper"], template.regions["inner_lip_lower"]
    assert not (np.isin(corners, iu).any(1) & np.isin(corners, il).any(1)).any()
    centres = layout.positions(template.vertices, tris)
    to_line = np.full(N_DOTS, np.inf)
    for contour in (iu, il):
        c = template.vertices[np.asarray(contour)[np.argsort(template.vertices[contour, 0])]]
        line = np.concatenate([c[:-1] + f * (c[1:] - c[:-1]) for f in np.linspace(0, 1, 50)])
        d = np.linalg.norm(centres[:, None] - line[None], axis=2).min(axis=1)
        assert (d > layout.radius_mm).all(), "a dot's disc crosses the lip line"
        to_line = np.minimum(to_line, d)
    assert ((layout.groups == "lips") & (to_line < 3.0)).sum() >= 6, "no dots along the lip line"
    pos = layout.positions(template.vertices, tris)
    dmin = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(N_DOTS) * 1e9
    assert dmin.min() > 2.5 * layout.radius_mm.max(), "dots overlap"


def test_symmetric_about_midline(layout, template):
    pos = layout.positions(template.vertices, template.triangles())
    mirrored = pos * [-1, 1, 1]
    d = np.linalg.norm(mirrored[:, None] - pos[None], axis=2).min(axis=1)
    # (not exact: a quad's two triangles are not mirror images of the other side's, so the
    # mirror image is snapped onto the mesh; candidates whose image is off it are not used)
    assert np.median(d) < 0.15 and np.percentile(d, 90) < 0.5 and d.max() < 0.8
    mid = np.abs(pos[:, 0]) < 1.6
    assert mid.sum() >= 6 and np.abs(pos[mid, 0]).max() < 0.3


def test_denser_around_the_lips(layout, template):
    v = template.vertices
    pos = layout.positions(v, template.triangles())
    lips = v[template.regions["lips"]]
    d = np.linalg.norm(pos[:, None] - lips[None], axis=2).min(axis=1)
    nn = np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=2), axis=1)[:, 1]
    near, far = d < 12, d > 35
    assert near.sum() >= 25 and far.sum() >= 30
    # spacing to the nearest neighbour: at least twice as tight near the mouth
    assert np.median(nn[near]) * 2.0 < np.median(nn[far])
    assert (layout.groups == "lips").sum() >= 12


def test_dots_follow_the_skin(layout, template):
    tris = template.triangles()
    rest = layout.positions(template.vertices, tris)
    opened = layout.positions(template.posed(0.3)["skin"], tris)
    move = np.linalg.norm(opened - rest, axis=1)
    chin = layout.groups == "chin"
    forehead = layout.groups == "forehead"
    assert move[chin].mean() > 5.0 and move[forehead].max() < 0.5
    both = layout.positions(np.stack([template.vertices, template.posed(0.3)["skin"]]), tris)
    assert both.shape == (2, N_DOTS, 3) and np.allclose(both[1], opened)


def test_ring_samples_lie_on_the_disc(layout, template):
    st, sb = dot_samples(layout, template)
    tris = template.triangles()
    pts = np.einsum("ksj,ksjc->ksc", sb, template.vertices[tris[st]])
    r = np.linalg.norm(pts[:, 1:] - pts[:, :1], axis=2)
    want = 0.7 * layout.radius_mm[:, None]
    # projected onto the curved skin: close to the wanted radius (lips curve most)
    assert np.median(np.abs(r - want)) < 0.05 and np.abs(r - want).max() < 0.5


def test_paint_dots_inks_discs_of_the_right_size(layout, template):
    tex = np.full((1024, 1024, 3), 200, np.uint8)
    painted = paint_dots(tex, template, layout)
    dark = painted.mean(axis=2) < 120
    assert dark.any()
    # every dot centre is inked (through the template uv: v = 0 at the bottom row)
    tris = template.triangles()
    uvc = np.einsum("kj,kjc->kc", layout.bary, template.uv[tris[layout.triangles]])
    cols = np.clip((uvc[:, 0] * 1024).astype(int), 0, 1023)
    rows = np.clip(((1 - uvc[:, 1]) * 1024).astype(int), 0, 1023)
    assert dark[rows, cols].mean() > 0.95
    # inked area in mm^2 through the local texture density ~ pi r^2 per dot
    v, uv = template.vertices, template.uv
    t = tris[layout.triangles]
    a3 = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    e1, e2 = (uv[t[:, 1]] - uv[t[:, 0]]) * 1024, (uv[t[:, 2]] - uv[t[:, 0]]) * 1024
    a2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    mm2_per_texel = np.median(a3 / a2)
    total = dark.sum() * mm2_per_texel
    expect = np.sum(np.pi * layout.radius_mm ** 2)
    assert 0.6 * expect < total < 1.6 * expect
    assert painted.shape == tex.shape and (painted[~dark] == 200).mean() > 0.99


def test_closest_points_brute_force():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(30, 3)) * 10
    tris = rng.integers(0, 30, size=(20, 3))
    tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
    q = rng.normal(size=(50, 3)) * 12
    t, b, d = closest_points_on_triangles(q, v, tris)
    assert np.allclose(b.sum(1), 1) and b.min() >= -1e-9
    p = np.einsum("kj,kjc->kc", b, v[tris[t]])
    assert np.allclose(np.linalg.norm(p - q, axis=1), d)
    # no point on any triangle (dense barycentric grid) is closer
    g = np.array([(i, j, 20 - i - j) for i in range(21) for j in range(21 - i)]) / 20.0
    dense = np.einsum("gj,tjc->tgc", g, v[tris]).reshape(-1, 3)
    best = np.linalg.norm(q[:, None] - dense[None], axis=2).min(axis=1)
    assert np.all(d <= best + 1e-9)


def test_json_round_trip_and_errors(layout, tmp_path):
    p = tmp_path / "dots.json"
    save_dot_layout(layout, p)
    back = load_dot_layout(p, n_triangles=int(layout.triangles.max()) + 1)
    assert np.array_equal(back.triangles, layout.triangles)
    assert np.allclose(back.bary, layout.bary) and list(back.names) == list(layout.names)
    d = json.loads(p.read_text())
    d["dots"][3]["bary"] = [0.5, 0.5, 0.5]
    with pytest.raises(InputFileError, match=r"dots\[3\]\.bary"):
        DotLayout.from_json(d, p)
    with pytest.raises(InputFileError, match="triangle"):
        load_dot_layout(p, n_triangles=3)
    p.write_text('{"format": "something-else"}')
    with pytest.raises(InputFileError, match="not a dot layout"):
        load_dot_layout(p)
    p.write_text("{oops")
    with pytest.raises(InputFileError, match=r"dots.json:1: invalid JSON"):
        load_dot_layout(p)


def test_front_visibility_and_dots_seen_from_the_front(layout, template):
    from app.model.head.dot_layout import front_visible

    # two parallel squares: the one behind is hidden where the front one covers it
    sq = np.array([[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]], float)
    v = np.concatenate([sq, sq * [2, 2, 1] - [0, 0, 30]])
    tris = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    q = np.array([[0, 0, 0], [0, 0, -30], [15, 15, -30]], float)
    assert list(front_visible(v, tris, q)) == [True, False, True]
    pos = layout.positions(template.vertices, template.triangles())
    assert front_visible(template.vertices, template.triangles(), pos).all()


def _brightness(texture, uv):
    h, w = texture.shape[:2]
    col = np.clip((uv[..., 0] * w).astype(int), 0, w - 1)
    row = np.clip(((1 - uv[..., 1]) * h).astype(int), 0, h - 1)
    return texture[row, col].max(axis=-1).astype(float)


def test_dots_sit_on_bare_skin_not_on_brows_or_hair(layout, template):
    """A dark dot on an eyebrow or in the hair is invisible: every dot's disc and a margin
    around it are on skin-bright texture, and the dots keep clear of the brow feature points."""
    tex = template.texture
    assert tex is not None
    tris = template.triangles()
    # the whole disc and a margin around it (the layout keeps one radius), through the uv
    for ring in (0.5, 1.0, 1.75):
        st, sb = dot_samples(layout, template, n_ring=16, ring=ring)
        uv = np.einsum("ksj,ksjc->ksc", sb, template.uv[tris[st]])
        b = _brightness(tex, uv)
        face = template.regions["face"]
        skin = np.median(_brightness(tex, template.uv[face]))
        assert b.min() > 0.6 * skin, (ring, layout.names[np.argmin(b.min(axis=1))])
    # the brows really are dark in this texture (so the check above means something) ...
    brows = [k for k in template.feature_points if k.startswith("4.")]
    assert len(brows) >= 4
    bb = _brightness(tex, template.uv[[template.feature_points[k] for k in brows]])
    assert (bb < 0.6 * skin).sum() >= 2   # the inner brow points (the tails fade out)
    # ... and no dot's disc is on them
    pos = layout.positions(template.vertices, tris)
    fp = template.vertices[[template.feature_points[k] for k in brows]]
    assert np.linalg.norm(pos[:, None] - fp[None], axis=2).min() > 2 * layout.radius_mm.max()
    # the hair (dark above the forehead) is kept off as well: the top dots are below it
    top = pos[np.argmax(pos[:, 1])]
    v = template.vertices
    above = (np.abs(v[:, 0] - top[0]) < 5) & (v[:, 1] > top[1] + 10) & (v[:, 2] > 0)
    assert above.any() and (_brightness(tex, template.uv[above]) < 0.6 * skin).any(), \
        "no hair above the top dot?"


def test_minimum_spacing_including_mirror_pairs_at_the_midline(layout, template):
    pos = layout.positions(template.vertices, template.triangles())
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(N_DOTS) * 1e9
    # mirror anchors are snapped onto the mesh (up to 0.6 mm), hence the small allowance
    assert d.min() >= MIN_SPACING_MM - 0.6, d.min()
    # a dot near the midline is on it (one dot), or beside its own mirror image far enough
    ax = np.abs(pos[:, 0])
    assert not ((ax > MID_TOL_MM) & (2 * ax < MIN_SPACING_MM - 0.6)).any()
    assert np.abs(pos[ax <= MID_TOL_MM, 0]).max() < 0.3


@pytest.mark.slow
def test_every_reference_person_gets_bare_skin_dots_and_no_close_pairs():
    """On the library's people (other face shapes and textures) the same rules hold; before the
    midline rule some of them got a dot 1.6 mm off the midline beside its own mirror image."""
    from app.io.library_io import build_default_library

    lib = build_default_library(seed=0)
    assert len(lib.references) >= 5
    for person in lib.references:
        t = lib.person_template(person.id)
        lay = make_dot_layout(t)
        tris = t.triangles()
        pos = lay.positions(t.vertices, tris)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(lay.n_dots) * 1e9
        assert lay.n_dots == N_DOTS and d.min() >= MIN_SPACING_MM - 0.6, (person.id, d.min())
        ax = np.abs(pos[:, 0])
        assert not ((ax > MID_TOL_MM) & (2 * ax < MIN_SPACING_MM - 0.6)).any(), person.id
        st, sb = dot_samples(lay, t, n_ring=16, ring=1.0)
        b = _brightness(t.texture, np.einsum("ksj,ksjc->ksc", sb, t.uv[tris[st]]))
        skin = np.median(_brightness(t.texture, t.uv[t.regions["face"]]))
        assert b.min() > 0.6 * skin, (person.id, lay.names[np.argmin(b.min(axis=1))])
