"""Template files: one ``.npz`` (arrays) with a JSON metadata string, loaded with
``allow_pickle=False`` and validated.

Layout (format ``viseme-studio-template``, version 1):

``metadata``            0-d unicode array: JSON with ``format``, ``format_version``, ``name``,
                        ``units``, ``axes``, ``source``, ``feature_points`` (name -> index),
                        ``regions`` (names), ``parts`` (name -> ``color``, ``follows``, ``opacity``,
                        ``shown``),
                        ``jaw`` (``glide_per_rad``)
``vertices`` ``faces`` ``uv`` ``texture`` (optional)
``region__<name>``      int64 indices
``part__<name>__vertices`` / ``part__<name>__faces``
``jaw__pivot_left`` ``jaw__pivot_right`` ``jaw__weights``

Saving is atomic (temporary file in the same folder, then ``os.replace``) and byte-for-byte
deterministic (fixed zip timestamps, fixed member order), so regenerating the built-in template
gives an identical file.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.head.template import JawModel, Part, Template, TemplateInvalid

FORMAT = "viseme-studio-template"
FORMAT_VERSION = 1
_REPO = Path(__file__).resolve().parent.parent.parent
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def builtin_template_path() -> Path:
    """``resources/template/generic_head.npz`` of this checkout."""
    return _REPO / "resources" / "template" / "generic_head.npz"


def template_to_arrays(t: Template) -> dict[str, np.ndarray]:
    """All arrays of a template file, in file order (names sorted, so that the bytes do not
    depend on dict order), including the ``metadata`` JSON string."""
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "name": t.name,
        "units": t.units,
        "axes": t.axes,
        "source": t.source,
        "feature_points": {k: int(v) for k, v in t.feature_points.items()},
        "regions": sorted(t.regions),
        # "shown" only when False: files of templates that show every part stay byte-identical
        "parts": {n: {"color": [float(c) for c in p.color], "follows": p.follows,
                      "opacity": float(p.opacity), **({} if p.shown else {"shown": False})}
                  for n, p in t.parts.items()},
        "jaw": {"glide_per_rad": float(t.jaw.glide_per_rad)},
        "has_texture": t.texture is not None,
    }
    arrays: dict[str, np.ndarray] = {
        "metadata": np.array(json.dumps(meta, sort_keys=True)),
        "vertices": np.ascontiguousarray(t.vertices, dtype=np.float64),
        "faces": np.ascontiguousarray(t.faces, dtype=np.int64),
        "uv": np.ascontiguousarray(t.uv, dtype=np.float64),
    }
    if t.texture is not None:
        arrays["texture"] = np.ascontiguousarray(t.texture, dtype=np.uint8)
    for k, v in sorted(t.regions.items()):
        arrays[f"region__{k}"] = np.ascontiguousarray(v, dtype=np.int64)
    for n, p in sorted(t.parts.items()):
        arrays[f"part__{n}__vertices"] = np.ascontiguousarray(p.vertices, dtype=np.float64)
        arrays[f"part__{n}__faces"] = np.ascontiguousarray(p.faces, dtype=np.int64)
    arrays["jaw__pivot_left"] = np.asarray(t.jaw.pivot_left, dtype=np.float64)
    arrays["jaw__pivot_right"] = np.asarray(t.jaw.pivot_right, dtype=np.float64)
    arrays["jaw__weights"] = np.ascontiguousarray(t.jaw.weights, dtype=np.float64)
    return arrays


def save_template(t: Template, path) -> None:
    """Write ``t`` to ``path`` (``.npz``) atomically and deterministically.

    Raises :class:`app.model.head.template.TemplateInvalid` (a ValueError) if ``t`` is inconsistent;
    nothing is written then.
    """
    t.validate()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = template_to_arrays(t)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                for key, arr in arrays.items():
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
                    info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = 0o644 << 16
                    zf.writestr(info, buf.getvalue(), compresslevel=9)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


#: The largest coordinate a template vertex may have (mm): a head is about 300 mm across.
MAX_COORD_MM = 1e4
#: The largest side of a template texture (pixels).
MAX_TEXTURE_SIDE = 16384


def load_template(path) -> Template:
    """Read and validate a template file; raises :class:`InputFileError` naming the file, the
    field and the problem (missing, truncated, foreign or inconsistent files). Every array is
    checked before it is allocated (dtype, axes, size) and after (finite, coordinates within
    :data:`MAX_COORD_MM`, integer face and region indices, an 8-bit RGB texture)."""
    from app.guarded import NpzReader

    path = Path(path)
    if not path.exists():
        raise InputFileError(path, "no such file")
    if path.is_dir():
        raise InputFileError(path, "is a folder, not a template file (.npz)")
    with NpzReader(path, "a template file (.npz)", max_bytes=4 << 30) as npz:
        try:
            return _from_npz(path, npz)
        except TemplateInvalid as err:
            raise InputFileError(path, err.problem, field=err.field) from None


_KINDS = {"float": "fiu", "index": "iu"}


def _get(path: Path, npz, key: str, field: str | None = None, *, kind: str = "float",
         shape: tuple | None = None, ndim: int | None = None) -> np.ndarray:
    """One array of the template file, checked (see :func:`load_template`)."""
    f = field or key
    a = npz.get(key, kinds=_KINDS[kind], shape=shape, ndim=ndim, field=f, finite=True)
    if kind == "float" and a.size and np.abs(a).max() > MAX_COORD_MM:
        raise InputFileError(path, f"values up to {np.abs(a).max():.3g}: coordinates must lie "
                                   f"within +-{MAX_COORD_MM:g} mm", field=f)
    if kind == "index" and a.size and (a.min() < 0 or a.max() >= 2**31):
        raise InputFileError(path, "indices must lie in [0, 2^31)", field=f)
    return a.astype(np.float64) if kind == "float" else a.astype(np.int64)


def _from_npz(path: Path, npz) -> Template:
    from app.guarded import json_text_array

    if "metadata" not in npz.files:
        raise InputFileError(path, "not a Viseme Studio template (no 'metadata' entry)")
    meta = json_text_array(npz, "metadata")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputFileError(path, f"not a Viseme Studio template (format is "
                             f"{meta.get('format') if isinstance(meta, dict) else None!r:.60})",
                             field="metadata.format")
    ver = meta.get("format_version")
    if type(ver) is not int or ver > FORMAT_VERSION or ver < 1:
        raise InputFileError(path, f"unsupported format version {ver!r:.20} (this program "
                             f"reads 1..{FORMAT_VERSION})", field="metadata.format_version")
    for key, typ in (("name", str), ("feature_points", dict), ("regions", list), ("parts", dict),
                     ("jaw", dict)):
        if not isinstance(meta.get(key), typ):
            raise InputFileError(path, f"missing or not a {typ.__name__}", field=f"metadata.{key}")
    if meta.get("units", "mm") != "mm":
        raise InputFileError(path, f"units must be 'mm', got {meta.get('units')!r:.40}",
                             field="metadata.units")
    texture = None
    if meta.get("has_texture"):
        texture = npz.get("texture", kinds="u", ndim=3, field="texture")
        if texture.dtype != np.uint8 or texture.shape[2] != 3 or min(texture.shape[:2]) < 1 \
                or max(texture.shape[:2]) > MAX_TEXTURE_SIDE:
            raise InputFileError(path, f"must be an (h, w, 3) uint8 RGB image of at most "
                                       f"{MAX_TEXTURE_SIDE} pixels a side, got {texture.dtype} "
                                       f"{texture.shape}", field="texture")
    parts = {}
    for name, pm in meta["parts"].items():
        if not isinstance(pm, dict):
            raise InputFileError(path, "must be an object", field=f"metadata.parts.{name}")
        color = pm.get("color", [0.8, 0.8, 0.8])
        if not (isinstance(color, list) and len(color) == 3
                and all(isinstance(c, int | float) and not isinstance(c, bool) for c in color)):
            raise InputFileError(path, "must be three numbers", field=f"parts.{name}.color")
        opacity = pm.get("opacity", 1.0)
        if not (isinstance(opacity, int | float) and not isinstance(opacity, bool)
                and 0.0 < opacity <= 1.0):
            raise InputFileError(path, f"must be a number in (0, 1], got {opacity!r:.30}",
                                 field=f"parts.{name}.opacity")
        follows = pm.get("follows", "skull")
        if not isinstance(follows, str):
            raise InputFileError(path, "must be 'skull' or 'jaw'", field=f"parts.{name}.follows")
        shown = pm.get("shown", True)
        if not isinstance(shown, bool):
            raise InputFileError(path, f"must be true or false, got {shown!r:.30}",
                                 field=f"parts.{name}.shown")
        parts[name] = Part(name=name,
                           vertices=_get(path, npz, f"part__{name}__vertices",
                                         f"parts.{name}.vertices", shape=(None, 3)),
                           faces=_get(path, npz, f"part__{name}__faces", f"parts.{name}.faces",
                                      kind="index", ndim=2),
                           color=tuple(float(c) for c in color), follows=follows,
                           opacity=float(opacity), shown=shown)
    glide = meta["jaw"].get("glide_per_rad")
    if isinstance(glide, bool) or not isinstance(glide, int | float) or not abs(glide) <= 1e3:
        raise InputFileError(path, "must be a number of mm per rad within +-1000",
                             field="jaw.glide_per_rad")
    fps = {}
    for k, v in meta["feature_points"].items():
        if not isinstance(v, int) or isinstance(v, bool):
            raise InputFileError(path, "must be an integer vertex index",
                                 field=f"feature_points.{k}")
        fps[k] = v
    for k in meta["regions"]:
        if not isinstance(k, str):
            raise InputFileError(path, "region names must be strings", field="metadata.regions")
    jaw = JawModel(pivot_left=_get(path, npz, "jaw__pivot_left", "jaw.pivot_left", shape=(3,)),
                   pivot_right=_get(path, npz, "jaw__pivot_right", "jaw.pivot_right", shape=(3,)),
                   glide_per_rad=float(glide),
                   weights=_get(path, npz, "jaw__weights", "jaw.weights", ndim=1))
    t = Template(
        name=meta["name"][:200],
        vertices=_get(path, npz, "vertices", shape=(None, 3)),
        faces=_get(path, npz, "faces", kind="index", ndim=2),
        uv=_get(path, npz, "uv", shape=(None, 2)),
        texture=texture,
        feature_points=fps,
        regions={k: _get(path, npz, f"region__{k}", f"regions.{k}", kind="index", ndim=1)
                 for k in meta["regions"]},
        parts=parts,
        jaw=jaw,
        units="mm",
        axes=str(meta.get("axes", ""))[:1000],
        source=str(meta.get("source", ""))[:1000],
    )
    t.validate()
    return t


def _freeze(t: Template) -> Template:
    """Make every array of ``t`` read-only, so a shared cached template cannot be changed by
    accident (an in-place edit raises ``ValueError: assignment destination is read-only``)."""
    arrays = [t.vertices, t.faces, t.uv, t.texture, t.jaw.pivot_left, t.jaw.pivot_right,
              t.jaw.weights, *t.regions.values()]
    for part in t.parts.values():
        arrays += [part.vertices, part.faces]
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return t


@lru_cache(maxsize=1)
def _cached_builtin(mtime_ns: int) -> Template:
    return _freeze(load_template(builtin_template_path()))


def load_builtin_template() -> Template:
    """The built-in generic head (cached; reloaded if the file changes). Its arrays are read-only:
    copy before modifying."""
    p = builtin_template_path()
    if not p.exists():
        raise InputFileError(p, "built-in template missing; run 'python scripts/build_template.py'")
    return _cached_builtin(p.stat().st_mtime_ns)
