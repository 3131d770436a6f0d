"""A checked reader of C3D motion-capture files (the 3D points and their parameters).

ezc3d, which writes our C3D files, crashes (SIGSEGV) or loops on some damaged files, so files
nobody here made are read by this parser instead: every count and offset in the header and the
parameter section is checked against the file before anything is allocated, and every problem
is one :class:`~app.errors.InputFileError` naming the file.

Layout (c3d.org): 512-byte blocks. Block 1 is the header: byte 0 the first parameter block,
byte 1 the C3D mark 0x50, then 16-bit words: 3D points, analog samples per 3D frame, first and
last frame, maximum gap, the point scale (float32: negative means float data), the first data
block, analog samples per channel and frame, the frame rate (float32). The parameter section
starts with (0x01, 0x50, block count, processor: 84 Intel, 85 DEC, 86 MIPS) and lists groups
(negative id) and parameters (positive id: the group's), each with the signed offset to the next
entry. Each 3D frame holds X, Y, Z and a residual word per point (16-bit integers times the
scale, or float32), then the analog samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError

#: The most 3D samples (frames x points) read.
MAX_SAMPLES = 100_000_000


@dataclass
class C3dPoints:
    """The 3D points of a C3D file: ``points`` (T, K, 3) in the file's units, NaN where a point
    has no sample; ``residuals`` (T, K) (-1 where there is no sample); ``labels`` (K,);
    ``rate`` Hz; ``units`` ("mm" by default); ``parameters`` group -> name -> value."""

    points: np.ndarray
    residuals: np.ndarray
    labels: list[str]
    rate: float
    units: str
    parameters: dict = field(default_factory=dict)


def _dec_to_ieee(raw: bytes, count: int, offset: int) -> np.ndarray:
    """DEC (VAX F) floats to IEEE: swap the 16-bit halves, then divide by 4."""
    w = np.frombuffer(raw, "<u2", 2 * count, offset).reshape(-1, 2)[:, ::-1].copy()
    return w.view("<f4").ravel().astype(np.float64) / 4.0


class _Reader:
    def __init__(self, path: Path, raw: bytes):
        self.path, self.raw = path, raw

    def fail(self, problem: str, field: str | None = None):
        raise InputFileError(self.path, problem, field=field)

    def need(self, offset: int, size: int, what: str) -> None:
        if offset < 0 or size < 0 or offset + size > len(self.raw):
            self.fail(f"{what} lies beyond the end of the file (truncated or damaged)")

    def words(self, order: str, offset: int, count: int, kind: str = "i2") -> np.ndarray:
        self.need(offset, 2 * count, "a header field")
        return np.frombuffer(self.raw, order + kind, count, offset)

    def floats(self, order: str, dec: bool, offset: int, count: int) -> np.ndarray:
        self.need(offset, 4 * count, "float data")
        if dec:
            return _dec_to_ieee(self.raw, count, offset)
        return np.frombuffer(self.raw, order + "f4", count, offset).astype(np.float64)


def read_c3d_points(path: str | Path, raw: bytes) -> C3dPoints:
    """Parse the C3D file ``raw`` (the bytes of ``path``); see the module docstring."""
    path = Path(path)
    r = _Reader(path, raw)
    if len(raw) < 1024 or raw[1] != 0x50:
        r.fail("not a C3D file (no C3D header)")
    pstart = (raw[0] - 1) * 512
    if raw[0] < 2:
        r.fail(f"the header puts the parameters in block {raw[0]}: damaged file")
    r.need(pstart, 4, "the parameter section")
    proc = raw[pstart + 3]
    if proc not in (84, 85, 86):
        r.fail(f"unknown processor type {proc} (84 Intel, 85 DEC or 86 MIPS expected)")
    order, dec = (">" if proc == 86 else "<"), proc == 85
    params = _parameters(r, pstart, order, dec)
    h = r.words(order, 0, 12, "u2")
    n_points, n_analog, first, last = int(h[1]), int(h[2]), int(h[3]), int(h[4])
    scale = float(r.floats(order, dec, 12, 1)[0])
    data_block = int(h[8])
    rate = float(r.floats(order, dec, 20, 1)[0])
    point = params.get("POINT", {})
    frames = last - first + 1
    if "FRAMES" in point:  # long trials (more than 65535 frames) count them here
        f = _scalar(point["FRAMES"])
        if f is not None and (frames <= 0 or last == 0xFFFF) and 0 < f <= MAX_SAMPLES:
            frames = int(f)
    if "USED" in point:
        used = _scalar(point["USED"])
        if used is not None and used != n_points and 0 <= used <= 65535:
            n_points = int(used)
    if "RATE" in point and _scalar(point["RATE"]) is not None:
        rate = float(_scalar(point["RATE"]))
    if "DATA_START" in point and _scalar(point["DATA_START"]) is not None:
        data_block = int(_scalar(point["DATA_START"]))
    if not (math.isfinite(scale) and scale != 0):
        r.fail(f"point scale {scale:g}: damaged header", field="POINT:SCALE")
    if n_points == 0:
        r.fail("holds no 3D points", field="POINT")
    if frames < 1 or frames * n_points > MAX_SAMPLES:
        r.fail(f"declares {frames} frames of {n_points} points", field="POINT:FRAMES")
    is_float = scale < 0
    size = 4 if is_float else 2
    frame_bytes = n_points * 4 * size + n_analog * size
    start = (data_block - 1) * 512
    if data_block < 2 or start < pstart + 512:
        r.fail(f"the data starts in block {data_block}, before the parameters end",
               field="POINT:DATA_START")
    r.need(start, frames * frame_bytes, f"{frames} frames of {n_points} points")
    if is_float:
        if dec:
            flat = _dec_to_ieee(raw, frames * frame_bytes // 4, start)
        else:
            flat = np.frombuffer(raw, order + "f4", frames * frame_bytes // 4,
                                 start).astype(np.float64)
        per = frame_bytes // 4
        block = flat.reshape(frames, per)[:, :4 * n_points].reshape(frames, n_points, 4)
        xyz = block[:, :, :3].copy()
        word = block[:, :, 3]
        unit_scale = 1.0
    else:
        ints = np.frombuffer(raw, order + "i2", frames * frame_bytes // 2, start)
        per = frame_bytes // 2
        block = ints.reshape(frames, per)[:, :4 * n_points].reshape(frames, n_points, 4)
        xyz = block[:, :, :3].astype(np.float64) * scale
        word = block[:, :, 3].astype(np.float64)
        unit_scale = abs(scale)
    invalid = ~np.isfinite(word) | (word < 0)
    w = np.where(invalid, 0, word)
    w = np.clip(np.nan_to_num(w), 0, 65535).astype(np.int64)
    residuals = ((w >> 8) & 0xFF).astype(np.float64) * unit_scale
    residuals[invalid] = -1.0
    xyz[invalid] = np.nan
    labels = _labels(point, n_points)
    units = _text(point.get("UNITS")) or "mm"
    return C3dPoints(xyz, residuals, labels, rate, units.strip().lower(), params)


def _scalar(value):
    if isinstance(value, np.ndarray) and value.size >= 1 and value.dtype.kind in "iuf":
        v = float(value.ravel()[0])
        return v if math.isfinite(v) else None
    return None


def _text(value) -> str | None:
    if isinstance(value, list) and value:
        return value[0]
    return None


def _labels(point: dict, n: int) -> list[str]:
    labels: list[str] = []
    for key in ("LABELS", "LABELS2", "LABELS3"):
        v = point.get(key)
        if isinstance(v, list):
            labels += v
    labels = ["".join(c if c.isprintable() else "?" for c in lab.strip()[:100])
              for lab in labels[:n]]  # no line breaks or control characters in a name
    return labels + [f"M{i:03d}" for i in range(len(labels), n)]


def _parameters(r: _Reader, start: int, order: str, dec: bool) -> dict[str, dict]:
    """group name -> parameter name -> value (text list, or a numeric array)."""
    raw = r.raw
    nblocks = raw[start + 2]
    end = min(len(raw), start + max(1, nblocks) * 512)
    groups: dict[int, str] = {}
    entries: list[tuple[int, str, object]] = []
    pos = start + 4
    for _ in range(100_000):
        if pos + 2 > end:
            break
        nlen = int(np.frombuffer(raw, "i1", 1, pos)[0])
        gid = int(np.frombuffer(raw, "i1", 1, pos + 1)[0])
        if nlen == 0 or gid == 0:
            break
        name = raw[pos + 2:pos + 2 + abs(nlen)].decode("ascii", errors="replace").upper()
        at = pos + 2 + abs(nlen)
        if at + 2 > end:
            break
        nxt = int(np.frombuffer(raw, order + "i2", 1, at)[0])
        if gid < 0:
            groups[-gid] = name
        else:
            entries.append((gid, name, _value(r, at + 2, end, order, dec)))
        if nxt <= 0:
            break
        pos = at + nxt
    out: dict[str, dict] = {}
    for gid, name, value in entries:
        if value is not None:
            out.setdefault(groups.get(gid, f"GROUP{gid}"), {})[name] = value
    return out


def _value(r: _Reader, pos: int, end: int, order: str, dec: bool):
    """One parameter's value at ``pos`` (type byte, dimensions, data); None if damaged."""
    raw = r.raw
    if pos + 2 > end:
        return None
    kind = int(np.frombuffer(raw, "i1", 1, pos)[0])
    ndim = raw[pos + 1]
    if kind not in (-1, 1, 2, 4) or ndim > 7 or pos + 2 + ndim > end:
        return None
    dims = list(raw[pos + 2:pos + 2 + ndim])
    count = math.prod(dims) if dims else 1
    at = pos + 2 + ndim
    size = abs(kind) * count
    if at + size > end:
        return None
    if kind == -1:
        text = raw[at:at + size]
        if ndim <= 1:
            return [text.decode("latin-1").strip()]
        width = dims[0]
        if width == 0:
            return []
        return [text[i:i + width].decode("latin-1").strip() for i in range(0, size, width)]
    if kind == 1:
        return np.frombuffer(raw, "i1", count, at).astype(np.int64)
    if kind == 2:
        return np.frombuffer(raw, order + "i2", count, at).astype(np.int64)
    return _dec_to_ieee(raw, count, at) if dec else np.frombuffer(
        raw, order + "f4", count, at).astype(np.float64)
