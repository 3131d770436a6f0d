"""Hostile scans, template files, ICT models, libraries and audio: one clear error each (cases
found by benchmarks/fuzz_readers.py, reduced to minimal inputs)."""

from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np
import pytest

from app.errors import InputFileError


# ------------------------------------------------------------------------------ scans
def _scan():
    from app.model.remesh.scan import CylindricalScan

    rng = np.random.default_rng(1)
    return CylindricalScan(radius=rng.uniform(60, 110, (8, 10)).astype(np.float32),
                           texture=rng.integers(0, 255, (8, 10, 3), np.uint8), angle0=-1.0,
                           angle_step=0.1, height0=120.0, height_step=1.0)


@pytest.mark.parametrize("field, value", [("axis_x", 1e308), ("height0", -1e308),
                                          ("angle_step", 1e-400 or 0.0), ("height_step", 1e9),
                                          ("axis_z", -1e7), ("width", 0.5)])
def test_scan_grid_bounds(tmp_path, field, value):
    from app.io.scans.cylindrical import load_scan, save_scan

    folder = save_scan(_scan(), tmp_path / "s")
    d = json.loads((folder / "scan.json").read_text())
    d[field] = value
    (folder / "scan.json").write_text(json.dumps(d))
    with pytest.raises(InputFileError, match=f"field '{field}'"):
        load_scan(folder)


def test_scan_without_range_data_and_huge_radius(tmp_path):
    from app.io.scans.cylindrical import load_scan, save_scan

    s = _scan()
    s.radius[:] = np.nan
    path = save_scan(s, tmp_path / "empty.scan.npz")
    with pytest.raises(InputFileError, match="no range data at all"):
        load_scan(path)
    s.radius[:] = 1e30
    path = save_scan(s, tmp_path / "far.scan.npz")
    with pytest.raises(InputFileError, match="field 'radius'"):
        load_scan(path)


def test_scan_npz_header_json_limits(tmp_path):
    from app.capture.recording import write_npz_deterministic
    from app.io.scans.cylindrical import load_scan

    s = _scan()
    header = '{"format": "viseme-studio-cylindrical-scan", "version": ' + "1" * 5000 + "}"
    p = tmp_path / "h.npz"
    write_npz_deterministic(p, {"radius": s.radius, "texture": s.texture,
                                "header": np.array(header)})
    with pytest.raises(InputFileError, match="field 'header'.*digits"):
        load_scan(p)


# ------------------------------------------------------------------------------ templates
def _template_members(template_path) -> dict[str, bytes]:
    with zipfile.ZipFile(template_path) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def _npy(arr, allow_pickle=False) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def _with(tmp_path, members, **replace) -> str:
    m = dict(members)
    for k, v in replace.items():
        m[f"{k}.npy"] = v
    p = tmp_path / "t.npz"
    with zipfile.ZipFile(p, "w") as zf:
        for k, v in m.items():
            zf.writestr(k, v)
    return p


@pytest.fixture(scope="module")
def template_members():
    from app.io.template_io import builtin_template_path

    return _template_members(builtin_template_path())


def _arr(members, name):
    return np.load(io.BytesIO(members[f"{name}.npy"]), allow_pickle=False)


@pytest.mark.parametrize("name, make, problem", [
    ("faces", lambda a: a.astype(np.float64), "int"),
    ("vertices", lambda a: a * 1e300, "coordinates must lie within"),
    ("vertices", lambda a: np.full(a.shape, "x"), "float"),
    ("vertices", lambda a: np.array(1.0), "shape"),
    ("vertices", lambda a: np.zeros(3, dtype=[("a", "<f8")]), "structured"),
    ("metadata", lambda a: np.array(["{}", "{}"]), "one JSON string"),
    ("part__tongue__vertices", lambda a: a * 1e6, "coordinates"),
    ("jaw__weights", lambda a: a * np.nan, "NaN"),
    ("region__lips", lambda a: a.astype(np.float64) + 0.5, "int"),
])
def test_template_array_checks(tmp_path, template_members, name, make, problem):
    from app.io.template_io import load_template

    p = _with(tmp_path, template_members, **{name: _npy(make(_arr(template_members, name)))})
    with pytest.raises(InputFileError, match=problem) as err:
        load_template(p)
    assert "\n" not in str(err.value)


def test_template_texture_must_be_rgb_bytes(tmp_path, template_members):
    from app.io.template_io import load_template

    meta = json.loads(str(_arr(template_members, "metadata")))
    meta["has_texture"] = True
    base = {"metadata": _npy(np.array(json.dumps(meta)))}
    for tex, problem in ((np.full((4, 4, 3), np.nan), "dtype float64"),
                         (np.full((4, 4, 3), "a"), "dtype"),
                         (np.zeros((4, 4), np.uint8), "axes")):
        p = _with(tmp_path, template_members, texture=_npy(tex), **base)
        with pytest.raises(InputFileError, match="field 'texture'") as err:
            load_template(p)
        assert problem in str(err.value), str(err.value)


def test_template_forged_header_and_pickle(tmp_path, template_members):
    from app.io.template_io import load_template

    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1099511627776, 3), }"
    header += " " * ((-(10 + len(header) + 1)) % 64) + "\n"
    forged = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()
    p = _with(tmp_path, template_members, vertices=forged + b"\0" * 64)
    with pytest.raises(InputFileError, match="field 'vertices'.*declares 3298534883328"):
        load_template(p)
    p = _with(tmp_path, template_members,
              faces=_npy(np.array([{"x": 1}], dtype=object), allow_pickle=True))
    with pytest.raises(InputFileError, match="field 'faces'.*pickle"):
        load_template(p)
    p = _with(tmp_path, template_members, uv=_npy(np.zeros((3000, 2)))[:90])
    with pytest.raises(InputFileError, match="field 'uv'"):
        load_template(p)


# ------------------------------------------------------------------------------ ICT model
def test_ict_model_checks(tmp_path, ict_dir):
    from app.io.ict import load_ict_template

    with np.load(ict_dir / "ict_face_model_light.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("identity")}

    def load_with(**changes):
        p = tmp_path / "ict.npz"
        np.savez(p, **{**arrays, **changes})
        return lambda: load_ict_template(p)

    cases = [({"neutral": arrays["neutral"].astype(np.float64) * 1e18}, "field 'neutral'"),
             ({"neutral": arrays["neutral"] * np.nan}, "field 'neutral'"),
             ({"faces": arrays["faces"][:0]}, "field 'faces'"),
             ({"face_uv_idx": arrays["face_uv_idx"] + 10 ** 6}, "field 'face_uv_idx'"),
             ({"expression_names": np.array("jawOpen")}, "field 'expression_names'"),
             ({"expression_deltas": arrays["expression_deltas"] * np.nan},
              "field 'expression_deltas'"),
             ({"landmarks_multipie68": arrays["landmarks_multipie68"].astype(float)},
              "field 'landmarks_multipie68'")]
    for change, problem in cases:
        with pytest.raises(InputFileError, match=problem):
            load_with(**change)()


# ------------------------------------------------------------------------------ library
@pytest.fixture(scope="module")
def library_doc():
    from app.io.library_io import build_default_library, library_to_json

    return json.loads(json.dumps(library_to_json(build_default_library(small=True))))


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["persons"][0]["texture"].update(redness=None), r"persons\[0\]\.texture\.redness"),
    (lambda d: d["persons"][0]["texture"].update(moles="a\nb"), r"persons\[0\]\.texture\.moles"),
    (lambda d: d["persons"][0]["texture"].update(seed=[0.5]), r"persons\[0\]\.texture\.seed"),
    (lambda d: d["persons"][0]["texture"].pop("tone"), r"persons\[0\]\.texture\.tone"),
    (lambda d: d["persons"][0]["style"].update(rounding=50753.1), r"persons\[0\]\.style\.round"),
    (lambda d: d["persons"][0]["style"].update(speed="fast"), r"persons\[0\]\.style\.speed"),
    (lambda d: d["persons"][0].update(roundness=1e300), r"persons\[0\]\.roundness"),
    (lambda d: d["persons"][0]["bumps"].__setitem__(0, [0.5, 1, 10, 0]), r"persons\[0\]\.bumps"),
    (lambda d: d["persons"][0]["bumps"].__setitem__(0, [3, 1, 0, 0]), r"persons\[0\]\.bumps"),
    (lambda d: d["persons"][1].update(id=d["persons"][0]["id"]), r"persons\[1\]\.id"),
    (lambda d: d.update(seed=-1), "field 'seed'"),
    (lambda d: d.update(texture_size=[0, 5]), "field 'texture_size'"),
    (lambda d: d.update(small="yes"), "field 'small'"),
    (lambda d: d["sentences"][0]["phones"][0].__setitem__(2, 1e300), r"sentences\[0\]\.phones"),
])
def test_library_fields(tmp_path, template, library_doc, edit, field):
    from app.io.library_io import load_library

    doc = json.loads(json.dumps(library_doc))
    if doc["persons"][0]["bumps"] == []:
        doc["persons"][0]["bumps"] = [[3, 1.0, 18.0, 0.0]]
    edit(doc)
    (tmp_path / "library.json").write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match=field) as err:
        load_library(tmp_path, template=template, check=False)
    assert "\n" not in str(err.value)


def test_library_parsing_limits(tmp_path, template):
    from app.io.library_io import load_library

    for text, problem in (("[" * 100_000, "nested"), ('{"seed": ' + "1" * 5000 + "}", "digits")):
        (tmp_path / "library.json").write_text(text)
        with pytest.raises(InputFileError, match=problem):
            load_library(tmp_path, template=template)
    (tmp_path / "library.json").unlink()
    os.mkfifo(tmp_path / "library.json")
    with pytest.raises(InputFileError, match="named pipe"):
        load_library(tmp_path, template=template)


# ------------------------------------------------------------------------------ audio
def _wav(tmp_path, rate_in_header: int | None = None, samples=None, subtype="PCM_16"):
    import soundfile as sf

    x = samples if samples is not None else 0.3 * np.sin(np.arange(9600) / 5.0)
    p = tmp_path / "a.wav"
    sf.write(p, x, 16000, subtype=subtype)
    if rate_in_header is not None:
        raw = bytearray(p.read_bytes())
        raw[24:28] = rate_in_header.to_bytes(4, "little")
        p.write_bytes(bytes(raw))
    return p


@pytest.mark.parametrize("rate", [2, 64, 2 ** 31 - 1])
def test_audio_header_rates(tmp_path, rate):
    from app.io.audio import read_audio

    with pytest.raises(InputFileError, match="sample rate"):
        read_audio(_wav(tmp_path, rate))


def test_audio_nan_samples(tmp_path):
    from app.io.audio import read_audio

    x = 0.3 * np.sin(np.arange(9600) / 5.0)
    x[100] = np.nan
    with pytest.raises(InputFileError, match="NaN"):
        read_audio(_wav(tmp_path, samples=x, subtype="FLOAT"))
    assert read_audio(_wav(tmp_path)).duration == pytest.approx(0.6)


def test_ict_expressions_checks(tmp_path, ict_dir):
    from app.io.ict import load_ict_expressions

    with np.load(ict_dir / "ict_face_model_light.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in ("faces", "expression_names", "expression_deltas")}
    p = tmp_path / "ict.npz"
    for change, field in (({"expression_deltas": arrays["expression_deltas"] * np.nan},
                           "expression_deltas"),
                          ({"expression_names": np.array("jawOpen")}, "expression_names"),
                          ({"faces": arrays["faces"].astype(float)}, "faces")):
        np.savez(p, **{**arrays, **change})
        with pytest.raises(InputFileError, match=f"field '{field}'"):
            load_ict_expressions(p)
