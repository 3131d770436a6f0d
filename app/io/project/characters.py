"""Characters in the project document (``docs/project-format.md``, section Characters).

A character ``NAME`` is stored under the key prefix ``characters/NAME/``:

=============================  ======  ===================================================
key                            kind    content
=============================  ======  ===================================================
``characters/NAME/meta``       value   ``format_version``, ``name``, ``source``,
                                       ``template`` {``name``, ``n_vertices``},
                                       ``parts`` (names), ``weights`` {person id: w} or
                                       null, ``extra`` (JSON data, e.g. labels)
``characters/NAME/skin``       array   (n, 3) float64 mm, the neutral skin
``characters/NAME/parts/P``    array   (k, 3) float64 mm, part P fitted to the skin
``characters/NAME/jaw_pivots`` array   (2, 3) float64 mm, left and right condyle pivots
``characters/NAME/texture``    array   (h, w, 3) uint8 (optional)
``characters/NAME/coefficients`` array (k,) float64 Face Space coordinates (optional)
=============================  ======  ===================================================

Faces, UVs, feature points, regions and jaw weights come from the project's template when the
character is loaded; loading checks that the character fits it (vertex and part counts), that
no coordinate is NaN and that the weights sum to one, and names the character and field that
is wrong.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.errors import InputFileError, UserError
from app.io.project.document import Project, register_array_schema, register_value_schema
from app.model.face_space.character import Character, check_name, check_weights, template_with_skin
from app.model.head.template import Template

PREFIX = "characters/"
FORMAT_VERSION = 1


def _check_meta(value) -> str | None:
    if not isinstance(value, dict):
        return "character metadata must be an object"
    for k in ("name", "template", "parts"):
        if k not in value:
            return f"missing field '{k}'"
    problem = check_name(value["name"])
    if problem:
        return f"field 'name': {problem}"
    t = value["template"]
    if not isinstance(t, dict) or not isinstance(t.get("n_vertices"), int):
        return "field 'template' must hold the template's name and n_vertices"
    if not isinstance(value["parts"], list) or not all(isinstance(p, str) for p in value["parts"]):
        return "field 'parts' must be a list of part names"
    problem = check_weights(value.get("weights"))
    if problem:
        return f"field 'weights': {problem}"
    return None


register_value_schema(PREFIX + "*/meta", _check_meta)
register_array_schema(PREFIX + "*/skin", dtypes=["float64"], shape=[None, 3],
                      description="neutral skin of a character, mm")
register_array_schema(PREFIX + "*/parts/*", dtypes=["float64"], shape=[None, 3],
                      description="a part fitted to the character's skin, mm")
register_array_schema(PREFIX + "*/jaw_pivots", dtypes=["float64"], shape=[2, 3],
                      description="jaw pivots (left, right), mm")
register_array_schema(PREFIX + "*/texture", dtypes=["uint8"], shape=[None, None, 3],
                      description="skin texture, RGB")
register_array_schema(PREFIX + "*/coefficients", dtypes=["float64"], shape=[None],
                      description="Face Space coordinates")


def _key(name: str, what: str) -> str:
    return f"{PREFIX}{name}/{what}"


def _where(project: Project, name: str) -> str:
    return f"{project.path or project.name}: character {name!r}"


def project_template(project: Project) -> Template:
    """The template the project works on (value ``template``: "builtin" or a template file,
    a Viseme Studio .npz or the ICT Face Model)."""
    from app.io.template_io import load_builtin_template, load_template

    key = str(project.get_value("template", "builtin") or "builtin")
    if key == "builtin":
        return load_builtin_template()
    path = Path(key).expanduser()
    if not path.is_absolute() and project.path is not None:
        path = Path(project.path) / path          # stored relative to the project folder
    if not path.exists():
        raise InputFileError(path, "the project's template file is missing")
    from app.io.ict import is_ict_file, load_ict_template

    if is_ict_file(path):
        return load_ict_template(path)
    return load_template(path)


def list_characters(project: Project) -> list[str]:
    """Names of the characters stored in the project, sorted."""
    names = {k[len(PREFIX):].split("/", 1)[0] for k in project.keys() if k.startswith(PREFIX)}
    return sorted(n for n in names if project.kind(_key(n, "meta")) == "value")


def character_entries(character: Character) -> dict[str, tuple[str, object]]:
    """Every project entry of ``character``: key -> ("value", data) or ("array", ndarray).
    (Used by :func:`save_character` and by undoable GUI saves.)"""
    c = character
    t = c.template
    meta = {"format_version": FORMAT_VERSION, "name": c.name, "source": c.source,
            "template": {"name": t.name.split(":", 1)[0], "n_vertices": int(t.n_vertices)},
            "parts": list(t.parts),
            "weights": None if c.weights is None else {k: float(v) for k, v in c.weights.items()},
            "extra": _json_safe(c.meta)}
    out: dict[str, tuple[str, object]] = {_key(c.name, "meta"): ("value", meta)}
    out[_key(c.name, "skin")] = ("array", np.asarray(t.vertices, dtype=np.float64))
    for n, p in t.parts.items():
        out[_key(c.name, f"parts/{n}")] = ("array", np.asarray(p.vertices, dtype=np.float64))
    out[_key(c.name, "jaw_pivots")] = ("array", np.stack([t.jaw.pivot_left, t.jaw.pivot_right]))
    if t.texture is not None:
        out[_key(c.name, "texture")] = ("array", np.asarray(t.texture, dtype=np.uint8))
    if c.coefficients is not None:
        out[_key(c.name, "coefficients")] = ("array", np.asarray(c.coefficients, np.float64))
    return out


def _json_safe(d: dict) -> dict:
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, bool | str) or v is None:
            out[str(k)] = v
        elif isinstance(v, int | float | np.integer | np.floating) and np.isfinite(float(v)):
            out[str(k)] = float(v) if isinstance(v, float | np.floating) else int(v)
        elif isinstance(v, list | tuple) and all(isinstance(x, int | float | str) for x in v):
            out[str(k)] = list(v)
        elif isinstance(v, dict):
            out[str(k)] = _json_safe(v)
    return out


def character_keys(project: Project, name: str) -> list[str]:
    """All keys stored for character ``name``."""
    p = f"{PREFIX}{name}/"
    return [k for k in project.keys() if k.startswith(p)]


def save_character(project: Project, character: Character) -> None:
    """Store ``character`` in the project (replacing one of the same name entirely)."""
    entries = character_entries(character)
    for k in character_keys(project, character.name):
        if k not in entries:
            project.delete(k)
    for k, (kind, v) in entries.items():
        if kind == "value":
            project.set_value(k, v)
        else:
            project.set_array(k, v)


def delete_character(project: Project, name: str) -> bool:
    """Remove every entry of character ``name``; False when there was none."""
    keys = character_keys(project, name)
    for k in keys:
        project.delete(k)
    return bool(keys)


def load_character(project: Project, name: str, template: Template | None = None) -> Character:
    """Character ``name`` of the project, on ``template`` (default: the project's template).

    Raises :class:`InputFileError` naming the character and the field when it is missing, was
    made on another topology, holds NaN coordinates or weights that do not sum to one.
    """
    where = _where(project, name)
    meta = project.get_value(_key(name, "meta"))
    if meta is None:
        have = list_characters(project)
        raise UserError(f"{project.path or project.name}: no character {name!r}"
                        + (f" (the project has {', '.join(have)})" if have else
                           " (the project has no characters)"))
    problem = _check_meta(meta)
    if problem:
        raise InputFileError(where, problem, field="meta")
    if template is None:
        template = project_template(project)
    n_stored = int(meta["template"]["n_vertices"])
    if n_stored != template.n_vertices:
        raise InputFileError(where, f"made on template '{meta['template'].get('name')}' with "
                             f"{n_stored} vertices, but the project's template "
                             f"'{template.name}' has {template.n_vertices}: another topology",
                             field="template")

    def arr(what: str, required: bool = True) -> np.ndarray | None:
        a = project.get_array(_key(name, what), None)
        if a is None:
            if required:
                raise InputFileError(where, "missing", field=what)
            return None
        if a.dtype.kind not in ("u" if what == "texture" else "fiu"):
            raise InputFileError(where, f"dtype {a.dtype}: expected "
                                 f"{'8-bit colours' if what == 'texture' else 'numbers'}",
                                 field=what)
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise InputFileError(where, f"{int(np.count_nonzero(~np.isfinite(a)))} NaN or "
                                 "infinite values", field=what)
        if what != "texture" and np.abs(a).max(initial=0) > 1e6:
            raise InputFileError(where, f"values up to {np.abs(a).max():.3g}: not a face in mm",
                                 field=what)
        return np.array(a)

    skin = arr("skin")
    if skin.shape != template.vertices.shape:
        raise InputFileError(where, f"shape {skin.shape}, the template's skin is "
                             f"{template.vertices.shape}", field="skin")
    if set(meta["parts"]) != set(template.parts):
        raise InputFileError(where, f"parts {sorted(meta['parts'])} differ from the template's "
                             f"{sorted(template.parts)}: another topology", field="parts")
    parts = {}
    for n, part in template.parts.items():
        v = arr(f"parts/{n}")
        if v.shape != part.vertices.shape:
            raise InputFileError(where, f"shape {v.shape}, the template's part has "
                                 f"{part.vertices.shape}", field=f"parts/{n}")
        parts[n] = v
    pivots = arr("jaw_pivots")
    texture = arr("texture", required=False)
    coef = arr("coefficients", required=False)
    t = template_with_skin(template, skin, name=f"{template.name}:{name}", texture=texture,
                           parts=parts, jaw_pivots=pivots,
                           source=str(meta.get("source", "")) or f"character {name}")
    extra = meta.get("extra") or {}
    if not isinstance(extra, dict):
        raise InputFileError(where, "expected an object", field="meta.extra")
    try:
        return Character(name=name, template=t, weights=meta.get("weights"), coefficients=coef,
                         source=str(meta.get("source", "")), meta=dict(extra))
    except ValueError as err:
        raise InputFileError(where, str(err), field="meta") from None
