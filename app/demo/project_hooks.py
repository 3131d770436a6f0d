"""The Remesh scan and the Track session of the demo project, in the keys the Remesh and Track
tabs read (``remesh/scan``, ``track/take``, ``track/session``, ``track/positions``,
``track/flags``): file references ``{"path": absolute, "relative": from the project folder}`` so
the project and its files can move together."""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath

import numpy as np


def file_reference(path: Path, project: Path) -> dict:
    p = Path(os.path.normpath(Path(path).absolute()))
    try:
        rel = PurePosixPath(*Path(os.path.relpath(p, Path(project).absolute())).parts).as_posix()
    except ValueError:
        rel = None
    return {"path": str(p), "relative": rel}


def add_tab_sessions(project, where: Path, *, scan: Path, take: Path) -> None:
    """Store the scan and the first take with its tracks."""
    project.set_value("remesh/scan", file_reference(scan, where) | {"unit": None, "up": None,
                                                                    "forward": None})
    project.set_value("track/take", file_reference(take / "take", where))
    with np.load(take / "tracks2d.npz") as z:
        pos, flags = z["positions"].astype(np.float64), z["flags"].astype(np.uint8)
        names, start = [str(n) for n in z["names"]], int(z["start"])
    from app.capture.recording import open_recording

    rec = open_recording(take / "take")
    from app.capture.track import MISSING, PREDICTED, TRACKED

    shares = {k: float(np.mean(flags == v)) for k, v in (("tracked", TRACKED),
                                                        ("predicted", PREDICTED),
                                                        ("missing", MISSING))}
    project.set_value("track/session", {
        "names": names, "start": start, "fps": float(rec.fps),
        "summary": f"tracked by the demo: tracked {100 * shares['tracked']:.1f} %, predicted "
                   f"{100 * shares['predicted']:.1f} %, missing {100 * shares['missing']:.1f} % "
                   "of the samples"})
    project.set_array("track/positions", pos)
    project.set_array("track/flags", flags)
