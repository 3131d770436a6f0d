"""Exporters of a baked performance (:class:`~app.model.animation.clip.AnimationClip`).

``export_clip(clip, path, progress=..., **options)`` picks the format from the file name:

=====================  ====================================================================
``NAME.glb``           glTF 2.0 binary: skin with morph targets + weight animation, jaw node,
                       tongue targets, texture (:mod:`.glb`); ``baked=True``: one morph target
                       per frame instead
``NAME.mp4``           off-screen rendered preview with the clip's audio muxed in (:mod:`.video`)
``NAME.obj``           folder ``NAME/`` of numbered OBJ files + one MTL and texture (:mod:`.sequence`)
``NAME.ply``           folder ``NAME/`` of numbered binary PLY files (:mod:`.sequence`)
``NAME.csv``           MPEG-4 feature-point trajectories: ``time``, ``<fp>_x/_y/_z`` mm (:mod:`.tables`)
``NAME.curves.csv``    the 16 Viseme Space coordinates per frame (:mod:`.tables`)
``NAME.arkit.csv``     ARKit-52 weights in the Live Link Face CSV layout, ICT characters (:mod:`.arkit`)
=====================  ====================================================================

The CSV kind can also be chosen with ``csv="feature_points" | "curves" | "arkit"``. Every
export is atomic (temporary file or folder beside the target, then a rename): an error or a
cancel (``progress`` raising :class:`app.errors.Cancelled`) leaves nothing half-written.
Problems the user can fix raise :class:`ExportError` (a :class:`app.errors.UserError`) naming
the file.
"""

from __future__ import annotations

from pathlib import Path

from app.export._common import ExportError, prepare_output
from app.model.common.progress import ProgressFn

CSV_KINDS = ("feature_points", "curves", "arkit")

#: what ``export_clip`` accepts, for file dialogs and help texts: (suffix, description)
FORMATS: tuple[tuple[str, str], ...] = (
    (".glb", "glTF 2.0 binary (morph targets and animation; Blender, engines)"),
    (".mp4", "MP4 video preview with sound"),
    (".obj", "OBJ sequence (a folder of numbered files)"),
    (".ply", "PLY sequence (a folder of numbered files)"),
    (".csv", "feature-point trajectories (CSV, mm)"),
    (".curves.csv", "Viseme Space curves (CSV)"),
    (".arkit.csv", "ARKit-52 weights, Live Link Face layout (CSV; ICT characters)"),
)


def csv_kind(path: Path, option: str | None) -> str:
    """Which CSV ``path`` is: the ``csv=`` option, else ``.curves.csv`` / ``.arkit.csv``,
    else feature points."""
    if option is not None:
        if option not in CSV_KINDS:
            raise ExportError(path, f"unknown CSV kind {option!r}; choose from "
                                    f"{', '.join(CSV_KINDS)}")
        return option
    name = path.name.lower()
    if name.endswith(".curves.csv"):
        return "curves"
    if name.endswith(".arkit.csv"):
        return "arkit"
    return "feature_points"


def export_clip(clip, path: str | Path, *, progress: ProgressFn | None = None,
                **options) -> Path:
    """Write ``clip`` to ``path`` in the format its suffix names (see the module docstring).

    Returns the path written (for a sequence: its folder). Options by format: ``.glb``
    ``baked``, ``morph_normals``, ``texture``; ``.mp4`` ``size``, ``view``, ``crf``,
    ``audio``; ``.obj``/``.ply`` ``parts``; ``.csv`` ``csv``, and for ARKit ``ict_model``.
    An option the format does not take is an error.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        from app.export.glb import export_glb as fn
    elif suffix == ".mp4":
        from app.export.video import export_mp4 as fn
    elif suffix in (".obj", ".ply"):
        from app.export.sequence import export_sequence

        def fn(clip, path, *, progress=None, parts=True):
            return export_sequence(clip, path, fmt=suffix[1:], progress=progress, parts=parts)
    elif suffix == ".csv":
        kind = csv_kind(path, options.pop("csv", None))
        if kind == "arkit":
            from app.export.arkit import export_arkit_csv as fn
        elif kind == "curves":
            from app.export.tables import export_curves_csv as fn
        else:
            from app.export.tables import export_feature_points_csv as fn
    elif suffix == ".gltf":
        raise ExportError(path, "write a .glb (binary glTF, one file with its data) instead "
                                "of .gltf")
    else:
        known = ", ".join(s for s, _ in FORMATS)
        raise ExportError(path, f"unknown export format {suffix or '(no suffix)'!r}; "
                                f"use one of {known}")
    import inspect

    params = inspect.signature(fn).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        for key in options:
            if key not in params or key in ("clip", "path", "progress"):
                raise ExportError(path, f"option {key!r} does not apply to {suffix} export")
    return fn(clip, path, progress=progress, **options)

__all__ = ["CSV_KINDS", "FORMATS", "ExportError", "csv_kind", "export_clip", "prepare_output"]
