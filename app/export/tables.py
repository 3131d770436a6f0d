"""CSV exports of a clip: MPEG-4 feature-point trajectories and the Viseme Space curves.

Both are plain comma-separated text, one header line, one row per frame, ``.`` as decimal
separator, written atomically:

* feature points (``NAME.csv``): ``time`` (s), then ``<fp>_x, <fp>_y, <fp>_z`` (mm, the
  template's axes: x to the person's left, y up, z forward) for every MPEG-4 feature point of
  the character, in MPEG-4 order (2.1, 2.2, ..., 2.14, 3.1, ...). This is what other rigs and
  analysis scripts read.
* curves (``NAME.curves.csv``): ``time``, then one column per Viseme Space coordinate
  (``clip.meta["curves"]`` (T, 16) with ``clip.meta["curve_names"]``). A clip without curves
  (not made by the animation engine) writes its morph-target weights instead, one column per
  target, named ``weight:<target>``.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from app.export._common import ExportError, os_error, prepare_output
from app.io.atomic import atomic_open
from app.model.common.progress import ProgressFn, report


def fp_sort_key(name: str):
    """MPEG-4 order of FP names: group, then number (``2.10`` after ``2.9``)."""
    try:
        group, number = name.split(".")
        return int(group), int(number), ""
    except ValueError:
        return 999, 0, name


def _write_table(path: Path, header: list[str], columns: np.ndarray, time: np.ndarray,
                 fmt: str) -> None:
    if any("," in h or "\n" in h for h in header):
        raise ExportError(path, "a column name contains a comma or line break")
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    data = np.column_stack([time, columns])
    np.savetxt(buf, data, fmt=["%.6f"] + [fmt] * columns.shape[1], delimiter=",")
    try:
        with atomic_open(path, "w") as f:
            f.write(buf.getvalue())
    except OSError as err:
        raise os_error(path, err) from None


def feature_point_table(clip) -> tuple[list[str], np.ndarray]:
    """(header, (T, 1 + 3k) values): ``time`` then x, y, z (mm) of every FP in MPEG-4 order."""
    tracks = clip.feature_point_tracks()
    names = sorted(tracks, key=fp_sort_key)
    header = ["time"] + [f"{n}_{a}" for n in names for a in "xyz"]
    values = np.concatenate([tracks[n] for n in names], axis=1) if names else \
        np.zeros((clip.n_frames, 0))
    return header, np.column_stack([clip.times, values])


def export_feature_points_csv(clip, path: str | Path, *,
                              progress: ProgressFn | None = None) -> Path:
    """Write the feature-point trajectories of ``clip`` (see the module docstring)."""
    path = prepare_output(path)
    if not clip.character.feature_points:
        raise ExportError(path, f"character {clip.character.name!r} has no feature points")
    header, table = feature_point_table(clip)
    report(progress, 0.5, "feature points")
    _write_table(path, header, table[:, 1:], table[:, 0], "%.4f")
    report(progress, 1.0, "CSV written")
    return path


def curves_table(clip) -> tuple[list[str], np.ndarray]:
    """(column names, (T, c) values) of the clip's Viseme Space curves, or of its morph
    weights when it has no curves (names prefixed ``weight:``)."""
    curves = clip.meta.get("curves")
    if curves is None:
        return [f"weight:{n}" for n in clip.target_names], np.asarray(clip.weights)
    curves = np.asarray(curves, dtype=np.float64)
    names = [str(n) for n in clip.meta.get("curve_names",
                                           [f"c{k + 1:02d}" for k in range(curves.shape[-1])])]
    if curves.ndim != 2 or curves.shape != (clip.n_frames, len(names)):
        raise ValueError(f"clip meta 'curves' must have shape {(clip.n_frames, len(names))} "
                         f"(frames x curve_names), got {curves.shape}")
    return names, curves


def export_curves_csv(clip, path: str | Path, *, progress: ProgressFn | None = None) -> Path:
    """Write the Viseme Space curves of ``clip`` (see the module docstring)."""
    path = prepare_output(path)
    names, values = curves_table(clip)
    report(progress, 0.5, "curves")
    _write_table(path, ["time", *names], values, clip.times, "%.6f")
    report(progress, 1.0, "CSV written")
    return path
