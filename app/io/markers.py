"""Labelled 3D marker trajectories: C3D (through ezc3d) and CSV, both ways.

A :class:`MarkerSet` is T frames of K labelled markers, ``points`` (T, K, 3) mm (NaN where a
marker has no sample) and ``flags`` (T, K) uint8 from :mod:`app.capture.track` (missing 0,
tracked 1, predicted 2, filled 3).

C3D: POINT:LABELS, POINT:RATE, POINT:UNITS = "mm"; the per-sample state goes into the point
residuals as mocap software reads them: -1 no sample, 0 filled (interpolated), 1 tracked,
2 predicted from neighbours. C3D stores 32-bit floats, so coordinates come back to float32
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

_FLAG_TO_RES = {0: -1.0, 1: 1.0, 2: 2.0, 3: 0.0}
_RES_TO_FLAG = {-1.0: 0, 1.0: 1, 2.0: 2, 0.0: 3}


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
    """Read a C3D file's labelled points (mm; metres and centimetres are converted)."""
    import ezc3d

    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such C3D file")
    try:
        c = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises plain RuntimeError/ValueError on damaged files
        raise InputFileError(path, f"not a readable C3D file ({err})") from None
    pts = np.asarray(c["data"]["points"], dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1] == 0:
        raise InputFileError(path, "holds no 3D points", field="POINT")
    K = pts.shape[1]
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])[:K]
    labels += [f"M{i:03d}" for i in range(len(labels), K)]
    rate = float(c["parameters"]["POINT"]["RATE"]["value"][0])
    unit = "mm"
    try:
        unit = str(c["parameters"]["POINT"]["UNITS"]["value"][0]).strip().lower()
    except (KeyError, IndexError):
        pass
    scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(unit)
    if scale is None:
        raise InputFileError(path, f"unknown point unit {unit!r} (expected mm, cm or m)",
                             field="POINT:UNITS")
    xyz = np.transpose(pts[:3], (2, 1, 0)) * scale                      # (T, K, 3)
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)[0].T   # (T, K)
    flags = np.ones(res.shape, np.uint8)
    for r, f in _RES_TO_FLAG.items():
        flags[res == r] = f
    flags[res < 0] = 0
    bad = ~np.isfinite(xyz).all(2) | (flags == 0)
    xyz[bad] = np.nan
    flags[bad] = 0
    return MarkerSet(labels, xyz, flags, rate)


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
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise InputFileError(path, "no such CSV file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputFileError(path, f"cannot read ({err})") from None
    if not rows or rows[0][:2] != ["frame", "time_s"] or (len(rows[0]) - 2) % 4:
        raise InputFileError(path, "expected a header 'frame,time_s,LABEL_x,LABEL_y,LABEL_z,"
                             "LABEL_flag,...'", line=1)
    head = rows[0]
    labels = [head[i][:-2] for i in range(2, len(head), 4)]
    T, K = len(rows) - 1, len(labels)
    pts = np.full((T, K, 3), np.nan)
    flags = np.zeros((T, K), np.uint8)
    times = np.zeros(T)
    for t, row in enumerate(rows[1:]):
        if len(row) != len(head):
            raise InputFileError(path, f"expected {len(head)} columns, got {len(row)}", line=t + 2)
        try:
            times[t] = float(row[1])
            for k in range(K):
                c = row[2 + 4 * k: 6 + 4 * k]
                if c[0] != "":
                    pts[t, k] = [float(x) for x in c[:3]]
                flags[t, k] = int(c[3])
        except ValueError as err:
            raise InputFileError(path, f"not a number ({err})", line=t + 2) from None
    rate = 1.0 / float(np.median(np.diff(times))) if T > 1 else 25.0
    return MarkerSet(labels, pts, flags, rate)
