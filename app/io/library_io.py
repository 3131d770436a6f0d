"""Storage of the reference library (``docs/library.md`` is the reference for the format).

A library is stored compactly: one JSON document (format ``viseme-studio-library``, version 1)
with the seeds, label, shape coefficients, texture parameters and speaking style of every person,
and the prompt sentences with their phone timings. Shapes are rebuilt from the coefficients on
load (and checked against a stored per-person checksum), textures and performances are derived
on demand. The document lives either in a library folder (``<folder>/library.json``, written
atomically) or inside a project (:func:`save_library_to_project`, value key ``library``).

Templates are referenced, not copied: ``"builtin"`` (the generic head), ``"ict"`` (the ICT Face
Model, rebuilt from ``../shared/data/ict-facekit`` or ``$VISEME_STUDIO_DATA``), or ``"file"``
(a template file, by path).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.io.atomic import atomic_write_text
from app.model.common.progress import ProgressFn, report, sub_progress
from app.model.studio.articulation import Style
from app.model.studio.library import (
    STYLE_FACE_SHARE,
    AnatomyModel,
    IdentityModel,
    Library,
    Person,
    Sentence,
    build_library,
)

FORMAT = "viseme-studio-library"
FORMAT_VERSION = 1
FILE_NAME = "library.json"
PROJECT_KEY = "library"
CHECK_TOLERANCE_MM = 1e-3        # per-person mean |coordinate| difference allowed on reload


# ------------------------------------------------------------------------------------ templates
def resolve_template(ref: dict, where: Path | str = "<library>"):
    """(template, shape_model, rig) for a stored template reference ``{"kind": ..., ...}``."""
    kind = ref.get("kind")
    if kind == "builtin":
        from app.io.template_io import load_builtin_template

        t = load_builtin_template()
        return t, None, None
    if kind == "file":
        from app.io.template_io import load_template

        if not ref.get("path") or not isinstance(ref["path"], str) or len(ref["path"]) > 4096:
            raise InputFileError(where, "built on a template file whose path was not recorded; "
                                 "pass the template explicitly", field="template.path")
        t = load_template(ref["path"])
        return t, None, None
    if kind == "ict":
        from app.datasets import dataset

        d = dataset("ict-facekit")
        if d is None:
            raise InputFileError(where, "this library is built on the ICT Face Model, whose data "
                                 "is not here (set VISEME_STUDIO_DATA or place "
                                 "../shared/data/ict-facekit)", field="template")
        return ict_inputs(d)
    raise InputFileError(where, f"unknown template kind {kind!r} (builtin, file or ict)",
                         field="template.kind")


_ICT_CACHE: dict[str, tuple] = {}


def ict_inputs(ict_dir: str | Path):
    """(template, IdentityModel, ArkitRig) for the ICT Face Model in ``ict_dir`` (cached).

    The template comes from :func:`app.io.ict.load_ict_template`; its skin and part vertices are
    matched to the ICT vertex list by position, so the 100 identity modes and the ARKit
    expression shapes (cm in the file) are taken for exactly those vertices, in mm.
    """
    from scipy.spatial import cKDTree

    from app.io.ict import load_ict_template
    from app.model.studio.arkit_rig import ArkitRig, jaw_full_angle, load_arkit_mapping

    ict_dir = Path(ict_dir)
    npz_path = ict_dir / "ict_face_model_light.npz" if ict_dir.is_dir() else ict_dir
    key = str(npz_path.resolve())
    if key in _ICT_CACHE:
        return _ICT_CACHE[key]
    template = load_ict_template(npz_path)
    from app.guarded import NpzReader

    with NpzReader(npz_path, "the ICT Face Model (.npz)", max_bytes=4 << 30) as z:
        for k in ("neutral", "identity_deltas", "expression_deltas", "expression_names"):
            if k not in z:
                raise InputFileError(npz_path, "not an ICT Face Model file", field=k)
        neutral = z.get("neutral", kinds="fiu", shape=(None, 3), finite=True) * 10.0
        ident = z.get("identity_deltas", kinds="fiu", shape=(None, len(neutral), 3), finite=True)
        expr_names = [str(n) for n in z.get("expression_names", kinds="U", ndim=1)]
        expr = z.get("expression_deltas", kinds="fiu", shape=(len(expr_names), len(neutral), 3),
                     finite=True)
    tree = cKDTree(neutral)

    def match(points: np.ndarray, what: str) -> np.ndarray:
        d, idx = tree.query(np.asarray(points, dtype=float))
        if d.size and float(d.max()) > 0.05:
            raise InputFileError(npz_path, f"{what}: {int((d > 0.05).sum())} vertices of the ICT "
                                 "template are not vertices of the model file", field="neutral")
        return idx

    skin_idx = match(template.vertices, "skin")
    modes = np.asarray(ident[:, skin_idx], dtype=np.float64) * 10.0
    part_modes = {name: np.asarray(ident[:, match(p.vertices, name)], dtype=np.float64) * 10.0
                  for name, p in template.parts.items()}
    mapping = load_arkit_mapping()
    wanted = sorted({n for shapes in mapping.values() for n in shapes})
    shapes = {n: np.asarray(expr[expr_names.index(n)][skin_idx], dtype=np.float64) * 10.0
              for n in wanted if n in expr_names}
    if "jawOpen" not in shapes:
        raise InputFileError(npz_path, "the model has no 'jawOpen' expression",
                             field="expression_names")
    fps = template.feature_points
    lip_mid = (fps["2.2"], fps["2.3"]) if "2.2" in fps and "2.3" in fps else None
    rig = ArkitRig(shapes=shapes, jaw_full_rad=jaw_full_angle(template, shapes["jawOpen"]),
                   mapping=mapping, lip_mid=lip_mid)
    out = (template, IdentityModel(template, modes, part_modes), rig)
    _ICT_CACHE.clear()
    _ICT_CACHE[key] = out
    return out


def build_ict_library(ict_dir: str | Path, *, n_faces: int = 40, n_reference: int = 10,
                      seed: int = 0, small: bool = False,
                      progress: ProgressFn | None = None,
                      style_face_share: float = STYLE_FACE_SHARE) -> Library:
    """The same population built from the ICT Face Model (identity modes + ARKit expressions)."""
    report(progress, 0.0, "loading the ICT Face Model")
    template, model, rig = ict_inputs(ict_dir)
    lib = build_library(template, n_faces=n_faces, n_reference=n_reference, seed=seed,
                        small=small, progress=sub_progress(progress, 0.3, 1.0),
                        shape_model=model, rig=rig, texture_size=(256, 256),
                        style_face_share=style_face_share)
    lib.meta["template_ref"] = {"kind": "ict"}
    return lib


def build_default_library(*, small: bool = False, seed: int = 0, template=None,
                          progress: ProgressFn | None = None,
                          style_face_share: float = STYLE_FACE_SHARE) -> Library:
    """The built-in library on the built-in template (``small``: the test variant;
    ``style_face_share``: how much of the speaking style follows the face, see
    :func:`app.model.studio.library.build_library`)."""
    from app.io.template_io import load_builtin_template

    builtin = load_builtin_template()
    if template is None:
        template = builtin
    if template is builtin or (template.name == builtin.name
                               and template.n_vertices == builtin.n_vertices):
        ref = {"kind": "builtin"}
    else:
        src = getattr(template, "source", "")
        ref = {"kind": "file", "path": src} if src and Path(src).exists() else {"kind": "file"}
    lib = build_library(template, small=small, seed=seed, progress=progress,
                        texture_size=None if small else (512, 512),
                        style_face_share=style_face_share)
    lib.meta["template_ref"] = ref
    return lib


# ------------------------------------------------------------------------------------ documents
def _shape_check(shape: np.ndarray) -> list[float]:
    return [round(float(v), 4) for v in np.asarray(shape, dtype=float).mean(axis=0)] + [
        round(float(np.abs(shape).mean()), 4)]


def library_to_json(lib: Library) -> dict:
    """The compact JSON document of a library (deterministic: same library, same text)."""
    ref = dict(lib.meta.get("template_ref") or {"kind": "builtin"})
    persons = []
    for p in lib.persons:
        persons.append({
            "id": p.id, "gender": float(p.gender), "gender_label": p.gender_label,
            "age": float(p.age), "is_reference": bool(p.is_reference),
            "roundness": float(p.roundness),
            "coefficients": [float(c) for c in p.coefficients],
            "bumps": [[float(x) for x in row] for row in p.bumps],
            "texture": {k: (int(v) if k == "seed" else float(v)) for k, v in p.texture_params.items()},
            "style": p.style.to_dict(),
            "shape_check": _shape_check(p.shape),
        })
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "template": {**ref, "name": lib.template_name,
                     "n_vertices": int(lib.template.n_vertices)},
        "seed": int(lib.seed),
        "small": bool(lib.small),
        "shape_model": lib.shape_model.kind,
        "rig": lib.rig.name,
        "texture_size": list(lib.texture_size) if lib.texture_size else None,
        "units": "mm",
        "axes": "x: person's left, y: up, z: forward (face looks along +z)",
        "persons": persons,
        "sentences": [s.to_json() for s in lib.sentences],
        "build": {k: v for k, v in lib.meta.items()
                  if k in ("n_faces", "n_reference", "style_face_share")},
    }


def _need(doc: dict, key: str, kind, where: Path | str, field: str | None = None):
    if key not in doc:
        raise InputFileError(where, "missing", field=field or key)
    v = doc[key]
    if not isinstance(v, kind) or isinstance(v, bool) and kind in (int, float, (int, float)):
        raise InputFileError(where, f"expected {getattr(kind, '__name__', kind)}, got "
                             f"{type(v).__name__}", field=field or key)
    if isinstance(v, float) and not math.isfinite(v):
        raise InputFileError(where, "not a finite number", field=field or key)
    return v


#: Plausible ranges of the style fields (dimensionless, jaw_bias rad, timing_jitter_s s);
#: a field not listed here must lie within +-1000.
STYLE_BOUNDS = {"amplitude": (0.05, 5.0), "speed": (0.05, 5.0), "asymmetry": (-1.0, 1.0),
                "rounding": (0.0, 1.0), "jaw_bias": (-0.5, 0.5), "token_jitter": (0.0, 1.0),
                "timing_jitter_s": (0.0, 0.2)}
#: The texture parameters every person carries, with their ranges ("seed": an integer).
TEXTURE_BOUNDS = {"tone": (0.0, 1.0), "redness": (0.0, 1.0), "blotch": (0.0, 1.0),
                  "freckles": (0.0, 1.0), "moles": (0.0, 100.0), "brow_darkness": (0.0, 1.0),
                  "beard": (0.0, 1.0), "lines": (0.0, 1.0), "seed": (0, 2**31 - 1)}
#: The longest prompt a library may hold (s).
MAX_SENTENCE_S = 3600.0


def _check_style(d: dict, where, f: str) -> dict:
    from app.guarded import number

    for k in d:
        lo, hi = STYLE_BOUNDS.get(k, (-1e3, 1e3))
        number(d, k, where, lo=lo, hi=hi, prefix=f)
    return d


def _check_texture(d: dict, where, f: str) -> dict:
    from app.guarded import integer, number

    out = {}
    for k, (lo, hi) in TEXTURE_BOUNDS.items():
        out[k] = (integer(d, k, where, lo=lo, hi=hi, prefix=f) if k == "seed"
                  else number(d, k, where, lo=lo, hi=hi, prefix=f))
    for k in d:
        if k not in out:
            out[k] = number(d, k, where, lo=-1e3, hi=1e3, prefix=f)
    return out


def _check_sentence(d, where, f: str) -> None:
    """The shape of one sentence entry (times bounded), before Sentence.from_json reads it."""
    from app.guarded import array, numbers, string

    if not isinstance(d, dict):
        raise InputFileError(where, "expected an object", field=f)
    string(d, "id", where, prefix=f, max_len=200)
    string(d, "text", where, prefix=f, max_len=10_000)
    for key in ("phones", "words"):
        for i, e in enumerate(array(d, key, where, prefix=f, default=[], max_len=100_000)):
            if not (isinstance(e, list) and len(e) == 3 and isinstance(e[0], str)
                    and len(e[0]) <= 200):
                raise InputFileError(where, "expected [label, start s, end s]",
                                     field=f"{f}.{key}[{i}]")
            numbers(e[1:], where, f"{f}.{key}[{i}]", lo=0.0, hi=MAX_SENTENCE_S)


def library_from_json(doc: dict, where: Path | str = "<library>", *, template=None,
                      check: bool = True) -> Library:
    """Rebuild a :class:`Library` from its document (validating every field; shapes derived
    again from the coefficients and, with ``check``, compared with the stored checksums)."""
    if not isinstance(doc, dict):
        raise InputFileError(where, "not a JSON object")
    if doc.get("format") != FORMAT:
        raise InputFileError(where, f"not a reference library (format {doc.get('format')!r})",
                             field="format")
    version = doc.get("format_version")
    if version != FORMAT_VERSION:
        raise InputFileError(where, f"format_version {version!r} is not supported (this program "
                             f"reads {FORMAT_VERSION})", field="format_version")
    ref = _need(doc, "template", dict, where)
    if template is None:
        template, shape_model, rig = resolve_template(ref, where)
    else:
        shape_model = rig = None
    n = int(_need(ref, "n_vertices", int, where, "template.n_vertices"))
    if n != template.n_vertices:
        raise InputFileError(where, f"built on a template with {n} vertices, but the template "
                             f"has {template.n_vertices}; rebuild the library", field="template")
    kind = _need(doc, "shape_model", str, where)
    if shape_model is None:
        if kind != "anatomy":
            raise InputFileError(where, f"shape model {kind!r} needs its own template data",
                                 field="shape_model")
        shape_model = AnatomyModel(template)
    if rig is None:
        from app.model.studio.actions import TemplateRig

        rig = TemplateRig(template)
    persons: list[Person] = []
    raw = _need(doc, "persons", list, where)
    if not raw:
        raise InputFileError(where, "no persons", field="persons")
    from app.guarded import array, integer, number, numbers, obj, string

    ids: set[str] = set()
    for i, d in enumerate(raw):
        f = f"persons[{i}]"
        if not isinstance(d, dict):
            raise InputFileError(where, "expected an object", field=f)
        pid = string(d, "id", where, prefix=f, max_len=200)
        if not pid or pid in ids:
            raise InputFileError(where, f"person ids must be unique and not empty ({pid!r:.40})",
                                 field=f + ".id")
        ids.add(pid)
        gender = number(d, "gender", where, prefix=f, lo=0.0, hi=1.0)
        age = number(d, "age", where, prefix=f, lo=0.0, hi=130.0, lo_open=True, hi_open=True)
        roundness = number(d, "roundness", where, prefix=f, lo=-10.0, hi=10.0, default=0.0)
        expected = getattr(shape_model, "modes", None)
        n_coef = expected.shape[0] if expected is not None else len(shape_model.basis)
        coef = np.array(numbers(array(d, "coefficients", where, prefix=f), where,
                                f + ".coefficients", lo=-1e3, hi=1e3), dtype=float)
        if coef.size != n_coef:
            raise InputFileError(where, f"expected {n_coef} finite coefficients, got {coef.size}",
                                 field=f + ".coefficients")
        rows = [numbers(b, where, f"{f}.bumps[{k}]", lo=-1e4, hi=1e4, length=4)
                for k, b in enumerate(array(d, "bumps", where, prefix=f, default=[],
                                            max_len=10_000))]
        bumps = np.array(rows, dtype=float).reshape(-1, 4)
        if bumps.size and (bumps[:, 0].min() < 0 or bumps[:, 0].max() >= n
                           or np.any(bumps[:, 0] != np.round(bumps[:, 0]))):
            raise InputFileError(where, "bump centre is not a vertex index", field=f + ".bumps")
        if bumps.size and (np.abs(bumps[:, 1]).max() > 50.0 or bumps[:, 2].min() < 0.1
                           or bumps[:, 2].max() > 1000.0):
            raise InputFileError(where, "bumps are (vertex, amplitude within +-50 mm, sigma "
                                        "0.1 to 1000 mm, 0)", field=f + ".bumps")
        style_d = _check_style(obj(d, "style", where, prefix=f), where, f + ".style")
        tex = _check_texture(obj(d, "texture", where, prefix=f), where, f + ".texture")
        try:
            style = Style.from_dict(style_d)
        except (TypeError, ValueError) as err:
            raise InputFileError(where, f"malformed style: {err}", field=f + ".style") from err
        p = Person(id=pid, gender=gender, age=age,
                   is_reference=bool(d.get("is_reference", False)), shape=np.zeros((0, 3)),
                   style=style, coefficients=coef, bumps=bumps,
                   roundness=roundness, texture_params=tex)
        p.shape = shape_model.shape(p)
        if not np.all(np.isfinite(p.shape)):
            raise InputFileError(where, "the face rebuilt from its coefficients is not finite",
                                 field=f + ".coefficients")
        if check and "shape_check" in d:
            stored = np.array(numbers(d["shape_check"], where, f + ".shape_check", lo=-1e6,
                                      hi=1e6), dtype=float)
            now = np.array(_shape_check(p.shape))
            if stored.shape != now.shape or np.abs(stored - now).max() > CHECK_TOLERANCE_MM:
                raise InputFileError(where, f"person {p.id}: the shape rebuilt from its "
                                     "coefficients does not match the stored checksum (built by "
                                     "another version of the face model?); rebuild the library",
                                     field=f + ".shape_check")
        persons.append(p)
    raw_sentences = _need(doc, "sentences", list, where)
    for i, sd in enumerate(raw_sentences):
        _check_sentence(sd, where, f"sentences[{i}]")
    sentences = [Sentence.from_json(sd, where, f"sentences[{i}]")
                 for i, sd in enumerate(raw_sentences)]
    ts = doc.get("texture_size")
    if ts is not None:
        if not (isinstance(ts, list) and len(ts) == 2 and all(
                type(x) is int and 8 <= x <= 8192 for x in ts)):
            raise InputFileError(where, f"expected null or [height, width] of 8..8192 pixels, "
                                        f"got {ts!r:.60}", field="texture_size")
    seed = integer(doc, "seed", where, lo=0, hi=2**63 - 1, default=0)
    small = doc.get("small", False)
    if not isinstance(small, bool):
        raise InputFileError(where, "expected true or false", field="small")
    build = obj(doc, "build", where, default={})
    for k in ("n_faces", "n_reference"):
        if k in build:
            integer(build, k, where, lo=1, hi=100_000, prefix="build")
    lib = Library(template_name=str(ref.get("name", template.name))[:200], template=template,
                  shape_model=shape_model, rig=rig, persons=persons, sentences=sentences,
                  seed=seed, small=small,
                  texture_size=tuple(ts) if ts else None,
                  meta={**dict(doc.get("build", {})), "template_ref":
                        {k: v for k, v in ref.items() if k in ("kind", "path")}})
    return lib


def dumps(doc: dict) -> str:
    """Stable text of a library document (one person / sentence per line, diff-friendly)."""
    head = {k: v for k, v in doc.items() if k not in ("persons", "sentences")}
    lines = ["{"]
    for k, v in head.items():
        lines.append(f"  {json.dumps(k)}: {json.dumps(v)},")
    for key in ("persons", "sentences"):
        lines.append(f'  "{key}": [')
        items = doc[key]
        for i, item in enumerate(items):
            lines.append("    " + json.dumps(item) + ("," if i + 1 < len(items) else ""))
        lines.append("  ]" + ("," if key == "persons" else ""))
    lines.append("}")
    return "\n".join(lines) + "\n"


def library_file(folder: str | Path) -> Path:
    folder = Path(folder)
    return folder if folder.suffix == ".json" else folder / FILE_NAME


def save_library(lib: Library, folder: str | Path) -> Path:
    """Write the library document to ``<folder>/library.json`` atomically; returns the path."""
    path = library_file(folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, dumps(library_to_json(lib)))
    return path


def load_library(folder: str | Path, *, template=None, check: bool = True) -> Library:
    """Read ``<folder>/library.json`` (or a ``.json`` path) and rebuild the library."""
    from app.guarded import read_json

    path = library_file(folder)
    try:
        doc = read_json(path, "a reference library (library.json)",
                        missing="no reference library here (run 'viseme-studio library build')")
    except InputFileError as err:
        if not err.problem.startswith("invalid JSON"):
            raise
        raise InputFileError(path, "not valid JSON" + err.problem.removeprefix("invalid JSON"),
                             line=err.line) from None
    return library_from_json(doc, path, template=template, check=check)


def save_library_to_project(lib: Library, project) -> None:
    """Put the library document into a project (value key ``library``)."""
    project.set_value(PROJECT_KEY, library_to_json(lib))


def load_library_from_project(project, *, template=None) -> Library:
    doc = project.get_value(PROJECT_KEY)
    where = f"{project.path or project.name}: {PROJECT_KEY}"
    if doc is None:
        raise InputFileError(where, "the project holds no reference library")
    return library_from_json(doc, where, template=template)


# ------------------------------------------------------------------------------------ reporting
def library_summary(lib: Library) -> list[str]:
    """Lines for ``library list``: persons (labels, reference flag) and sentences."""
    lines = [f"template {lib.template_name} ({lib.template.n_vertices} skin vertices), "
             f"shape model {lib.shape_model.kind}, rig {lib.rig.name}, seed {lib.seed}"
             + (", small" if lib.small else "")]
    lines.append(f"{len(lib.persons)} faces, {len(lib.references)} reference persons:")
    for p in lib.persons:
        st = p.style
        extra = (f"  style amp {st.amplitude:.2f} speed {st.speed:.2f} asym {st.asymmetry:+.2f} "
                 f"round {st.rounding:.2f}") if p.is_reference else ""
        lines.append(f"  {p.id:7s} {p.gender_label:6s} age {p.age:5.1f}  roundness "
                     f"{p.roundness:+.2f}  tone {p.texture_params.get('tone', 0):.2f}"
                     + (" reference" if p.is_reference else "") + extra)
    lines.append(f"{len(lib.sentences)} sentences:")
    for s in lib.sentences:
        n_ph = sum(1 for lab, _, _ in s.phones if lab != "SIL")
        lines.append(f"  {s.id} [{s.split:7s}] {s.duration:5.2f} s {n_ph:3d} phones  {s.text}")
    return lines


def measure_build(*, small: bool = False, seed: int = 0, template=None, tmp_dir=None,
                  derive_all: bool = False) -> dict:
    """Build (timed), save (timed) and reload the library; figures for ``library stats``.
    ``derive_all``: also time deriving every texture and every performance of every reference
    person (everything the compact document stands for, except the capture renders)."""
    import tempfile

    from app.model.studio.library import simulate_performance

    if template is None:
        from app.io.template_io import load_builtin_template

        template = load_builtin_template()
    t0 = time.perf_counter()
    lib = build_default_library(small=small, seed=seed, template=template)
    t_build = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(dir=tmp_dir) as d:
        t0 = time.perf_counter()
        path = save_library(lib, d)
        t_save = time.perf_counter() - t0
        size = path.stat().st_size
        t0 = time.perf_counter()
        load_library(d, template=template)
        t_load = time.perf_counter() - t0
    ref = lib.references[0]
    t0 = time.perf_counter()
    tex = ref.texture
    t_tex = time.perf_counter() - t0
    t0 = time.perf_counter()
    frames = 0
    for s in lib.sentences:
        frames += simulate_performance(lib, ref.id, s.id).n_frames
    t_sim = time.perf_counter() - t0
    speech_s = sum(s.duration for s in lib.sentences)
    full = {}
    if derive_all:
        t0 = time.perf_counter()
        for p in lib.persons:
            _ = p.texture
        full["all_textures_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        n_perf = 0
        for p in lib.references:
            for s in lib.sentences:
                simulate_performance(lib, p.id, s.id)
                n_perf += 1
        full["all_performances_s"] = time.perf_counter() - t0
        full["n_performances"] = n_perf
    return {**full,
        "faces": len(lib.persons), "reference_persons": len(lib.references),
        "sentences": len(lib.sentences), "speech_seconds_per_person": round(speech_s, 2),
        "build_s": t_build, "save_s": t_save, "load_s": t_load, "disk_bytes": size,
        "texture_s": t_tex, "texture_shape": list(tex.shape),
        "simulate_s_per_person": t_sim, "frames_per_person": frames,
        "simulate_ms_per_frame": 1000.0 * t_sim / max(frames, 1),
    }


def default_library_dir() -> Path:
    """Where ``library build`` writes by default: ``~/.local/share/viseme-studio/library``."""
    return Path.home() / ".local" / "share" / "viseme-studio" / "library"

