"""Labelled 3D marker trajectories: C3D (written through ezc3d, read by the checked parser of
:mod:`app.io.c3d_reader`) and CSV, both ways.

A :class:`MarkerSet` is T frames of K labelled markers, ``points`` (T, K, 3) mm (NaN where a
marker has no sample) and ``flags`` (T, K) uint8 from :mod:`app.capture.track` (missing 0,
tracked 1, predicted 2, filled 3, doubtful 4).

C3D: POINT:LABELS, POINT:RATE, POINT:UNITS = "mm"; the per-sample state goes into the point
residuals as mocap software reads them: -1 no sample, 0 filled (interpolated), 1 tracked,
2 predicted from neighbours, 4 doubtful (the tracker's identity check flagged it). C3D stores 32-bit floats, so coordinates come back to float32
precision.

CSV: a header ``frame,time_s,LABEL_x,LABEL_y,LABEL_z,LABEL_flag,...``, one row per frame, empty
cells for missing samples.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.errors import InputFileError

_FLAG_TO_RES = {0: -1.0, 1: 1.0, 2: 2.0, 3: 0.0, 4: 4.0}
#: The largest marker file read (bytes), the most samples (frames x markers) and the largest
#: coordinate (mm) and frame rate (Hz) accepted.
MAX_MARKER_BYTES = 1 << 30
MAX_SAMPLES = 100_000_000
MAX_COORD_MM = 1e7
MAX_RATE = 10_000.0
_RES_TO_FLAG = {-1.0: 0, 1.0: 1, 2.0: 2, 0.0: 3, 4.0: 4}


@dataclass
class MarkerSet:
    labels: list[str]
    points: np.ndarray            # (T, K, 3) mm, NaN = none
    flags: np.ndarray             # (T, K) uint8
    rate: float = 25.0            # frames per second

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        self.flags = np.array(self.flags, dtype=np.uint8)
        self.labels = [str(x) for x in self.labels]
        if self.points.ndim != 3 or self.points.shape[2] != 3:
            raise ValueError(f"points must be (T, K, 3), got {self.points.shape}")
        if self.flags.shape != self.points.shape[:2] or len(self.labels) != self.points.shape[1]:
            raise ValueError("labels, points and flags disagree on the number of markers")
        # a sample without coordinates is missing, whatever its flag said
        self.flags[~np.isfinite(self.points).all(2)] = 0

    @property
    def n_frames(self) -> int:
        return int(self.points.shape[0])


def write_c3d(ms: MarkerSet, path: str | Path) -> Path:
    """Write a C3D file (atomically: a temporary file renamed into place)."""
    import tempfile

    import ezc3d

    from app.io.atomic import atomic_write_bytes

    path = Path(path)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(ms.rate)]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(ms.labels)
    c.add_parameter("POINT", "UNITS", "mm")
    T, K = ms.flags.shape
    data = np.ones((4, K, T))
    data[:3] = np.transpose(ms.points, (2, 1, 0))
    res = np.vectorize(_FLAG_TO_RES.get)(ms.flags.T).astype(np.float64)[None]
    c["data"]["points"] = data
    c["data"]["meta_points"] = {"residuals": res, "camera_masks": np.zeros((7, K, T), bool)}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) / "out.c3d"
        c.write(str(tmp))
        atomic_write_bytes(path, tmp.read_bytes())
    return path


def read_c3d(path: str | Path) -> MarkerSet:
    """Read a C3D file's labelled points (mm; metres and centimetres are converted), with the
    checked parser of :mod:`app.io.c3d_reader` (ezc3d crashes on some damaged files)."""
    from app.guarded import read_regular_bytes
    from app.io.c3d_reader import read_c3d_points

    path = Path(path)
    raw = read_regular_bytes(path, "a C3D file", max_bytes=MAX_MARKER_BYTES,
                             missing="no such C3D file")
    try:
        c = read_c3d_points(path, raw)
    except (ValueError, IndexError, TypeError, OverflowError) as err:  # a damage not foreseen
        text = str(err).splitlines()[0][:100] if str(err) else ""
        raise InputFileError(path, f"damaged C3D file ({type(err).__name__}: {text})") from None
    rate = c.rate
    if not (np.isfinite(rate) and 0 < rate <= MAX_RATE):
        raise InputFileError(path, f"frame rate {rate:g} Hz is out of range (0, {MAX_RATE:g}]",
                             field="POINT:RATE")
    scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(c.units)
    if scale is None:
        raise InputFileError(path, f"unknown point unit {c.units[:20]!r} (expected mm, cm or m)",
                             field="POINT:UNITS")
    xyz = c.points * scale                                             # (T, K, 3)
    res = c.residuals
    flags = np.ones(res.shape, np.uint8)
    for r, f in _RES_TO_FLAG.items():
        flags[res == r] = f
    flags[res < 0] = 0
    bad = ~np.isfinite(xyz).all(2) | (flags == 0)
    xyz[bad] = np.nan
    flags[bad] = 0
    if np.nanmax(np.abs(xyz), initial=0.0) > MAX_COORD_MM:
        raise InputFileError(path, f"coordinates up to {np.nanmax(np.abs(xyz)):.3g} mm: not "
                                   f"markers on a face", field="POINT")
    return MarkerSet(c.labels, xyz, flags, rate)


def write_csv(ms: MarkerSet, path: str | Path) -> Path:
    import io

    from app.io.atomic import atomic_write_text

    path = Path(path)
    f = io.StringIO(newline="")
    w = csv.writer(f, lineterminator="\n")
    head = ["frame", "time_s"]
    for lab in ms.labels:
        head += [f"{lab}_x", f"{lab}_y", f"{lab}_z", f"{lab}_flag"]
    w.writerow(head)
    for t in range(ms.n_frames):
        row = [str(t), f"{t / ms.rate:.6f}"]
        for k in range(len(ms.labels)):
            p = ms.points[t, k]
            row += (["", "", ""] if not np.isfinite(p).all() else [repr(float(x)) for x in p])
            row.append(str(int(ms.flags[t, k])))
        w.writerow(row)
    atomic_write_text(path, f.getvalue())
    return path


def read_csv(path: str | Path) -> MarkerSet:
    """Read a marker CSV written by :func:`write_csv` (streamed; times must increase)."""
    from app.guarded import iter_text_lines

    path = Path(path)
    head: list[str] | None = None
    rows_t: list[float] = []
    pts_rows: list[np.ndarray] = []
    flag_rows: list[np.ndarray] = []
    for number, line in iter_text_lines(path, "a marker CSV", max_bytes=MAX_MARKER_BYTES):
        if not line.strip():
            continue
        try:
            row = next(csv.reader([line]))
        except (csv.Error, StopIteration) as err:
            raise InputFileError(path, f"not a CSV row ({err})", line=number) from None
        if head is None:
            if row[:2] != ["frame", "time_s"] or (len(row) - 2) % 4 or len(row) < 6:
                raise InputFileError(path, "expected a header 'frame,time_s,LABEL_x,LABEL_y,"
                                           "LABEL_z,LABEL_flag,...'", line=number)
            long = next((c for c in row[2:] if len(c) > 102), None)
            if long is not None:
                raise InputFileError(path, f"a marker name of {len(long) - 2} characters (at "
                                           f"most 100)", line=number)
            head = ["".join(c if c.isprintable() else "?" for c in cell) for cell in row]
            K = (len(row) - 2) // 4
            continue
        if len(row) != len(head):
            raise InputFileError(path, f"expected {len(head)} columns, got {len(row)}",
                                 line=number)
        if (len(rows_t) + 1) * K > MAX_SAMPLES:
            raise InputFileError(path, f"more than {MAX_SAMPLES} samples", line=number)
        p = np.full((K, 3), np.nan)
        f = np.zeros(K, np.uint8)
        try:
            t = float(row[1])
            for k in range(K):
                c = row[2 + 4 * k: 6 + 4 * k]
                if c[0] != "":
                    p[k] = [float(x) for x in c[:3]]
                flag = int(c[3])
                if not 0 <= flag <= 4:
                    raise ValueError(f"flag {flag} is not 0..4")
                f[k] = flag
        except ValueError as err:
            raise InputFileError(path, f"not a number ({str(err)[:80]})", line=number) from None
        if not np.isfinite(t) or (rows_t and t <= rows_t[-1]) or not 0 <= t <= 86400:
            raise InputFileError(path, f"time {row[1][:30]!r} s: times must be finite, in "
                                       f"0..86400 s and increasing", line=number)
        if np.nanmax(np.abs(p), initial=0.0) > MAX_COORD_MM:
            raise InputFileError(path, "a coordinate beyond 1e7 mm: not markers on a face",
                                 line=number)
        rows_t.append(t)
        pts_rows.append(p)
        flag_rows.append(f)
    if head is None:
        raise InputFileError(path, "the file is empty: expected a marker CSV")
    labels = [head[i][:-2] for i in range(2, len(head), 4)]
    T = len(rows_t)
    pts = np.stack(pts_rows) if T else np.zeros((0, len(labels), 3))
    flags = np.stack(flag_rows) if T else np.zeros((0, len(labels)), np.uint8)
    rate = 1.0 / float(np.median(np.diff(rows_t))) if T > 1 else 25.0
    if not 0 < rate <= MAX_RATE:
        raise InputFileError(path, f"the times give {rate:g} frames per second (at most "
                                   f"{MAX_RATE:g})", field="time_s")
    return MarkerSet(labels, pts, flags, rate)


def read_marker_npz(path: str | Path) -> MarkerSet:
    """An AnimFace-style marker ``.npz``: ``markers`` (K,) names and ``positions_cm`` (T, K, 3)
    centimetres (NaN where missing); 25 frames per second."""
    from app.guarded import NpzReader

    path = Path(path)
    with NpzReader(path, "a marker .npz") as z:
        for key in ("markers", "positions_cm"):
            if key not in z:
                raise InputFileError(path, "not a marker .npz with 'markers' and "
                                           "'positions_cm'", field=key)
        labels = [str(x)[:100] for x in z.get("markers", kinds="U", ndim=1)]
        pts = z.get("positions_cm", kinds="fiu", ndim=3).astype(np.float64) * 10.0
    if pts.shape[1:] != (len(labels), 3):
        raise InputFileError(path, f"shape {pts.shape}, expected (frames, {len(labels)}, 3)",
                             field="positions_cm")
    if np.nanmax(np.abs(pts), initial=0.0) > MAX_COORD_MM:
        raise InputFileError(path, "coordinates beyond 1e6 cm: not markers on a face",
                             field="positions_cm")
    flags = np.isfinite(pts).all(2).astype(np.uint8)
    return MarkerSet(labels, pts, flags, 25.0)


def write_csv_2d(labels, positions: np.ndarray, flags: np.ndarray, rate: float,
                 path: str | Path) -> Path:
    """2D tracks (a video without depth): ``frame,time_s,LABEL_u,LABEL_v,LABEL_flag,...`` with
    pixels (u right, v down), empty cells where a dot has no position; written atomically."""
    import io

    from app.io.atomic import atomic_write_bytes

    path = Path(path)
    pos = np.asarray(positions, dtype=np.float64)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "time_s"] + [f"{lab}_{c}" for lab in labels for c in ("u", "v", "flag")])
    for t in range(pos.shape[0]):
        row = [str(t), f"{t / rate:.6f}"]
        for k in range(pos.shape[1]):
            ok = np.isfinite(pos[t, k]).all()
            row += ([f"{pos[t, k, 0]:.4f}", f"{pos[t, k, 1]:.4f}"] if ok else ["", ""]) + \
                [str(int(flags[t, k]) if ok else 0)]
        w.writerow(row)
    atomic_write_bytes(path, buf.getvalue().encode())
    return path
