"""Figures of Viseme Space (issue "Measured"): locality of modes, reconstruction of held-out
frames, and personalisation by leaving one reference person out.

All errors are Euclidean vertex distances in mm, on the template's ``face`` region ("face") and
its ``lips`` region ("lips"); the lip vertex error of a frame is its largest lip-vertex distance.
"""

from __future__ import annotations

import numpy as np

from app.model.common.progress import ProgressFn, report, sub_progress
from app.model.viseme_space.regions import face_regions, mode_locality
from app.model.viseme_space.space import (
    VisemeSpace,
    face_space_weights,
    fit_viseme_space,
    viseme_frames,
)


def _idx(template, name: str) -> np.ndarray:
    r = template.regions.get(name)
    return np.arange(template.n_vertices) if r is None or not len(r) else np.asarray(r)


def locality_table(space: VisemeSpace, template) -> list[dict]:
    """Per component: ICA name, most-moved region and its share of the mode's displacement
    energy; the same for the PCA mode of the same rank; the mode's largest displacement (mm)."""
    regions = face_regions(template)
    rows = []
    for k in range(space.n_components):
        r_ica, s_ica = mode_locality(space.components[k], regions)
        r_pca, s_pca = mode_locality(space.pca_components[k], regions)
        rows.append({"k": k, "name": space.names[k], "ica_region": r_ica, "ica_share": s_ica,
                     "pca_region": r_pca, "pca_share": s_pca,
                     "max_mm": float(np.linalg.norm(space.components[k], axis=1).max()),
                     "pca_explained": float(space.explained[k])})
    return rows


def reconstruction_errors(space: VisemeSpace, data: list, template) -> dict[str, float]:
    """Errors of ``decode(encode(d))`` against the deformations ``d`` of ``data``
    (``list[PersonFrames]``, e.g. held-out sentences): mean and 95th percentile on the face and
    the lips, and the lip vertex error."""
    face, lips = _idx(template, "face"), _idx(template, "lips")
    ef, el = [], []
    for d in data:
        x = d.deformations.astype(np.float64)
        e = np.linalg.norm(space.reconstruct(x) - x, axis=-1)
        ef.append(e[:, face])
        el.append(e[:, lips])
    f, lp = np.concatenate(ef), np.concatenate(el)
    return {"frames": int(f.shape[0]), "face_mean_mm": float(f.mean()),
            "face_p95_mm": float(np.percentile(f, 95)), "lips_mean_mm": float(lp.mean()),
            "lips_p95_mm": float(np.percentile(lp, 95)),
            "lip_vertex_error_mm": float(lp.max(axis=1).mean())}


def true_visemes(frames) -> dict[str, np.ndarray]:
    """A person's visemes measured directly: the mean deformation (n, 3) mm of the frames each
    viseme point is made of (:func:`app.model.viseme_space.space.viseme_frames`)."""
    sel = viseme_frames(frames.visemes, frames.takes)
    return {v: frames.deformations[i].astype(np.float64).mean(axis=0) for v, i in sel.items()
            if len(i)}


def personalisation_loo(data: list, template, *, seed: int = 0, min_frames: int = 2,
                        missing: str = "error", progress: ProgressFn | None = None) -> dict:
    """Leave each reference person out in turn: build Viseme Space on the others, predict the
    person's visemes from its Face Space weights on the others' neutral faces, and compare with
    its true visemes (:func:`true_visemes`). Baselines: the plain mean of the others' visemes and
    the visemes of the single most similar person (smallest RMS distance between neutral faces
    over the face region). A variant for diagnosis, not the method of the SPEC: the weights
    clipped at zero and renormalised (a convex instead of an affine combination).

    Returns ``{"persons": [...], "methods": {method: {"lips_mm": mean over persons and visemes,
    "face_mm": ...}}, "per_person": [...]}``.
    """
    face, lips = _idx(template, "face"), _idx(template, "lips")
    methods = ("personalised", "mean of others", "most similar", "weights clipped >= 0")
    acc = {m: {"lips": [], "face": []} for m in methods}
    per_person = []
    for i, held in enumerate(data):
        others = [d for j, d in enumerate(data) if j != i]
        space, vis = fit_viseme_space(others, template, seed=seed, min_frames=min_frames,
                                      missing=missing,
                                      progress=sub_progress(progress, i / len(data),
                                                            (i + 0.9) / len(data)))
        ids = [d.person_id for d in others]
        neutrals = np.stack([d.neutral for d in others])
        w = face_space_weights(neutrals, ids, held.neutral, vertices=face)
        rms = np.sqrt(((neutrals[:, face] - held.neutral[face]) ** 2).sum(-1).mean(-1))
        nearest = ids[int(np.argmin(rms))]
        clipped = {k: max(v, 0.0) for k, v in w.items()}
        total = sum(clipped.values()) or 1.0
        preds = {"personalised": vis.personalise(w),
                 "weights clipped >= 0": vis.personalise({k: v / total
                                                          for k, v in clipped.items()}),
                 "mean of others": vis.personalise({pid: 1.0 / len(ids) for pid in ids}),
                 "most similar": vis.copy_from(nearest)}
        truth = true_visemes(held)
        row = {"person": held.person_id, "nearest": nearest,
               "weights_min": float(min(w.values())), "weights_max": float(max(w.values()))}
        for m in methods:
            el, ef = [], []
            for v, true_def in truth.items():
                p = preds[m].get(v)
                if p is None:
                    continue
                e = np.linalg.norm(space.decode(p.mean) - true_def, axis=-1)
                el.append(e[lips].mean())
                ef.append(e[face].mean())
            acc[m]["lips"].extend(el)
            acc[m]["face"].extend(ef)
            row[m] = {"lips_mm": float(np.mean(el)), "face_mm": float(np.mean(ef))}
        per_person.append(row)
        report(progress, (i + 1) / len(data), f"left out {held.person_id}")
    return {"persons": [d.person_id for d in data],
            "methods": {m: {"lips_mm": float(np.mean(acc[m]["lips"])),
                            "face_mm": float(np.mean(acc[m]["face"]))} for m in methods},
            "per_person": per_person}
