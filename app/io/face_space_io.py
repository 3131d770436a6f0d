"""Where a Face Space comes from and how it is stored.

:func:`open_population_library` finds the library a user means (a library folder, the library
stored in a project, the ICT Face Model population, or the built-in one, built on the spot:
it is deterministic and takes a fraction of a second). :func:`save_face_space` /
:func:`load_face_space` keep a built space in one ``.npz`` file (format
``viseme-studio-face-space``, version 1; arrays plus a JSON ``metadata`` string, loaded with
``allow_pickle=False``), so the CLI and batch jobs need not rebuild it; the template is
referenced like a library's (``builtin``, ``ict`` or a template file).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError
from app.io.atomic import atomic_write_bytes
from app.model.common.progress import ProgressFn, report, sub_progress
from app.model.face_space.space import (
    Attribute,
    AttributeSpec,
    FaceSpace,
    LinearSpace,
    build_face_space,
    population_from_library,
)

#: The largest coordinate (mm) of a face in a Face Space file.
MAX_COORD_MM = 1e4
FORMAT = "viseme-studio-face-space"
FORMAT_VERSION = 1


def open_population_library(*, project=None, library_dir: str | Path | None = None,
                            ict: bool = False, small: bool = False,
                            progress: ProgressFn | None = None):
    """The reference library a Face Space is built from: ``library_dir`` if given, else the
    library stored in ``project`` (a :class:`Project`), else the ICT population (``ict``),
    else the built-in library (``small``: its 4-person test variant)."""
    from app.io import library_io

    if library_dir is not None:
        return library_io.load_library(library_dir)
    if project is not None and project.get_value(library_io.PROJECT_KEY) is not None:
        return library_io.load_library_from_project(project)
    if ict:
        from app.datasets import dataset

        d = dataset("ict-facekit")
        if d is None:
            raise UserError("ict-facekit data not found: set VISEME_STUDIO_DATA or place "
                            "../shared/data/ict-facekit beside the checkout")
        return library_io.build_ict_library(d, small=small, progress=progress)
    return library_io.build_default_library(small=small, progress=progress)


def face_space_from_library(library, *, texture_size: int | None = 256,
                            n_components: int | None = None,
                            n_texture_components: int | None = None,
                            progress: ProgressFn | None = None) -> FaceSpace:
    """Build the Face Space of every face of ``library`` (textures at ``texture_size``)."""
    pop = population_from_library(library, texture_size=texture_size,
                                  progress=sub_progress(progress, 0.0, 0.6))
    space = build_face_space(pop, n_components=n_components,
                             n_texture_components=n_texture_components,
                             progress=sub_progress(progress, 0.6, 1.0))
    space.source = (f"{len(library.persons)} faces of the reference library on "
                    f"{library.template_name}")
    space.template_ref = dict(library.meta.get("template_ref") or {"kind": "builtin"})
    return space


# ------------------------------------------------------------------------------------- storage
def _space_arrays(prefix: str, s: LinearSpace) -> dict[str, np.ndarray]:
    out = {f"{prefix}mean": s.mean, f"{prefix}components": s.components, f"{prefix}sd": s.sd,
           f"{prefix}explained": s.explained}
    for n, a in s.attributes.items():
        out[f"{prefix}attr__{n}__direction"] = a.direction
        out[f"{prefix}attr__{n}__predictor"] = a.predictor
    return out


def _space_meta(s: LinearSpace) -> dict:
    return {n: {"spec": a.spec.__dict__, "mean": a.mean, "sd": a.sd}
            for n, a in s.attributes.items()}


def save_face_space(space: FaceSpace, path: str | Path) -> Path:
    """Write ``space`` to ``path`` (.npz) atomically; returns the path."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION,
            "template": {**getattr(space, "template_ref", {"kind": "builtin"}),
                         "name": space.template.name.split(":", 1)[0],
                         "n_vertices": int(space.template.n_vertices)},
            "ids": space.ids, "reference_ids": space.reference_ids,
            "layout": [[n, int(k)] for n, k in space.layout],
            "texture_size": list(space.texture_size) if space.texture_size else None,
            "source": space.source,
            "shape_attributes": _space_meta(space.shape),
            "texture_attributes": _space_meta(space.texture) if space.texture else None}
    arrays = {"metadata": np.array(json.dumps(meta)),
              "coefficients": space.coefficients, "reference_skins": space.reference_skins,
              **_space_arrays("shape__", space.shape)}
    for k, v in space.labels.items():
        arrays[f"label__{k}"] = v
    if space.texture is not None:
        arrays.update(_space_arrays("texture__", space.texture))
        arrays["texture_coefficients"] = space.texture_coefficients
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _load_space(z, prefix: str, attrs: dict, path: Path) -> LinearSpace:
    def get(name: str) -> np.ndarray:
        key = prefix + name
        if key not in z:
            raise InputFileError(path, "missing", field=key)
        a = z[key]
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise InputFileError(path, "contains NaN or infinite values", field=key)
        return a

    s = LinearSpace(mean=get("mean"), components=get("components"), sd=get("sd"),
                    explained=get("explained"))
    k = s.sd.size
    if s.mean.ndim != 1 or s.sd.ndim != 1 or s.explained.shape != (k,) or s.mean.size == 0:
        raise InputFileError(path, f"mean {s.mean.shape}, sd {s.sd.shape} and explained "
                             f"{s.explained.shape} must be vectors, sd and explained of one "
                             f"length", field=prefix + "mean")
    if s.components.shape != (k, s.mean.size):
        raise InputFileError(path, f"shape {s.components.shape} does not fit {k} components of "
                             f"dimension {s.mean.size}", field=prefix + "components")
    for n, d in (attrs or {}).items():
        spec = AttributeSpec.from_dict(d["spec"])
        a = Attribute(spec=spec, mean=float(d["mean"]), sd=float(d["sd"]),
                      direction=get(f"attr__{n}__direction"),
                      predictor=get(f"attr__{n}__predictor"))
        if a.direction.shape != (k,) or a.predictor.shape != (k,):
            raise InputFileError(path, f"attribute {str(n)[:40]!r}: direction and predictor "
                                 f"must have {k} values", field=f"{prefix}attr__{n}")
        s.attributes[str(n)] = a
    return s


def load_face_space(path: str | Path, *, template=None,
                    progress: ProgressFn | None = None) -> FaceSpace:
    """Read a Face Space file (validated; the template is resolved from its reference unless
    given)."""
    path = Path(path)
    if not path.exists():
        raise InputFileError(path, "no such Face Space file (make one with 'face-space build "
                             "--out')")
    report(progress, 0.0, "reading the Face Space")
    from app.guarded import NpzReader, json_text_array

    with NpzReader(path, "a Face Space file") as z:     # regular file, checked headers
        if "metadata" not in z:
            raise InputFileError(path, "not a Face Space file (no metadata)", field="metadata")
        meta = json_text_array(z, "metadata")
        data = {k: z.get(k, kinds="biuf", finite=True) for k in z.files if k != "metadata"}
    if not isinstance(meta, dict):
        raise InputFileError(path, "expected a JSON object", field="metadata")
    if meta.get("format") != FORMAT:
        raise InputFileError(path, f"not a Face Space file (format {meta.get('format')!r:.40})",
                             field="format")
    if meta.get("format_version") != FORMAT_VERSION:
        raise InputFileError(path, f"format_version {meta.get('format_version')!r:.40} is not "
                             f"supported (this program reads {FORMAT_VERSION})",
                             field="format_version")
    ref = meta.get("template")
    if not isinstance(ref, dict) or not isinstance(ref.get("n_vertices"), int):
        raise InputFileError(path, "expected the template's reference (kind, n_vertices)",
                             field="template")
    if template is None:
        from app.io.library_io import resolve_template

        template = resolve_template(ref, path)[0]
    if ref["n_vertices"] != template.n_vertices:
        raise InputFileError(path, f"built on a template with {ref['n_vertices']} "
                             f"vertices, the template has {template.n_vertices}",
                             field="template")
    try:
        shape = _load_space(data, "shape__", meta["shape_attributes"], path)
        texture = (_load_space(data, "texture__", meta["texture_attributes"], path)
                   if meta.get("texture_size") else None)
        layout = [(str(n), int(k)) for n, k in meta["layout"]]
        texture_size = None
        if meta.get("texture_size"):
            texture_size = tuple(int(x) for x in meta["texture_size"])
            if len(texture_size) != 2 or not all(8 <= x <= 8192 for x in texture_size):
                raise ValueError(f"texture_size {texture_size} (expected 2 sizes in 8..8192)")
        ids = [str(i) for i in meta["ids"]]
        reference_ids = [str(i) for i in meta["reference_ids"]]
        coefficients = data["coefficients"]
        reference_skins = data["reference_skins"]
        if coefficients.ndim != 2 or coefficients.shape != (len(ids), shape.sd.size):
            raise ValueError(f"coefficients {coefficients.shape} for {len(ids)} persons and "
                             f"{shape.sd.size} components")
        if reference_skins.shape != (len(reference_ids), template.n_vertices, 3):
            raise ValueError(f"reference_skins {reference_skins.shape} for "
                             f"{len(reference_ids)} persons of {template.n_vertices} vertices")
        for name, a, bound in (("coefficients", coefficients, 1e6),
                               ("reference_skins", reference_skins, MAX_COORD_MM),
                               ("shape__mean", shape.mean, MAX_COORD_MM),
                               ("shape__sd", shape.sd, 1e6)):
            if np.abs(a).max(initial=0.0) > bound:
                raise InputFileError(path, f"values up to {np.abs(a).max():.3g}, beyond "
                                           f"{bound:g}: damaged file", field=name)
        if shape.sd.min(initial=0.0) < 0:
            raise InputFileError(path, "a negative standard deviation", field="shape__sd")
        space = FaceSpace(
            template=template, ids=ids, layout=layout, shape=shape,
            texture=texture, texture_size=texture_size, coefficients=coefficients,
            texture_coefficients=data.get("texture_coefficients"),
            reference_ids=reference_ids, reference_skins=reference_skins,
            labels={k[len("label__"):]: v for k, v in data.items() if k.startswith("label__")},
            source=str(meta.get("source", ""))[:1000])
    except InputFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as err:
        raise InputFileError(path, f"malformed Face Space: {type(err).__name__}: "
                                   f"{str(err)[:120]}") from None
    if 3 * sum(k for _, k in layout) != shape.mean.size:
        raise InputFileError(path, "the shape layout does not fit the shape space", field="layout")
    space.template_ref = {k: v for k, v in meta["template"].items() if k in ("kind", "path")}
    report(progress, 1.0, "read")
    return space
