"""The speech model a performance is animated with: a Viseme Space and the reference visemes.

:func:`default_speech_model` gives the one built from the built-in reference library (all ten
reference persons, the train sentences, from the painted dots as a capture session measures
them), so ``viseme-studio animate`` works with no project. Building it takes tens of seconds,
so it is cached in the user's cache folder (``$VISEME_STUDIO_CACHE`` or
``~/.cache/viseme-studio``) under a key made of the library document and the source of the code
that builds it: a change to either rebuilds it. :func:`save_speech_model` /
:func:`load_speech_model` write and read that ``.npz`` (atomic; ``allow_pickle=False``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.io.atomic import atomic_open
from app.model.common.progress import ProgressFn, report, sub_progress

FORMAT = "viseme-studio.speech-model"
_CODE = ("app/model/viseme_space/space.py", "app/model/viseme_space/training.py",
         "app/model/viseme_space/warp.py", "app/model/viseme_space/lip_model.py",
         "app/model/viseme_space/targets.py",
         "app/model/studio/library.py", "app/model/studio/articulation.py",
         "app/model/studio/actions.py")
_ROOT = Path(__file__).resolve().parents[2]


def cache_dir() -> Path:
    env = os.environ.get("VISEME_STUDIO_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "viseme-studio"


def save_speech_model(space, visemes, path: str | Path) -> Path:
    """Write a Viseme Space and its :class:`VisemeSet` to ``path`` (.npz, atomic)."""
    persons = visemes.person_ids
    names = visemes.viseme_names()
    d = space.n_components
    means = np.zeros((len(persons), len(names), d))
    covs = np.zeros((len(persons), len(names), d, d))
    counts = np.zeros((len(persons), len(names)), dtype=np.int64)
    for i, p in enumerate(persons):
        for j, v in enumerate(names):
            pt = visemes.persons[p][v]
            means[i, j], covs[i, j], counts[i, j] = pt.mean, pt.cov, pt.n_samples
    keys = visemes.target_names()
    t_means = np.zeros((len(persons), len(keys), d))
    t_covs = np.zeros((len(persons), len(keys), d, d), dtype=np.float32)
    t_counts = np.zeros((len(persons), len(keys)), dtype=np.int64)
    for i, p in enumerate(persons):
        for j, k in enumerate(keys):
            pt = visemes.targets[p][k]
            t_means[i, j], t_covs[i, j], t_counts[i, j] = pt.mean, pt.cov, pt.n_samples
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, format=np.array(FORMAT), components=space.components,
                            mean=space.mean, names=np.array(space.names),
                            info=np.array(json.dumps(space.info, default=str)),
                            persons=np.array(persons), visemes=np.array(names),
                            viseme_means=means, viseme_covs=covs, viseme_counts=counts,
                            target_names=np.array(keys, dtype="U32"), target_means=t_means,
                            target_covs=t_covs, target_counts=t_counts)
    return path


def load_speech_model(path: str | Path):
    """(VisemeSpace, VisemeSet) from a file written by :func:`save_speech_model`."""
    from app.guarded import NpzReader, json_text_array
    from app.model.viseme_space.space import VisemePoint, VisemeSet, VisemeSpace

    path = Path(path)
    try:
        with NpzReader(path, "a speech model") as z:        # regular file, checked headers
            if "format" not in z or str(z.get("format", kinds="U")) != FORMAT:
                raise InputFileError(path, "not a viseme-studio speech model")
            info = json_text_array(z, "info")
            if not isinstance(info, dict):
                raise InputFileError(path, "expected a JSON object", field="info")
            space = VisemeSpace(components=z.get("components", kinds="f", finite=True),
                                mean=z.get("mean", kinds="f", finite=True),
                                names=tuple(str(s) for s in z.get("names", kinds="U", ndim=1)),
                                info=info)
            persons = [str(s) for s in z["persons"]]
            names = [str(s) for s in z["visemes"]]
            means = z.get("viseme_means", kinds="f", ndim=3, finite=True)
            covs = z.get("viseme_covs", kinds="f", ndim=4, finite=True)
            counts = z.get("viseme_counts", kinds="iu", ndim=2)
            targets = None
            if "target_names" in z:                       # phoneme targets (issue 20)
                keys = [str(s) for s in z["target_names"]]
                t_means = z.get("target_means", kinds="f", ndim=3, finite=True)
                t_covs = z.get("target_covs", kinds="f", ndim=4, finite=True)
                t_counts = z.get("target_counts", kinds="iu", ndim=2)
                if t_means.shape[:2] != (len(persons), len(keys)) \
                        or t_covs.shape[:2] != t_means.shape[:2] \
                        or t_counts.shape != t_means.shape[:2]:
                    raise InputFileError(path, "target arrays do not fit the persons",
                                         field="target_means")
                targets = {p: {k: VisemePoint(t_means[i, j], t_covs[i, j].astype(np.float64),
                                              int(t_counts[i, j]))
                               for j, k in enumerate(keys)} for i, p in enumerate(persons)}
        d = means.shape[2]
        if means.shape[:2] != (len(persons), len(names)) or covs.shape != means.shape + (d,) \
                or counts.shape != means.shape[:2]:
            raise InputFileError(path, f"viseme arrays {means.shape}, {covs.shape}, "
                                       f"{counts.shape} do not fit {len(persons)} persons and "
                                       f"{len(names)} visemes", field="viseme_means")
    except InputFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError) as err:
        raise InputFileError(path, f"cannot read the speech model: {type(err).__name__}: "
                                   f"{str(err)[:100]}") from None
    vis = VisemeSet({p: {v: VisemePoint(means[i, j], covs[i, j], int(counts[i, j]))
                         for j, v in enumerate(names)} for i, p in enumerate(persons)},
                    targets or {})
    return space, vis


def _key(library) -> str:
    from app.io.library_io import dumps, library_to_json

    h = hashlib.sha1(dumps(library_to_json(library)).encode())
    # the template's content too: the persons' shapes, lips and jaw come from it
    t = getattr(library, "template", None)
    if t is not None:
        for a in (t.vertices, t.faces, t.jaw.weights, t.jaw.pivot_left, t.jaw.pivot_right):
            h.update(np.ascontiguousarray(a).tobytes())
        for name in sorted(t.regions):
            h.update(name.encode())
            h.update(np.ascontiguousarray(t.regions[name]).tobytes())
    for rel in _CODE:
        p = _ROOT / rel
        if p.exists():
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def default_library():
    """The built-in reference library (seed 0, deterministic, built in memory in ~0.2 s)."""
    from app.io.library_io import build_default_library

    return build_default_library()


def default_speech_model(library=None, *, progress: ProgressFn | None = None,
                         source: str = "dots"):
    """(VisemeSpace, VisemeSet) of ``library`` (default: the built-in one), built once and then
    read from the cache."""
    from app.model.viseme_space.space import build_viseme_space

    library = library or default_library()
    path = cache_dir() / f"speech-model-{source}-{_key(library)}.npz"
    if path.exists():
        try:
            report(progress, 1.0, "speech model from the cache")
            return load_speech_model(path)
        except InputFileError:
            pass                                           # a broken cache file: rebuild it
    report(progress, 0.0, "building the speech model (once; it is cached)")
    space, vis = build_viseme_space(library, sentences="train", source=source,
                                    progress=sub_progress(progress, 0.0, 0.98))
    try:
        save_speech_model(space, vis, path)
    except OSError:
        pass                                               # an unwritable cache only costs time
    report(progress, 1.0, "speech model built")
    return space, vis


def default_character(library=None):
    """The built-in default face: the library's first face that is not a reference person (so
    its visemes are personalised, not copied), with its Face Space weights on the reference
    persons from the affine projection."""
    from app.model.face_space.character import character_from_person

    library = library or default_library()
    others = [p for p in library.persons if not p.is_reference]
    if not others:
        raise ValueError("the library has no face besides its reference persons")
    return character_from_person(library, others[0].id, name="default")


def arkit_shapes_for(template) -> dict | None:
    """The ARKit expression shapes (name -> (n, 3) mm on the skin vertices) of a template that
    is the ICT Face Model (its ``source`` names it), read from the ICT data set found by
    :func:`app.datasets.dataset`; None for any other template or when the data is absent."""
    if not str(getattr(template, "source", "")).startswith("ICT Face Model"):
        return None
    from scipy.spatial import cKDTree

    from app.datasets import dataset

    folder = dataset("ict-facekit")
    if folder is None:
        return None
    from app.guarded import NpzReader

    path = folder / "ict_face_model_light.npz"
    with NpzReader(path, "the ICT Face Model (.npz)", max_bytes=4 << 30) as z:
        for key in ("neutral", "expression_deltas", "expression_names"):
            if key not in z:
                raise InputFileError(path, "not an ICT Face Model file with expressions",
                                     field=key)
        neutral = z.get("neutral", kinds="fiu", shape=(None, 3), finite=True)
        neutral = neutral.astype(np.float64) * 10.0                                # cm -> mm
        names = [str(n) for n in z.get("expression_names", kinds="U", ndim=1)]
        expr = z.get("expression_deltas", kinds="fiu", shape=(len(names), len(neutral), 3),
                     finite=True)
    dist, idx = cKDTree(neutral).query(np.asarray(template.vertices, dtype=np.float64))
    if float(dist.max()) > 0.05:
        return None                         # another face on the ICT topology: not matched
    return {n: np.asarray(expr[k][idx], dtype=np.float64) * 10.0 for k, n in enumerate(names)}
