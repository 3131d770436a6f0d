"""The main window's 3D view shows an open mouth like a mouth (issue 25 item 13), as a user gets
it: the jaw slider opened, the front view zoomed onto the lips, with and without the texture and
after a heat map is switched off again."""

from __future__ import annotations

import numpy as np
import pytest

from tests.gui.conftest import open_head_viewer


@pytest.fixture
def viewer(qapp, template):
    yield from open_head_viewer(qapp, template)


def _pixel(v, point) -> tuple[int, int]:
    ren = v.plotter.renderer
    ren.SetWorldPoint(*point, 1.0)
    ren.WorldToDisplay()
    x, y, _ = ren.GetDisplayPoint()
    h = ren.GetSize()[1]
    return int(round(h - 1 - y)), int(round(x))


def _mouth_samples(v, template, img):
    """Mean RGB of a 5x5 patch on the front upper incisors (1.5 mm above their edge), on the opening between the upper
    and lower incisors, and on the cheek 10 mm beside the mouth corner."""
    head = v.head
    upper = head.part_meshes["upper_teeth"].points
    lower = head.part_meshes["lower_teeth"].points
    # the labial face of the two central incisors, and their biting edges
    front_u = upper[upper[:, 2] > upper[:, 2].max() - 2.0]
    front_l = lower[lower[:, 2] > lower[:, 2].max() - 2.0]
    tooth = np.array([4.25, front_u[:, 1].min() + 1.5, front_u[:, 2].max()])  # mid-crown
    gap = np.array([0.0, 0.5 * (front_u[:, 1].min() + front_l[:, 1].max()),
                    0.5 * (front_u[:, 2].max() + front_l[:, 2].max())])
    corner = template.vertices[template.feature_points["2.4"]]
    rest = template.vertices
    near = np.hypot(rest[:, 0] - (corner[0] + 10.0), rest[:, 1] - corner[1])
    front = rest[:, 2] > corner[2] - 15.0
    cheek = head.skin.points[np.argmin(np.where(front, near, np.inf))]

    def patch(p):
        r, c = _pixel(v, p)
        return img[r - 2:r + 3, c - 2:c + 3].reshape(-1, 3).astype(float).mean(axis=0)

    return patch(tooth), patch(gap), patch(cheek)


def _look(v, qapp, template):
    v.set_view("front")
    cam = v.plotter.camera
    lips = template.vertices[template.feature_points["2.2"]]
    shift = np.array([0.0, lips[1] - cam.focal_point[1], 0.0])
    cam.focal_point = tuple(np.array(cam.focal_point) + shift)
    cam.position = tuple(np.array(cam.position) + shift)
    cam.zoom(3.5)
    v.plotter.renderer.ResetCameraClippingRange()
    v.flush()
    qapp.processEvents()
    return v.screenshot(None)


def test_open_mouth_in_the_viewer(viewer, qapp, template, screenshot_dir):
    v = viewer
    v.jaw_slider.setValue(200)                        # 20 degrees, as a user drags it
    img = _look(v, qapp, template)
    from PIL import Image

    Image.fromarray(img).save(screenshot_dir / "mouth_open_viewer.png")
    tooth, gap, skin = _mouth_samples(v, template, img)
    assert tooth.mean() > 200 and (tooth.max() - tooth.min()) / tooth.max() < 0.2, tooth
    assert gap.mean() < 0.35 * skin.mean(), (gap, skin)     # the dark inside of the mouth

    v.act_texture.setChecked(False)                   # plain skin: the cavity stays dark
    img = _look(v, qapp, template)
    tooth2, gap2, skin2 = _mouth_samples(v, template, img)
    assert tooth2.mean() > 200 and gap2.mean() < 0.35 * skin2.mean(), (tooth2, gap2, skin2)
    assert gap2[0] > gap2[2], f"the plain cavity is a red lining, not grey: {gap2}"

    v.act_texture.setChecked(True)                    # a heat map on and off: the same mouth
    v.set_skin_scalars(template.vertices[:, 1])
    v.set_skin_scalars(None)
    again = _look(v, qapp, template)
    assert float(np.abs(again.astype(int) - _look(v, qapp, template).astype(int)).mean()) < 0.05
    _, gap3, _ = _mouth_samples(v, template, again)
    np.testing.assert_allclose(gap3, gap, atol=6)
