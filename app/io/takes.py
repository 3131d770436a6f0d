"""Tracked takes for Viseme Space: a recording folder (tracked here by the Track stage) or a
marker file the Track stage wrote (C3D / CSV), with the take's phoneme timing.

:func:`load_take` gives an :class:`app.model.viseme_space.tracked.TakeDots`:

* a recording folder (docs/recording-format.md) is tracked by
  :func:`app.capture.pipeline.run_tracking` (the dots in the camera frame, gaps filled);
* a ``.c3d`` / ``.csv`` marker file is read by :mod:`app.io.markers` (mm; any rigid frame: the
  camera frame ``track`` writes, or its ``--head-frame``);
* the phonemes: a phoneme file any ``transcribe`` reader accepts (TextGrid, HTK/MFA .lab,
  .tsv, MBROLA .pho), or a recording folder whose ``groundtruth.npz`` has the frames' visemes
  (simulated takes); a recording tracked without a phoneme file uses its own.

:func:`ground_truth_take` gives the same take with the simulator's true dots (for measuring what
tracking costs).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError
from app.model.viseme_space.tracked import TRACKED, TakeDots, frame_visemes

MARKER_SUFFIXES = (".c3d", ".csv")


def _recording(path: Path):
    from app.capture.recording import open_recording

    return open_recording(path)


def recording_visemes(path: Path, n_frames: int, start: int = 0) -> list[str]:
    """The frames' viseme labels from a simulated recording's ground truth."""
    gt = _recording(path).groundtruth
    if gt is None:
        raise InputFileError(path, "no groundtruth.npz with the frames' phonemes: give a "
                             "phoneme file for this take")
    if start + n_frames > gt.n_frames:
        raise InputFileError(path, f"its phonemes cover {gt.n_frames} frames, the take has "
                             f"{start + n_frames}")
    return [str(v) for v in gt.visemes[start:start + n_frames]]


def take_visemes(phones: Path | None, take_name: str, n_frames: int, fps: float,
                 start: int = 0) -> list[str]:
    """(T,) viseme label per frame from ``phones`` (a phoneme file or a recording folder)."""
    if phones is None:
        raise UserError(f"{take_name}: the take has no phonemes (give a phoneme file: TextGrid, "
                        ".lab, .tsv or .pho)")
    phones = Path(phones)
    if phones.is_dir():
        return recording_visemes(phones, n_frames, start)
    from app.io.phoneme_files import read_phonemes

    track = read_phonemes(phones)
    if track.end < (start + n_frames - 1) / fps - 0.5:
        raise InputFileError(phones, f"the phonemes end at {track.end:.2f} s, the take "
                             f"{take_name} lasts {(start + n_frames - 1) / fps:.2f} s")
    return frame_visemes(track, n_frames, fps, start_frame=start)


def _person_of(path: Path, person: str | None, phones: Path | None = None) -> str:
    """The reader of a take: given, or named by its recording (the take's or its phonemes')."""
    if person:
        return person
    for p in (path, phones):
        if p is not None and Path(p).is_dir():
            rec = _recording(Path(p))
            meta = rec.meta or {}
            pid = meta.get("person") or (meta.get("capture") or {}).get("person")
            if pid:
                return str(pid)
    raise UserError(f"{path}: which person reads this take? (write PERSON=PATH)")


def load_take(path: str | Path, *, phones: str | Path | None = None, person: str | None = None,
              layout=None, template=None, settings=None, fill: str | None = "relational",
              truth: bool = True, progress: Callable[[float, str], None] | None = None,
              cancelled: Callable[[], bool] | None = None) -> TakeDots:
    """One tracked take (see the module docstring). ``layout``: the dot layout of the person
    (needed to track a recording without ground truth); ``truth``: keep a simulated take's
    true skin for measuring the warp."""
    path = Path(path)
    if path.is_dir():
        from app.capture.frames import RecordingSource
        from app.capture.pipeline import run_tracking

        src = RecordingSource(_recording(path))
        if template is None:
            from app.io.template_io import load_builtin_template
            template = load_builtin_template()
        res = run_tracking(src, settings=settings, fill=fill, template=template, layout=layout,
                           progress=progress, cancelled=cancelled)
        T = res.tracks.n_frames
        start = res.tracks.start
        vis = take_visemes(Path(phones) if phones else path, str(path), T, src.fps, start)
        gt = src.groundtruth
        skin = gt.vertices[start:start + T] if (truth and gt is not None) else None
        sentence = str((gt.meta or {}).get("sentence", "")) if gt is not None else ""
        return TakeDots(str(path), list(res.names), res.points_cam, res.tracks.flags, vis,
                        src.fps, _person_of(path, person), skin, sentence)
    if path.suffix.lower() not in MARKER_SUFFIXES:
        raise UserError(f"{path}: expected a recording folder or a .c3d / .csv marker file")
    from app.io.markers import read_c3d, read_csv

    ms = (read_c3d if path.suffix.lower() == ".c3d" else read_csv)(path)
    vis = take_visemes(Path(phones) if phones else None, str(path), ms.n_frames, ms.rate)
    skin, sentence = None, ""
    if truth and phones is not None and Path(phones).is_dir():
        gt = _recording(Path(phones)).groundtruth
        skin = gt.vertices[:ms.n_frames] if gt is not None else None
        sentence = str((gt.meta or {}).get("sentence", "")) if gt is not None else ""
    if progress:
        progress(1.0, f"read {path.name}")
    return TakeDots(str(path), ms.labels, ms.points, ms.flags, vis, ms.rate,
                    _person_of(path, person, Path(phones) if phones else None), skin, sentence)


def ground_truth_take(path: str | Path) -> TakeDots:
    """A simulated recording's true dots (camera frame, every sample tracked) as a take."""
    path = Path(path)
    gt = _recording(path).groundtruth
    if gt is None:
        raise InputFileError(path, "no groundtruth.npz: not a simulated recording")
    T = gt.n_frames
    return TakeDots(str(path), [str(n) for n in gt.dot_names], gt.dots_3d,
                    np.full((T, gt.n_dots), TRACKED, np.uint8), [str(v) for v in gt.visemes],
                    float(_recording(path).fps), str((gt.meta or {}).get("person", "")),
                    gt.vertices, str((gt.meta or {}).get("sentence", "")))


def split_take_arg(text: str) -> tuple[str | None, Path]:
    """``"PERSON=PATH"`` or ``"PATH"`` -> (person or None, path)."""
    head, sep, tail = str(text).partition("=")
    if sep and head and "/" not in head and "\\" not in head and tail:
        return head, Path(tail)
    return None, Path(text)


def takes_training_data(specs: list, person_data: Callable, template, *,
                        settings=None, warp_errors=None, reports: list | None = None,
                        rule: dict | None = None,
                        progress: Callable[[float, str], None] | None = None,
                        cancelled: Callable[[], bool] | None = None, library=None) -> list:
    """``list[PersonFrames]`` for Viseme Space from tracked takes.

    ``specs``: ``(person or None, take path, phones or None)`` per take; ``person_data(pid)``
    -> ``(neutral (n, 3) mm, DotLayout)`` of a person (raises :class:`UserError` for an
    unknown one); ``rule``: keyword arguments of
    :func:`app.model.viseme_space.tracked.tracked_person_frames` (the lost-sample rule). Recordings
    are tracked (80 % of the progress when all takes are recordings), marker files read.
    ``library``: the reference library whose persons' ground truth teaches the warp the inner
    lips (:mod:`app.model.viseme_space.lip_model`: for each person's dot layout; a reference
    person's takes are corrected by the fit on the other persons); None: the plain RBF warp.
    """
    from dataclasses import replace

    from app.model.viseme_space.tracked import tracked_person_frames

    if not specs:
        raise UserError("no takes given")
    n = len(specs)
    known: dict[str, tuple] = {}
    by_person: dict[str, list[TakeDots]] = {}

    def sub(a: float, b: float):
        return (lambda f, m="": progress(a + (b - a) * f, m)) if progress else None

    for i, (person, path, phones) in enumerate(specs):
        path = Path(path)
        if not path.exists():
            raise InputFileError(path, "no such take (a recording folder or a .c3d / .csv "
                                 "marker file)")
        pid = _person_of(path, person, phones)
        if pid not in known:
            known[pid] = person_data(pid)
        neutral, layout = known[pid]
        take = load_take(path, phones=phones, person=pid, layout=layout,
                         template=replace(template, vertices=np.asarray(neutral)),
                         settings=settings, progress=sub(0.8 * i / n, 0.8 * (i + 1) / n),
                         cancelled=cancelled)
        by_person.setdefault(pid, []).append(take)
        if progress:
            progress(0.8 * (i + 1) / n, f"{pid}: {path.name} ({take.n_frames} frames)")
    if len(by_person) < 2:
        raise UserError(f"Viseme Space needs takes of at least 2 persons, got "
                        f"{len(by_person)} ({', '.join(by_person)})")
    corrections: dict = {}
    if library is not None:
        from app.model.viseme_space.training import library_lip_corrections

        corrections = library_lip_corrections(
            library, {pid: known[pid][1] for pid in by_person},
            warp_options=(rule or {}).get("warp_options"), progress=sub(0.8, 0.9))
    out = []
    for j, (pid, takes) in enumerate(by_person.items()):
        neutral, layout = known[pid]
        out.append(tracked_person_frames(
            pid, template, neutral, layout, takes, warp_errors=warp_errors, reports=reports,
            progress=sub(0.9 + 0.1 * j / len(by_person), 0.9 + 0.1 * (j + 1) / len(by_person)),
            lip_correction=corrections.get(pid),
            **(rule or {})))
    return out


PHONE_SUFFIXES = (".textgrid", ".lab", ".tsv", ".pho")


def is_recording(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "camera.json").is_file()


def scan_take_folder(folder: str | Path) -> list[tuple[str | None, Path, Path | None]]:
    """The takes in a folder, as ``(person or None, take, phones or None)``:

    * ``NAME.c3d`` / ``NAME.csv``: a tracked take; its phonemes are ``NAME.TextGrid`` / ``.lab``
      / ``.tsv`` / ``.pho`` beside it, or else the recording folder ``NAME/`` it was tracked
      from (its ground truth); the person is that recording's, or else the part of ``NAME``
      before the first ``_`` (``ref03_p02.c3d`` is read by ref03);
    * a recording folder without such a marker file is tracked (its own phonemes).

    Sorted by name; an empty folder is an error naming it.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "no such folder of takes")
    entries = sorted(folder.iterdir(), key=lambda p: p.name)
    markers = {p.stem: p for p in entries
               if p.is_file() and p.suffix.lower() in MARKER_SUFFIXES}
    out: list[tuple[str | None, Path, Path | None]] = []
    for p in entries:
        if p.is_file() and p.suffix.lower() in MARKER_SUFFIXES and markers.get(p.stem) == p:
            phones = next((q for q in entries if q.is_file() and q.stem == p.stem
                           and q.suffix.lower() in PHONE_SUFFIXES), None)
            rec = folder / p.stem
            person = None
            if phones is None and is_recording(rec):
                phones = rec
            if not is_recording(rec):
                person = p.stem.split("_", 1)[0] or None
            out.append((person, p, phones))
        elif is_recording(p) and p.name not in markers:
            out.append((None, p, None))
    if not out:
        raise InputFileError(folder, "holds no takes (recording folders, or .c3d / .csv "
                             "marker files with their phonemes)")
    return out
