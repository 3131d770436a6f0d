"""The inside of the mouth looks like a mouth: off-white teeth with a gum band, a cavity that
darkens towards the throat (issue 25 item 13). Checked on the colour factors and on an
off-screen render of the open mouth, by projecting visible vertices into the picture."""

from __future__ import annotations

import numpy as np
import pytest

from app.model.head.interior import cavity_shade, interior_shading


@pytest.fixture(scope="module")
def shading(template):
    return interior_shading(template)


def test_factors_stay_outside_the_mouth_and_darken_inside(template, shading):
    mouth = template.regions["inner_mouth"]
    outside = np.setdiff1d(np.arange(template.n_vertices), mouth)
    np.testing.assert_allclose(shading.skin_shade[outside], 1.0)
    np.testing.assert_allclose(shading.skin_plain[outside], 1.0)
    z_lip = template.vertices[np.concatenate([template.regions["inner_lip_upper"],
                                              template.regions["inner_lip_lower"]]), 2].max()
    depth = z_lip - template.vertices[mouth, 2]
    f = shading.skin_shade[mouth, 0]
    order = np.argsort(depth)
    assert np.all(np.diff(f[order]) <= 1e-12), "the cavity must darken with depth"
    assert f[depth > 50].max() < 0.25 and f[depth < 6].min() > 0.75
    # the plain (untextured) cavity turns from skin colour to a red lining
    assert np.all(shading.skin_plain[mouth][depth > 6, 1] < 0.6 * shading.skin_plain[mouth][
        depth > 6, 0] + 1e-9)


def test_teeth_have_a_gum_band_and_darken_towards_the_molars(template, shading):
    for name in ("upper_teeth", "lower_teeth"):
        part = template.parts[name]
        col = shading.parts[name] * np.asarray(part.color)
        v = part.vertices
        front = v[:, 2] > v[:, 2].max() - 3.0
        y = v[:, 1]
        upper = name == "upper_teeth"
        root = y > np.quantile(y[front], 0.97) if upper else y < np.quantile(y[front], 0.03)
        crown_mid = np.abs(y - np.median(y[front])) < 1.0
        crown = col[front & crown_mid]
        gum = col[front & root]
        assert crown.min() > 0.65 and np.ptp(crown.mean(axis=0)) < 0.12, \
            "crowns off-white"
        assert np.all(gum[:, 0] - gum[:, 1] > 0.25), "a pink gum band at the root end"
        back = v[:, 2] < v[:, 2].max() - 30.0
        assert col[back].mean() < 0.8 * col[front & crown_mid].mean(), "molars in shade"
    for name in ("upper_gums", "lower_gums", "tongue"):
        f = shading.parts[name][:, 0]
        z = template.parts[name].vertices[:, 2]
        assert f[np.argmin(z)] < f[np.argmax(z)], f"{name}: darker deeper in"


def _render_open_mouth(template, jaw=0.3, size=(640, 480)):
    import pyvista as pv

    from app.render.head import HeadActor, set_view

    pl = pv.Plotter(off_screen=True, window_size=list(size))
    pl.set_background((0.93, 0.94, 0.96))
    head = HeadActor(pl, template, jaw_angle=jaw)
    pl.enable_lightkit()
    set_view(pl, template, "front", zoom=1.0)
    cam = pl.camera
    lips = template.vertices[template.feature_points["2.2"]]
    shift = np.array([0.0, lips[1], 0.0]) - np.array([0.0, cam.focal_point[1], 0.0])
    cam.focal_point = tuple(np.array(cam.focal_point) + shift)
    cam.position = tuple(np.array(cam.position) + shift)
    cam.zoom(4.0)
    pl.reset_camera_clipping_range()
    pl.render()
    img = pl.screenshot(return_img=True).astype(float)
    zbuf = pl.get_image_depth(fill_value=np.inf)
    return pl, head, img, zbuf


def _visible_pixels(pl, points, zbuf, tol=0.6):
    """(k, 2) pixel rows/cols of the ``points`` (mm) that the z-buffer shows (nothing nearer
    than ``tol`` mm in front of them), and the boolean mask over ``points``."""
    ren = pl.renderer
    h, w = zbuf.shape
    cam = np.array(pl.camera.position)
    rows, cols, ok = [], [], []
    for p in points:
        ren.SetWorldPoint(*p, 1.0)
        ren.WorldToDisplay()
        x, y, _ = ren.GetDisplayPoint()
        c, r = int(round(x)), int(round(h - 1 - y))
        inside = 0 <= r < h and 0 <= c < w
        # get_image_depth gives the (negative) camera-space depth of the nearest surface
        seen = inside and np.isfinite(zbuf[r, c]) and abs(
            -zbuf[r, c] - np.dot(p - cam, _view_dir(pl))) < tol
        rows.append(r)
        cols.append(c)
        ok.append(bool(seen))
    ok = np.array(ok)
    return np.column_stack([rows, cols])[ok], ok


def _view_dir(pl):
    d = np.array(pl.camera.focal_point) - np.array(pl.camera.position)
    return d / np.linalg.norm(d)


def _surface_samples(points, rest, faces, per_face=12, seed=0):
    """Points spread over the quads ``faces`` of the posed ``points`` and the same points on the
    ``rest`` shape (random barycentric weights over the two triangles of each quad)."""
    rng = np.random.default_rng(seed)
    f = np.repeat(np.asarray(faces), per_face, axis=0)
    second = rng.random(len(f)) < 0.5
    tri = np.where(second[:, None], f[:, [0, 2, 3]], f[:, [0, 1, 2]])
    w = rng.dirichlet(np.ones(3), len(f))
    return (np.einsum("ij,ijk->ik", w, points[tri]), np.einsum("ij,ijk->ik", w, rest[tri]))


def test_open_mouth_render_teeth_bright_cavity_dark_and_darker_deeper(template):
    pl, head, img, zbuf = _render_open_mouth(template)
    try:
        skin = head.skin.points.copy()
        teeth = head.part_meshes["upper_teeth"].points.copy()
        # the labial faces of the front teeth
        front = teeth[:, 2] > teeth[:, 2].max() - 4.0
        px_t, _ = _visible_pixels(pl, teeth[front], zbuf)
        lips = template.regions["lips"]
        px_l, _ = _visible_pixels(pl, skin[lips], zbuf)
        mouth = template.regions["inner_mouth"]
        inside = np.isin(template.faces, mouth).all(axis=1)
        pts, rest = _surface_samples(skin, template.vertices, template.faces[inside])
        px_m, seen_m = _visible_pixels(pl, pts, zbuf)
        # the same picture with the mouth's colour factors all 1 (the old, unshaded look)
        arr = head.skin.point_data["shade_texture"]
        arr[:] = 255
        head.skin.GetPointData().GetArray("shade_texture").Modified()
        pl.render()
        flat = pl.screenshot(return_img=True).astype(float)
    finally:
        pl.close()
    assert len(px_t) > 6 and len(px_l) > 20 and len(px_m) > 100
    tooth = img[px_t[:, 0], px_t[:, 1]]
    lip = img[px_l[:, 0], px_l[:, 1]]
    cav = img[px_m[:, 0], px_m[:, 1]]
    t_med = np.median(tooth, axis=0)
    # teeth: bright and nearly colourless, and not the old grey (dull, or with a blue tint)
    assert t_med.mean() > 205, f"teeth too dark: {t_med}"
    assert (t_med.max() - t_med.min()) / t_med.max() < 0.2, f"teeth too saturated: {t_med}"
    assert t_med[0] >= t_med[2], f"teeth grey-blue: {t_med}"
    # the cavity: darker than the lips, and darker deeper in
    z_lip = template.vertices[np.concatenate([template.regions["inner_lip_upper"],
                                              template.regions["inner_lip_lower"]]), 2].max()
    depth = z_lip - rest[seen_m, 2]
    lum = cav.mean(axis=1)
    assert np.median(lum) < 0.5 * np.median(lip.mean(axis=1)), (np.median(lum), lip.mean())
    assert np.percentile(lum, 10) < 40, "no dark throat"
    # what the front view shows of the cavity is its back (the throat): in shade, as dark as
    # its depth says (the unshaded cavity there was lit like the face)
    unshaded = flat[px_m[:, 0], px_m[:, 1]].mean(axis=1)
    deep = depth > 40.0
    assert deep.sum() > 50
    ratio = lum[deep].mean() / unshaded[deep].mean()
    assert ratio < 0.35, ratio
    assert abs(ratio - cavity_shade(depth[deep]).mean()) < 0.12, ratio


def test_ict_model_gets_the_same_mouth(ict_dir):
    """The factors come from regions and part names every template has: the ICT Face Model's
    mouth socket darkens towards its back and its teeth get crowns and gum bands too."""
    from app.io.ict import load_ict_template

    t = load_ict_template(ict_dir / "ict_face_model_light.npz")
    s = interior_shading(t)
    mouth = t.regions["inner_mouth"]
    z_lip = t.vertices[np.concatenate([t.regions["inner_lip_upper"],
                                       t.regions["inner_lip_lower"]]), 2].max()
    depth = z_lip - t.vertices[mouth, 2]
    f = s.skin_shade[mouth, 0]
    assert f[depth > 40].mean() < 0.3 and f[depth < 10].mean() > 0.6
    for name in ("upper_teeth", "lower_teeth"):
        col = s.parts[name] * np.asarray(t.parts[name].color)
        z = t.parts[name].vertices[:, 2]
        front = col[z > z.max() - 5.0]
        assert np.median(front.mean(axis=1)) > 0.8                        # off-white incisors
        assert np.any(col[:, 0] - col[:, 1] > 0.25)                       # gum bands
