"""Issue 25 item 17 (skin banding): the skin textures themselves have no row-to-row stripes,
neither the template's texture nor a scan's (the Remesh tab's). The bands a render shows across
the cheeks come from the head's shape (see the README's main window section)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from app.model.remesh.scan import ScanGrid, simulate_neutral_scan


def _cheek(template) -> np.ndarray:
    """Skin vertices on the left cheek, away from the eye, nose and mouth."""
    v = template.vertices
    face = template.regions["face"]
    sel = face[(v[face, 0] > 30) & (v[face, 0] < 56) & (v[face, 1] > -28) & (v[face, 1] < 8)
               & (v[face, 2] > 60)]
    assert len(sel) > 10
    return sel


def _stripes(rows_img: np.ndarray) -> float:
    """Largest departure (0..255) of the row means of ``rows_img`` (h, w, 3) from their own
    smooth trend: a stripe pattern shows as a departure every few rows."""
    prof = rows_img.astype(np.float64).mean(axis=(1, 2))
    return float(np.abs(prof - gaussian_filter1d(prof, 3.0, mode="nearest")).max())


def test_template_texture_has_no_row_stripes_over_the_cheek(template):
    uv = template.uv[_cheek(template)]
    h, w = template.texture.shape[:2]
    r0, r1 = int((1 - uv[:, 1].max()) * h), int(np.ceil((1 - uv[:, 1].min()) * h))
    c0, c1 = int(uv[:, 0].min() * w), int(np.ceil(uv[:, 0].max() * w))
    patch = template.texture[r0:r1, c0:c1]
    assert patch.shape[0] > 15 and patch.shape[1] > 5
    assert _stripes(patch) < 2.0


def test_scan_texture_has_no_row_stripes_over_the_cheek(template):
    scan = simulate_neutral_scan(template, seed=2, pose_jitter=False,
                                 grid=ScanGrid(n_angles=360, height_step=1.0))
    cyl = scan.cylindrical_coords(template.vertices[_cheek(template)])
    a = np.round((cyl[:, 0] - scan.angle0) / scan.angle_step).astype(int)
    i = np.round((scan.height0 - cyl[:, 1]) / scan.height_step).astype(int)
    patch = scan.texture[i.min():i.max() + 1, a.min():a.max() + 1]
    valid = scan.valid[i.min():i.max() + 1, a.min():a.max() + 1]
    assert patch.shape[0] > 20 and valid.mean() > 0.95
    # the scanner's colour noise (2 levels per sample) averages out over a row
    assert _stripes(patch) < 2.0
