"""The exports carry the inside of the mouth as the viewer draws it (issue 25 item 13): GLB
``COLOR_0`` factors on the skin and the teeth, gums and tongue (clip and character exports),
PLY vertex colours."""

from __future__ import annotations

import numpy as np
import pytest

from app.export import export_clip
from app.export.character import export_character
from app.export.glb import SKIN_COLOR
from app.model.head.interior import interior_shading
from app.model.studio.synthetic_clip import synthetic_clip
from tests.export.test_export import Glb, _read_ply

_INSIDE = ("upper_teeth", "lower_teeth", "upper_gums", "lower_gums", "tongue")


@pytest.fixture(scope="module")
def shading(template):
    return interior_shading(template, SKIN_COLOR)


def _colors(glb, mesh_name):
    mesh = next(m for m in glb.g.meshes if m.name == mesh_name)
    acc = mesh.primitives[0].attributes.COLOR_0
    return None if acc is None else glb.read(acc)


@pytest.mark.parametrize("kind", ["clip", "character"])
def test_glb_color_0_is_the_mouth_shading(template, shading, tmp_path, kind):
    if kind == "clip":
        path = tmp_path / "c.glb"
        export_clip(synthetic_clip(template, seconds=0.2, fps=25, seed=1), path)
    else:
        (path,) = export_character(template, tmp_path / "h.glb")
    glb = Glb(path)
    skin = _colors(glb, "skin")
    np.testing.assert_allclose(skin, shading.skin_shade, atol=1e-6)  # textured: factors
    mouth = template.regions["inner_mouth"]
    assert skin[mouth].min() < 0.2 and np.all(np.delete(skin, mouth, axis=0) == 1.0)
    for name in _INSIDE:
        np.testing.assert_allclose(_colors(glb, name), shading.parts[name], atol=1e-6)
    assert _colors(glb, "eyeball_l") is None


def test_untextured_glb_and_ply_use_the_plain_factors(template, shading, tmp_path):
    path = tmp_path / "plain.glb"
    export_clip(synthetic_clip(template, seconds=0.2, fps=25, seed=1), path, texture=False)
    np.testing.assert_allclose(_colors(Glb(path), "skin"), shading.skin_plain, atol=1e-6)
    folder = export_clip(synthetic_clip(template, seconds=0.12, fps=25, seed=1), tmp_path / "m.ply")
    _, rec, _ = _read_ply(sorted(folder.glob("m_*.ply"))[0])
    n = template.n_vertices
    want = np.round(np.asarray(SKIN_COLOR) * shading.skin_plain * 255)
    np.testing.assert_allclose(rec["rgb"][:n], want, atol=1)
    off = n
    for name, part in template.parts.items():
        k = len(part.vertices)
        f = shading.parts.get(name, np.ones((k, 3)))
        np.testing.assert_allclose(rec["rgb"][off:off + k],
                                   np.round(np.asarray(part.color) * f * 255), atol=1)
        off += k
    assert off == len(rec)
