"""Template files: exact round trip, deterministic regeneration of the built-in file, atomic
saves, and clear errors for missing, truncated, foreign and inconsistent files."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from app.errors import InputFileError
from app.io import template_io
from app.io.template_io import (
    builtin_template_path,
    load_builtin_template,
    load_template,
    save_template,
    template_to_arrays,
)
from app.model.head.generate import build_generic_head

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def small():
    return build_generic_head(texture_size=32)


def _same(a, b):
    aa, bb = template_to_arrays(a), template_to_arrays(b)
    assert aa.keys() == bb.keys()
    for k in aa:
        np.testing.assert_array_equal(aa[k], bb[k], err_msg=k)
        assert aa[k].dtype == bb[k].dtype, k


def test_round_trip_is_exact(small, tmp_path):
    p = tmp_path / "head.npz"
    save_template(small, p)
    back = load_template(p)
    _same(small, back)
    assert back.feature_points == small.feature_points
    assert back.parts["tongue"].follows == "jaw" and back.parts["tongue"].color == small.parts["tongue"].color
    assert back.parts["eyelashes_l"].opacity == small.parts["eyelashes_l"].opacity < 1.0
    save_template(back, tmp_path / "again.npz")
    assert (tmp_path / "again.npz").read_bytes() == p.read_bytes()


def _same_within_rounding(new: Path, committed: Path) -> None:
    """The regenerated file holds the committed file's arrays: the same names, dtypes, shapes
    and integer data, and floats equal to within rounding. Not the same bytes: OpenBLAS picks
    its kernels per CPU, so sums of products differ in their last bits from machine to machine
    (and a texture channel computed from them may land one step away)."""
    stale = "resources/template/generic_head.npz is stale: run python scripts/build_template.py"
    with np.load(new, allow_pickle=False) as a, np.load(committed, allow_pickle=False) as b:
        assert sorted(a.files) == sorted(b.files), stale
        for k in a.files:
            x, y = a[k], b[k]
            assert x.dtype == y.dtype and x.shape == y.shape, (k, stale)
            if x.dtype.kind == "f":
                np.testing.assert_allclose(x, y, rtol=1e-7, atol=1e-6, err_msg=f"{k}: {stale}")
            elif x.dtype == np.uint8 and x.ndim == 3:          # texture: one step at most,
                d = np.abs(x.astype(int) - y.astype(int))       # on few pixels
                assert d.max() <= 1 and np.count_nonzero(d) <= 1e-3 * d.size, (k, stale)
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"{k}: {stale}")


def test_builtin_regenerates_identically(tmp_path):
    out = tmp_path / "generic_head.npz"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_template.py"), "--out",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    _same_within_rounding(out, builtin_template_path())
    assert out.stat().st_size < 2_000_000
    t = load_builtin_template()
    assert t is load_builtin_template()   # cached
    assert t.source.startswith("headgen")


def test_save_is_atomic(small, tmp_path, monkeypatch):
    p = tmp_path / "head.npz"
    save_template(small, p)
    before = p.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(template_io.np.lib.format, "write_array", boom)
    with pytest.raises(OSError):
        save_template(small, p)
    assert p.read_bytes() == before
    assert [x.name for x in tmp_path.iterdir()] == ["head.npz"]   # no temp file left


def test_killed_during_save_leaves_the_old_file(small, tmp_path):
    """A process killed in the middle of writing never replaces the previous file."""
    p = tmp_path / "head.npz"
    save_template(small, p)
    before = p.read_bytes()
    code = f"""
import os, sys
sys.path.insert(0, {str(REPO)!r})
from app.io import template_io
from app.io.template_io import load_template, save_template
t = load_template({str(p)!r})
real = template_io.np.lib.format.write_array
n = [0]
def slow(*a, **k):
    n[0] += 1
    if n[0] == 5:
        os.kill(os.getpid(), 9)
    return real(*a, **k)
template_io.np.lib.format.write_array = slow
save_template(t, {str(p)!r})
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert r.returncode != 0
    assert p.read_bytes() == before
    load_template(p)


def _expect(path, *words, field=None):
    with pytest.raises(InputFileError) as err:
        load_template(path)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg
    if field is not None:
        assert err.value.field == field
    return err.value


def test_bad_files(small, tmp_path):
    _expect(tmp_path / "nope.npz", "no such file")
    _expect(tmp_path, "folder")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    _expect(empty, "empty")
    text = tmp_path / "notes.npz"
    text.write_text("hello\n")
    _expect(text, "not an .npz")
    good = tmp_path / "good.npz"
    save_template(small, good)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    _expect(cut, "truncated")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    _expect(other, "not a Viseme Studio template")


def _rewrite(src: Path, dst: Path, edit):
    """Copy the npz at src to dst with ``edit(dict of arrays)`` applied."""
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    with zipfile.ZipFile(dst, "w") as zf:
        for k, a in arrays.items():
            with zf.open(k + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asarray(a), allow_pickle=False)


def test_inconsistent_files_name_the_field(small, tmp_path):
    good = tmp_path / "good.npz"
    save_template(small, good)

    def meta(arrays, **changes):
        m = json.loads(str(arrays["metadata"][()]))
        m.update(changes)
        arrays["metadata"] = np.array(json.dumps(m))

    cases = [
        (lambda a: meta(a, format="something-else"), "metadata.format"),
        (lambda a: meta(a, format_version=99), "metadata.format_version"),
        (lambda a: meta(a, units="cm"), "metadata.units"),
        (lambda a: a.pop("uv"), "uv"),
        (lambda a: a.__setitem__("faces", a["faces"] + 10_000), "faces"),
        (lambda a: a.__setitem__("jaw__weights", a["jaw__weights"][:-3]), "jaw.weights"),
        (lambda a: a.pop("part__tongue__faces"), "parts.tongue.faces"),
        (lambda a: meta(a, feature_points={"9.3": 10**7}), "feature_points.9.3"),
        (lambda a: meta(a, parts={**json.loads(str(a["metadata"][()]))["parts"],
                                  "tongue": {"color": [1, 0, 0], "opacity": 0}}),
         "parts.tongue.opacity"),
        (lambda a: a.__setitem__("vertices", np.full_like(a["vertices"], np.nan)), "vertices"),
    ]
    for i, (edit, field) in enumerate(cases):
        p = tmp_path / f"bad{i}.npz"
        _rewrite(good, p, edit)
        _expect(p, field=field)
    p = tmp_path / "badjson.npz"
    _rewrite(good, p, lambda a: a.__setitem__("metadata", np.array("{not json")))
    _expect(p, "JSON", field="metadata")


def test_cached_builtin_template_is_read_only():
    """The built-in template is one shared object: in-place edits must fail loudly."""
    import pytest

    from app.io.template_io import load_builtin_template

    t = load_builtin_template()
    with pytest.raises(ValueError, match="read-only"):
        t.vertices[0, 0] = 1.0
    part = next(iter(t.parts.values()))
    with pytest.raises(ValueError, match="read-only"):
        part.vertices[0, 0] = 1.0
    assert load_builtin_template() is t


def test_part_shown_flag_round_trips(small, tmp_path):
    """A part a viewer starts hidden (``Part.shown``) keeps that through save and load; files of
    templates showing every part do not carry the key (the built-in file stays as it was)."""
    import dataclasses

    parts = dict(small.parts)
    parts["eyelashes_l"] = dataclasses.replace(parts["eyelashes_l"], shown=False)
    t = dataclasses.replace(small, parts=parts)
    p = tmp_path / "hidden.npz"
    save_template(t, p)
    back = load_template(p)
    assert back.parts["eyelashes_l"].shown is False
    assert back.parts["eyelashes_r"].shown is True
    save_template(small, tmp_path / "plain.npz")
    with np.load(tmp_path / "plain.npz", allow_pickle=False) as z:
        assert '"shown"' not in str(z["metadata"][()])
