"""Viseme Space in the project document (see ``docs/project-format.md``).

Value ``viseme_space``: ``{"version": 1, "names": [16 component names], "persons": [reference
ids], "visemes": [viseme names], "info": {...build figures}}``. Arrays (float64 unless noted):

==================================  ==============  ===========================================
key                                 shape           meaning
==================================  ==============  ===========================================
``viseme_space/mixing``             (3n, 16)        mm per coordinate (the ICA modes, flattened
                                                    x, y, z per vertex)
``viseme_space/unmixing``           (16, 3n)        coordinates per mm (encoding)
``viseme_space/mean``               (n, 3)          mm, the global mean deformation
``viseme_space/pca_mixing``         (3n, 16)        mm per whitened PCA score (the PCA modes)
``viseme_space/pca_sd``             (16,)           mm, SD of each PCA score
``viseme_space/explained``          (16,)           share of the variance per PCA component
``viseme_space/rotation``           (16, 16)        ICA rotation of the whitened PCA scores
``viseme_space/viseme_means``       (P, V, 16)      SD, each person's viseme points
``viseme_space/viseme_covs``        (P, V, 16, 16)  SD^2, their covariance ellipsoids
``viseme_space/viseme_counts``      (P, V) int64    frames per viseme (0: the person lacks it)
``viseme_space/reference_neutrals`` (P, n, 3)       mm, the reference persons' neutral faces
                                                    (for Face Space weights of a character)
==================================  ==============  ===========================================
"""

from __future__ import annotations

import numpy as np

from app.errors import InputFileError
from app.io.project.document import register_value_schema
from app.model.viseme_space.space import VisemePoint, VisemeSet, VisemeSpace

KEY = "viseme_space"
VERSION = 1
_ARRAYS = ("mixing", "unmixing", "mean", "pca_mixing", "pca_sd", "explained", "rotation",
           "viseme_means", "viseme_covs", "viseme_counts", "reference_neutrals")


def _check_doc(doc) -> str | None:
    if not isinstance(doc, dict):
        return "expected an object"
    if doc.get("version") != VERSION:
        return f"version {doc.get('version')!r} is not supported (expected {VERSION})"
    for k in ("names", "persons", "visemes"):
        v = doc.get(k)
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v) or not v:
            return f"'{k}' must be a non-empty list of strings"
    if not isinstance(doc.get("info", {}), dict):
        return "'info' must be an object"
    return None


register_value_schema(KEY, _check_doc)


def save_viseme_space(project, space: VisemeSpace, visemes: VisemeSet,
                      reference_neutrals: np.ndarray) -> None:
    """Store the space, every person's visemes and the reference neutrals in ``project``.

    ``reference_neutrals`` (P, n, 3) mm, one per person of ``visemes`` in the same order.
    """
    value, arrays = viseme_space_entries(space, visemes, reference_neutrals)
    for key, arr in arrays.items():
        project.set_array(key, arr)
    project.set_value(KEY, value)


def viseme_space_entries(space: VisemeSpace, visemes: VisemeSet, reference_neutrals: np.ndarray
                         ) -> tuple[dict, dict[str, np.ndarray]]:
    """``(value, {array key: array})`` that :func:`save_viseme_space` stores (for undoable
    edits that set them one by one)."""
    persons = visemes.person_ids
    common = visemes.viseme_names()
    names = common + sorted({v for p in visemes.persons.values() for v in p} - set(common))
    k = space.n_components
    neutrals = np.asarray(reference_neutrals, dtype=np.float64)
    if neutrals.shape != (len(persons), space.n_vertices, 3):
        raise ValueError(f"reference_neutrals has shape {neutrals.shape}, expected "
                         f"({len(persons)}, {space.n_vertices}, 3)")
    means = np.zeros((len(persons), len(names), k))
    covs = np.tile(np.eye(k), (len(persons), len(names), 1, 1))
    counts = np.zeros((len(persons), len(names)), dtype=np.int64)
    for i, pid in enumerate(persons):
        for j, v in enumerate(names):
            pt = visemes.persons[pid].get(v)
            if pt is not None:
                means[i, j], covs[i, j], counts[i, j] = pt.mean, pt.cov, max(pt.n_samples, 1)
    arrays = {"mixing": space.mixing, "unmixing": space.unmixing, "mean": space.mean,
              "pca_mixing": space.pca_components.reshape(k, -1).T, "pca_sd": space.pca_sd,
              "explained": space.explained, "rotation": space.rotation,
              "viseme_means": means, "viseme_covs": covs, "viseme_counts": counts,
              "reference_neutrals": neutrals}
    value = {"version": VERSION, "names": list(space.names), "persons": persons,
             "visemes": names, "info": _json_info(space.info)}
    return value, {f"{KEY}/{name}": np.asarray(arr) for name, arr in arrays.items()}


def _json_info(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            continue
        out[str(k)] = v
    return out


def has_viseme_space(project) -> bool:
    return project.get_value(KEY) is not None


def load_viseme_space(project) -> tuple[VisemeSpace, VisemeSet, np.ndarray]:
    """``(space, visemes, reference_neutrals (P, n, 3))`` from ``project``; InputFileError
    naming the field when something is missing or inconsistent."""
    where = f"{project.path or project.name}"
    doc = project.get_value(KEY)
    if doc is None:
        raise InputFileError(where, "the project holds no Viseme Space (build it first)",
                             field=KEY)
    problem = _check_doc(doc)
    if problem:
        raise InputFileError(where, problem, field=KEY)
    arr = {}
    for name in _ARRAYS:
        a = project.get_array(f"{KEY}/{name}", None)
        if a is None:
            raise InputFileError(where, "missing", field=f"{KEY}/{name}")
        if a.dtype.kind not in "fiu":
            raise InputFileError(where, f"dtype {a.dtype}: expected numbers", field=f"{KEY}/{name}")
        if not np.all(np.isfinite(a)):
            raise InputFileError(where, "contains NaN or infinite values", field=f"{KEY}/{name}")
        arr[name] = np.asarray(a)
    names, persons, vis = doc["names"], doc["persons"], doc["visemes"]
    k = len(names)
    mix = arr["mixing"]
    if mix.ndim != 2 or mix.shape[1] != k or mix.shape[0] % 3:
        raise InputFileError(where, f"shape {mix.shape} does not fit {k} components",
                             field=f"{KEY}/mixing")
    n = mix.shape[0] // 3
    want = {"unmixing": (k, 3 * n), "mean": (n, 3), "pca_mixing": (3 * n, k), "pca_sd": (k,),
            "explained": (k,), "rotation": (k, k), "viseme_means": (len(persons), len(vis), k),
            "viseme_covs": (len(persons), len(vis), k, k),
            "viseme_counts": (len(persons), len(vis)), "reference_neutrals": (len(persons), n, 3)}
    for name, shape in want.items():
        if arr[name].shape != shape:
            raise InputFileError(where, f"shape {arr[name].shape}, expected {shape}",
                                 field=f"{KEY}/{name}")
    space = VisemeSpace(components=mix.T.reshape(k, n, 3), mean=arr["mean"], names=names,
                        unmixing=arr["unmixing"], pca_components=arr["pca_mixing"].T.reshape(
                            k, n, 3), pca_sd=arr["pca_sd"], explained=arr["explained"],
                        rotation=arr["rotation"], info=dict(doc.get("info", {})))
    sets = {}
    for i, pid in enumerate(persons):
        sets[pid] = {v: VisemePoint(arr["viseme_means"][i, j], arr["viseme_covs"][i, j],
                                    int(arr["viseme_counts"][i, j]))
                     for j, v in enumerate(vis) if arr["viseme_counts"][i, j] > 0}
    return space, VisemeSet(sets), arr["reference_neutrals"].astype(np.float64)


def stored_bytes(project) -> int:
    """Bytes of the Viseme Space arrays (uncompressed)."""
    total = 0
    for name in _ARRAYS:
        a = project.get_array(f"{KEY}/{name}", None)
        if a is not None:
            total += a.nbytes
    return total
