"""Performances in a project: several per project, each a JSON value plus its curves array.

Keys: ``performances/<name>`` (the :class:`~app.model.animation.performance.PerformanceDoc` as JSON,
validated by a registered value schema) and ``performances/<name>/curves`` (the generated
Viseme Space curves, float64 (T, d)). Saving the project is atomic, so a performance is never
half-written.
"""

from __future__ import annotations

import numpy as np

from app.errors import InputFileError, UserError
from app.io.project.document import Project, register_array_schema, register_value_schema
from app.model.animation.performance import PerformanceDoc, check_performance_json

PREFIX = "performances/"

register_value_schema(PREFIX + "*", lambda v: None if not isinstance(v, dict) or "format" not in v
                      else check_performance_json(v))
register_array_schema(PREFIX + "*/curves", dtypes=("float64",), shape=(None, None),
                      description="generated Viseme Space curves (T, d)")


def _key(name: str) -> str:
    if not name or "/" in name:
        raise UserError(f"performance name {name!r} must be non-empty and without '/'")
    return PREFIX + name


def list_performances(project: Project) -> list[str]:
    """Names of the performances stored in ``project``, sorted."""
    return sorted(k[len(PREFIX):] for k in project.value_keys()
                  if k.startswith(PREFIX) and "/" not in k[len(PREFIX):])


def save_performance(project: Project, doc: PerformanceDoc) -> None:
    """Store ``doc`` (replacing one of the same name); the project is saved by the caller."""
    key = _key(doc.name)
    project.set_value(key, doc.to_json())
    if doc.curves is not None:
        project.set_array(key + "/curves", np.asarray(doc.curves, dtype=np.float64))
    else:
        project.delete(key + "/curves")


def load_performance(project: Project, name: str) -> PerformanceDoc:
    key = _key(name)
    value = project.get_value(key)
    where = project.path or project.name
    if value is None and key in project.value_keys():
        raise InputFileError(where, "the performance is empty (null)", field=key)
    if value is None:
        have = list_performances(project)
        raise UserError(f"{where}: the project has no performance {name!r}"
                        + (f"; it has {', '.join(have)}" if have else ""))
    curves = project.get_array(key + "/curves", None)
    if curves is not None and (curves.dtype.kind != "f" or curves.ndim != 2
                               or not np.all(np.isfinite(curves))):
        raise InputFileError(project.path or project.name, "expected finite (T, d) numbers",
                             field=key + "/curves")
    try:
        return PerformanceDoc.from_json(value, None if curves is None else np.array(curves))
    except UserError as err:
        raise InputFileError(project.path or project.name, str(err), field=key) from None


def delete_performance(project: Project, name: str) -> bool:
    key = _key(name)
    project.delete(key + "/curves")
    return project.delete(key)
