"""The guarded readers (app/guarded.py): special files, size, nesting and number limits, checked
.npz headers; and one-line errors (app/errors.py)."""

from __future__ import annotations

import io
import os
import threading
import time
import zipfile

import numpy as np
import pytest

from app.errors import InputFileError, UserError
from app.guarded import NpzReader, parse_json, read_json, read_regular_bytes


def _raises_fast(fn, match: str, seconds: float = 5.0):
    """``fn()`` raises InputFileError matching ``match`` within ``seconds`` (never blocks)."""
    out: dict = {}

    def run():
        try:
            fn()
        except BaseException as err:  # noqa: BLE001 - reported below
            out["err"] = err

    t = threading.Thread(target=run, daemon=True)
    t0 = time.monotonic()
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"blocked for more than {seconds} s"
    assert isinstance(out.get("err"), InputFileError), out.get("err")
    assert match in str(out["err"]), str(out["err"])
    return time.monotonic() - t0


def test_fifo_device_folder_and_loops_are_refused_at_once(tmp_path):
    fifo = tmp_path / "camera.json"
    os.mkfifo(fifo)
    _raises_fast(lambda: read_json(fifo), "named pipe (FIFO)")
    zero = tmp_path / "project.json"
    zero.symlink_to("/dev/zero")
    _raises_fast(lambda: read_regular_bytes(zero), "a device")
    _raises_fast(lambda: read_json(tmp_path), "a folder")
    loop = tmp_path / "loop.json"
    loop.symlink_to(loop.name)
    _raises_fast(lambda: read_json(loop), "cannot be read")
    _raises_fast(lambda: read_json(tmp_path / "nope.json", missing="no such thing"),
                 "no such thing")


def test_size_limit(tmp_path):
    p = tmp_path / "big.txt"
    p.write_bytes(b"x" * 2000)
    with pytest.raises(InputFileError, match="too large"):
        read_regular_bytes(p, max_bytes=1000)


@pytest.mark.parametrize("text, problem", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("[" * 70 + "]" * 70, "nested more than 64"),
    ('{"n": ' + "1" * 5000 + "}", "an integer of 5000 digits"),
    ('{"n": ' + "9" * 20 + "}", "an integer of 20 digits"),
    ('{"n": 1e999}', "overflows to infinity"),
    ('{"n": NaN}', "NaN is not valid JSON"),
    ('{"n": -Infinity}', "-Infinity is not valid JSON"),
    ("", "empty"),
    ('{"a": 1', "invalid JSON"),
])
def test_json_limits(tmp_path, text, problem):
    with pytest.raises(InputFileError, match=problem) as err:
        parse_json(text.encode(), tmp_path / "x.json")
    assert "\n" not in str(err.value)


def test_json_within_limits():
    assert parse_json(b'{"a": [1, 2.5, -3], "b": 9223372036854775807}', "x") == {
        "a": [1, 2.5, -3], "b": 2**63 - 1}


def _npz(path, members: dict[str, bytes]):
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    return path


def _npy(arr, allow_pickle=False) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def _forged(shape_text: str) -> bytes:
    """An .npy of 4 float64 whose header declares ``shape_text``."""
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': " + shape_text + ", }"
    header += " " * ((-(10 + len(header) + 1)) % 64) + "\n"
    return (b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode()
            + np.zeros(4).tobytes())


@pytest.mark.parametrize("member, problem", [
    (_npy(np.array([{"a": 1}], dtype=object), allow_pickle=True), "Python objects"),
    (_npy(np.zeros(2, dtype=[("a", "<f8")])), "structured dtype"),
    (_forged("(1099511627776,)"), "declares 1099511627776 elements"),
    (_forged("(5,)"), "truncated or damaged"),
    (_forged("(-4,)"), "invalid shape"),
    (b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f8'", "damaged array data"),
    (b"\x93NUMPY\x01\x00\x20\x00{'descr': '<f8', 'fortran_order\n", "damaged array data"),
])
def test_npz_headers_checked_before_allocation(tmp_path, member, problem):
    p = _npz(tmp_path / "a.npz", {"radius.npy": member})
    with NpzReader(p) as z, pytest.raises(InputFileError, match=problem) as err:
        z.get("radius")
    assert "field 'radius'" in str(err.value)


def test_npz_decoder_errors_name_the_array(tmp_path):
    p = _npz(tmp_path / "a.npz", {"vertices.npy": _npy(np.arange(5000.0))})
    raw = bytearray(p.read_bytes())
    raw[200] ^= 0xFF  # inside the deflated data
    p.write_bytes(bytes(raw))
    with NpzReader(p) as z, pytest.raises(InputFileError, match="field 'vertices': damaged"):
        z.get("vertices")
    p.write_bytes(bytes(raw[:150]))
    with pytest.raises(InputFileError, match="truncated or damaged .npz"):
        NpzReader(p)


def test_npz_checks_and_round_trip(tmp_path):
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    p = _npz(tmp_path / "a.npz", {"a.npy": _npy(a), "f.npy": _npy(np.asfortranarray(a)),
                                  "n.npy": _npy(np.array([1.0, np.nan]))})
    with NpzReader(p) as z:
        assert z.files == ["a", "f", "n"] and "a" in z
        assert np.array_equal(z["a"], a) and np.array_equal(z["f"], a)
        assert z.header("a") == (np.dtype("<f4"), (3, 4))
        with pytest.raises(InputFileError, match="dtype float32 where int"):
            z.get("a", kinds="iu")
        with pytest.raises(InputFileError, match=r"shape \(3, 4\) where \(n, 3\)"):
            z.get("a", shape=(None, 3))
        with pytest.raises(InputFileError, match="NaN"):
            z.get("n", finite=True)
        with pytest.raises(InputFileError, match="missing array"):
            z.get("zz")
    (tmp_path / "b.npy").write_bytes(_npy(a))
    with pytest.raises(InputFileError, match="single .npy"):
        NpzReader(tmp_path / "b.npy")


def test_errors_are_one_line_and_bounded():
    err = InputFileError("tier\nname.TextGrid", "tier 'a\nb' is a point tier\r\x1b[2J")
    assert "\n" not in str(err) and "\r" not in str(err) and "\\n" in str(err)
    assert "\n" not in str(UserError("two\nlines"))
    assert len(str(InputFileError("f", "x" * 100_000))) < 500
