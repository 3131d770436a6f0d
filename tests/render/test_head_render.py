"""Off-screen rendering of the template and the render-template command."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from app.cli import main
from app.io.template_io import load_builtin_template, save_template


def _img(p):
    return np.asarray(Image.open(p).convert("RGB")).astype(float)


def _head_fraction(img):
    bg = img[2, 2]
    return float(np.mean(np.abs(img - bg).sum(axis=2) > 30))


@pytest.fixture(scope="module")
def head():
    return load_builtin_template()


def test_render_views_and_jaw(head, tmp_path):
    from app.render.head import render_template_png

    paths = render_template_png(head, tmp_path / "h.png", size=(320, 320))
    assert [p.name for p in paths] == ["h_front.png", "h_three_quarter.png"]
    front, tq = _img(paths[0]), _img(paths[1])
    for im in (front, tq):
        assert im.shape == (320, 320, 3)
        assert 0.12 < _head_fraction(im) < 0.7
    # the front view is mirror-symmetric, the three-quarter view is not
    sym = lambda im: np.abs(im - im[:, ::-1]).mean()  # noqa: E731
    assert sym(front) < 0.5 * sym(tq)
    opened = render_template_png(head, tmp_path / "o.png", views=("front",), jaw_angle=0.3,
                                 size=(320, 320))[0]
    assert opened == tmp_path / "o.png"
    diff = np.abs(_img(opened) - front).sum(axis=2) > 40
    rows = np.where(diff.any(axis=1))[0]
    assert diff.mean() > 0.005
    assert rows.min() > 320 * 0.45, "opening the jaw must change only the lower face"


def test_head_actor_toggles_and_update(head):
    import pyvista as pv

    from app.render.head import HeadActor, set_view

    pl = pv.Plotter(off_screen=True, window_size=[200, 200])
    try:
        a = HeadActor(pl, head, feature_points=True, labels=True, wireframe=True)
        set_view(pl, head, "side")
        a.set_texture(False)
        a.set_wireframe(False)
        a.set_part_visible("tongue", False)
        a.set_feature_points(False)
        moved = head.vertices + [0.0, 5.0, 0.0]
        a.update(moved)
        np.testing.assert_allclose(a.skin.points, moved)
        a.update(jaw_angle=0.2)
        assert not np.allclose(a.part_meshes["lower_teeth"].points, head.parts["lower_teeth"].vertices)
        np.testing.assert_allclose(a.part_meshes["upper_teeth"].points, head.parts["upper_teeth"].vertices)
        with pytest.raises(ValueError):
            set_view(pl, head, "sideways")
    finally:
        pl.close()


def test_cli_render_template(tmp_path, capsys, head):
    rc = main(["render-template", "--out", str(tmp_path / "head.png"), "--jaw-open", "12",
               "--size", "240", "240"])
    assert rc == 0
    out = capsys.readouterr().out.split()
    assert out == [str(tmp_path / "head_front.png"), str(tmp_path / "head_three_quarter.png")]
    assert all(_img(p).std() > 15 for p in out)
    f = tmp_path / "copy.npz"
    save_template(head, f)
    assert main(["render-template", "--out", str(tmp_path / "c.png"), "--template", str(f),
                 "--views", "side", "--size", "200", "200"]) == 0


@pytest.mark.parametrize("content", [None, b"", b"plain text", b"PK\x03\x04 truncated"])
def test_cli_bad_template_one_line_exit_2(tmp_path, content):
    f = tmp_path / "bad.npz"
    if content is not None:
        f.write_bytes(content)
    r = subprocess.run([sys.executable, "-m", "app.cli", "render-template", "--out",
                        str(tmp_path / "x.png"), "--template", str(f)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(f) in lines[0] and lines[0].startswith("viseme-studio: error:")
    assert not (tmp_path / "x_front.png").exists()


def test_cli_bad_options(tmp_path, capsys):
    assert main(["render-template", "--out", str(tmp_path / "x.png"), "--views", "nope"]) == 2
    assert main(["render-template", "--out", str(tmp_path / "x.png"), "--jaw-open", "120"]) == 2
    err = capsys.readouterr().err
    assert "--views" in err and "--jaw-open" in err
