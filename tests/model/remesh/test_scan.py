"""Cylindrical scans: resampling a mesh, scanner defects, file round trips and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.errors import InputFileError
from app.io.scans.cylindrical import load_scan, save_scan
from app.model.remesh.scan import (
    CylindricalScan,
    ScanGrid,
    mesh_to_cylindrical_scan,
    simulate_scanner,
)


def _uv_sphere(radius=80.0, centre=(3.0, 5.0, -2.0), n_lat=40, n_lon=64):
    """(v, 3) vertices, (f, 4) quads (pole triangles repeat an index), (v, 2) uv: u = longitude."""
    lat = np.linspace(0, np.pi, n_lat + 1)
    lon = np.linspace(-np.pi, np.pi, n_lon + 1)   # a uv seam: last column duplicates the first
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    verts = np.column_stack([radius * np.sin(la).ravel() * np.sin(lo).ravel(),
                             radius * np.cos(la).ravel(),
                             radius * np.sin(la).ravel() * np.cos(lo).ravel()]) + centre
    uv = np.column_stack([(lo.ravel() + np.pi) / (2 * np.pi), 1 - la.ravel() / np.pi])
    idx = np.arange(verts.shape[0]).reshape(n_lat + 1, n_lon + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return verts, quads, uv


def _half_texture():
    """Left half (u < 0.5: angle < 0, the person's right) red, right half blue."""
    tex = np.zeros((64, 128, 3), np.uint8)
    tex[:, :64] = (220, 30, 30)
    tex[:, 64:] = (30, 30, 220)
    return tex


@pytest.fixture(scope="module")
def sphere_scan():
    v, q, uv = _uv_sphere()
    return mesh_to_cylindrical_scan(v, q, uv, _half_texture(), axis_xz=(3.0, -2.0),
                                    grid=ScanGrid(n_angles=256, height_step=1.0))


def test_sphere_resampled_onto_its_surface(sphere_scan):
    s = sphere_scan
    assert s.full_circle and s.shape[1] == 256
    inner = np.abs(s.heights - 5.0) < 70           # away from the poles
    assert s.valid[inner].all(), "holes in the middle band (wrap-around seam?)"
    p = s.points()[s.valid]
    err = np.abs(np.linalg.norm(p - [3.0, 5.0, -2.0], axis=1) - 80.0)
    # the mesh is a polyhedron: a triangle lies inside the sphere by at most the sagitta over
    # half the quad diagonal (latitude step pi/40, longitude step 2 pi/64)
    half_diag = 0.5 * np.hypot(np.pi / 40, 2 * np.pi / 64)
    sagitta = 80.0 * (1 - np.cos(half_diag))
    assert err.max() < 1.05 * sagitta
    assert np.median(err) < 0.7 * sagitta


def test_texture_follows_uv(sphere_scan):
    s = sphere_scan
    row = np.argmin(np.abs(s.heights - 5.0))
    a = s.angles
    red = s.texture[row, (a > -2.5) & (a < -0.5)]
    blue = s.texture[row, (a > 0.5) & (a < 2.5)]
    assert (red[:, 0] > 180).all() and (red[:, 2] < 70).all()
    assert (blue[:, 2] > 180).all() and (blue[:, 0] < 70).all()


def test_face_indexed_uv_matches_vertex_uv(sphere_scan):
    v, q, uv = _uv_sphere()
    # OBJ-style: uv stored once per face corner
    corner_uv = uv[q].reshape(-1, 2)
    face_uv = np.arange(len(corner_uv)).reshape(-1, 4)
    s2 = mesh_to_cylindrical_scan(v, q, corner_uv, _half_texture(), face_uv=face_uv,
                                  axis_xz=(3.0, -2.0), grid=ScanGrid(n_angles=256))
    assert np.array_equal(s2.valid, sphere_scan.valid)
    assert np.abs(s2.texture.astype(int) - sphere_scan.texture).max() <= 1


def test_outermost_surface_wins():
    v, q, uv = _uv_sphere(radius=80)
    vi, qi, _ = _uv_sphere(radius=50)
    s = mesh_to_cylindrical_scan(vi, qi, vertex_colors=np.full((len(vi), 3), 10.0),
                                 extra=[(v, q, np.full((len(v), 3), 250.0))], axis_xz=(3.0, -2.0))
    row = np.argmin(np.abs(s.heights - 5.0))
    assert np.allclose(s.radius[row], 80, atol=0.5)
    assert (s.texture[row] == 250).all()


def test_radius_at_and_mesh(sphere_scan):
    s = sphere_scan
    r = s.radius_at(np.array([0.1, -3.1, 3.1]), np.array([5.0, 20.0, -20.0]))
    expect = np.sqrt(80.0 ** 2 - np.array([0.0, 15.0, 25.0]) ** 2)
    assert np.abs(r - expect).max() < 0.5
    assert np.isnan(s.radius_at(np.array([0.0]), np.array([500.0])))[0]
    verts, quads, uv = s.to_mesh()
    assert len(verts) == s.valid.sum() and quads.max() < len(verts)
    assert uv.min() > 0 and uv.max() < 1


def test_cylindrical_coords_inverse(sphere_scan):
    s = sphere_scan
    p = s.points()[s.valid][::97]
    p = p[np.abs(p[:, 1] - 5.0) < 60]
    c = s.cylindrical_coords(p)
    r = s.radius_at(c[:, 0], c[:, 1])
    assert np.abs(r - c[:, 2]).max() < 0.5


def test_scanner_defects_deterministic_and_bounded(sphere_scan):
    s = sphere_scan
    cav = np.zeros(s.shape, bool)
    cav[60:70, 100:120] = True
    s.cavity = cav
    a = simulate_scanner(s, seed=5)
    b = simulate_scanner(s, seed=5)
    c = simulate_scanner(s, seed=6)
    assert np.array_equal(a.radius, b.radius, equal_nan=True)
    assert np.array_equal(a.texture, b.texture)
    assert not np.array_equal(a.radius, c.radius, equal_nan=True)
    both = a.valid & s.valid
    noise = (a.radius - s.radius)[both & ~cav]
    # 0.2 mm per sample + 0.08 mm per stripe; spikes excluded by a robust estimate
    sigma = 1.4826 * np.median(np.abs(noise - np.median(noise)))
    assert 0.12 < sigma < 0.35
    assert a.valid[cav].mean() < 0.35            # most cavity samples lost
    assert a.valid[~cav & s.valid].mean() > 0.9  # but not the rest of the face
    assert a.meta["defects_seed"] == 5


def test_grazing_dropouts():
    """The top of the sphere is seen at grazing incidence by horizontal rays: lost."""
    v, q, uv = _uv_sphere()
    s = mesh_to_cylindrical_scan(v, q, vertex_colors=np.full((len(v), 3), 200.0),
                                 axis_xz=(3.0, -2.0))
    n = simulate_scanner(s, seed=0)
    top = s.heights > 5.0 + 80 * 0.985
    mid = np.abs(s.heights - 5.0) < 40
    assert n.valid[top].mean() < 0.2 and n.valid[mid].mean() > 0.95


# --------------------------------------------------------------------------------------- files
def test_npz_round_trip_is_exact_and_deterministic(sphere_scan, tmp_path):
    noisy = simulate_scanner(sphere_scan, seed=1)
    p1 = save_scan(noisy, tmp_path / "a.scan.npz")
    p2 = save_scan(noisy, tmp_path / "b.scan.npz")
    assert p1.read_bytes() == p2.read_bytes()
    back = load_scan(p1)
    assert np.array_equal(back.radius, noisy.radius, equal_nan=True)
    assert np.array_equal(back.texture, noisy.texture)
    for f in ("angle0", "angle_step", "height0", "height_step", "axis_x", "axis_z"):
        assert getattr(back, f) == getattr(noisy, f)
    assert back.meta["defects_seed"] == 1


def test_folder_round_trip(sphere_scan, tmp_path):
    noisy = simulate_scanner(sphere_scan, seed=2)
    out = save_scan(noisy, tmp_path / "scan_folder")
    assert {p.name for p in out.iterdir()} == {"scan.json", "range.png", "texture.png"}
    back = load_scan(out)
    assert np.array_equal(back.valid, noisy.valid)
    assert np.nanmax(np.abs(back.radius - noisy.radius)) <= 0.006
    assert np.array_equal(back.texture, noisy.texture)
    save_scan(noisy, out)  # replacing an existing scan folder is fine


def test_scan_file_errors(sphere_scan, tmp_path):
    p = save_scan(sphere_scan, tmp_path / "s.npz")
    data = p.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFileError, match="cut.npz"):
        load_scan(tmp_path / "cut.npz")
    np.savez(tmp_path / "foreign.npz", neutral=np.zeros((3, 3)))
    with pytest.raises(InputFileError, match="field 'header'"):
        load_scan(tmp_path / "foreign.npz")
    with pytest.raises(InputFileError, match="no such file"):
        load_scan(tmp_path / "missing.npz")
    hdr = {"format": "viseme-studio-cylindrical-scan", "version": 1, "angle0": 0.0,
           "angle_step": 0.01, "height0": 0.0, "height_step": 1.0, "axis_x": 0.0, "axis_z": 0.0}
    np.savez(tmp_path / "badtex.npz", radius=np.ones((4, 5), np.float32),
             texture=np.zeros((4, 4, 3), np.uint8), header=np.array(json.dumps(hdr)))
    with pytest.raises(InputFileError, match="field 'texture'"):
        load_scan(tmp_path / "badtex.npz")
    np.savez(tmp_path / "badstep.npz", radius=np.ones((4, 5), np.float32),
             texture=np.zeros((4, 5, 3), np.uint8),
             header=np.array(json.dumps({**hdr, "height_step": -1})))
    with pytest.raises(InputFileError, match="field 'height_step'"):
        load_scan(tmp_path / "badstep.npz")
    np.savez(tmp_path / "v9.npz", radius=np.ones((4, 5), np.float32),
             texture=np.zeros((4, 5, 3), np.uint8), header=np.array(json.dumps({**hdr, "version": 9})))
    with pytest.raises(InputFileError, match="unsupported version 9"):
        load_scan(tmp_path / "v9.npz")


def test_scan_folder_errors(sphere_scan, tmp_path):
    out = save_scan(sphere_scan, tmp_path / "f")
    (out / "range.png").unlink()
    with pytest.raises(InputFileError, match="range.png: missing"):
        load_scan(out)
    (out / "scan.json").write_text("{\n  \"format\": \n")
    with pytest.raises(InputFileError, match=r"scan.json:\d+: invalid JSON"):
        load_scan(out)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "data.csv").write_text("1,2")
    with pytest.raises(InputFileError, match="scan.json: missing"):
        load_scan(tmp_path / "other")
    with pytest.raises(InputFileError, match="not a scan folder"):
        save_scan(sphere_scan, tmp_path / "other")


def test_scan_dataclass_checks():
    with pytest.raises(ValueError):
        CylindricalScan(np.zeros((3, 4)), np.zeros((3, 5, 3)), 0, 0.1, 0, 1)


# --------------------------------------------------------------------------------------- a person
@pytest.fixture(scope="module")
def head_scan(template):
    from app.model.remesh.scan import simulate_neutral_scan

    return simulate_neutral_scan(template, seed=11)


def _posed_cyl(scan, template, idx):
    pose = np.asarray(scan.meta["head_to_scanner"])
    p = template.vertices[idx] @ pose[:3, :3].T + pose[:3, 3]
    return scan.cylindrical_coords(p)


def test_neutral_scan_lies_on_the_face(head_scan, template):
    s = head_scan
    assert s.shape[1] == 512 and s.full_circle
    pose = np.asarray(s.meta["head_to_scanner"])
    assert not np.allclose(pose, np.eye(4)), "the person sits slightly off-axis"
    face = np.setdiff1d(template.regions["face"], template.regions["cavities"])
    c = _posed_cyl(s, template, face)
    r = s.radius_at(c[:, 0], c[:, 1])
    ok = np.isfinite(r)
    assert ok.mean() > 0.85
    err = np.abs(r[ok] - c[ok, 2])
    assert np.median(err) < 0.5 and np.percentile(err, 90) < 1.5


def test_neutral_scan_drops_cavities_and_shows_pupils(head_scan, template):
    s = head_scan
    assert s.cavity is not None and s.cavity.sum() > 50
    assert s.valid[s.cavity].mean() < 0.35
    for fp in ("3.5", "3.6"):
        c = _posed_cyl(s, template, [template.feature_points[fp]])[0]
        j = int(round((c[0] - s.angle0) / s.angle_step)) % s.shape[1]
        i = int(round((s.height0 - c[1]) / s.height_step))
        patch = s.texture[i - 2:i + 3, j - 2:j + 3].astype(float) @ [0.299, 0.587, 0.114]
        cheek = s.texture[i + 25, j].astype(float) @ [0.299, 0.587, 0.114]
        assert patch.min() < 0.5 * cheek, f"pupil {fp} not dark in the scan texture"


def test_neutral_scan_deterministic(head_scan, template, tmp_path):
    from app.model.remesh.scan import simulate_neutral_scan

    again = simulate_neutral_scan(template, seed=11)
    assert save_scan(again, tmp_path / "a.npz").read_bytes() == \
        save_scan(head_scan, tmp_path / "b.npz").read_bytes()
    other = simulate_neutral_scan(template, seed=12)
    assert not np.array_equal(other.radius, head_scan.radius, equal_nan=True)


def test_real_mesh_with_face_indexed_uv_ict(ict_dir):
    """The ICT Face Model (real, artist-made; quads and -1-marked triangles, OBJ-style uv)."""
    d = np.load(ict_dir / "ict_face_model_light.npz")
    v = d["neutral"].astype(np.float64) * 10.0           # cm -> mm
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[..., 0] = np.arange(64)[None, :] * 4              # red encodes u
    s = mesh_to_cylindrical_scan(v, d["faces"], d["uv"], tex, face_uv=d["face_uv_idx"],
                                 source="ICT neutral")
    lm = d["landmarks_multipie68"]
    c = s.cylindrical_coords(v[lm])
    r = s.radius_at(c[:, 0], c[:, 1])
    front = np.abs(c[:, 0]) < 1.0                         # landmarks facing the scanner
    assert np.isfinite(r[front]).all()
    assert np.median(np.abs(r[front] - c[front, 2])) < 0.3
    assert s.coverage() > 0.8
    # the texture comes through the per-corner uv: red grows with u across the face island
    row = int(round((s.height0 - v[lm[30], 1]) / s.height_step))
    red = s.texture[row, :, 0].astype(float)
    assert red.std() > 10
