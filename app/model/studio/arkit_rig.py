"""The ARKit rig of the reference-library simulator: articulatory parameters drive ARKit-named
expression shapes (the ICT Face Model) through a data table (``resources/library/arkit_mapping.json``).

Same interface as :class:`app.model.studio.actions.TemplateRig` (:class:`app.model.studio.actions.ActionRig`).
Coordinates: mm, x to the person's left, y up, z forward.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.model.studio.actions import _P, ActionRig, closure_amount
from app.model.studio.articulation import PARAMETERS

_ARKIT_RESOURCE = Path(__file__).resolve().parents[3] / "resources" / "library" / "arkit_mapping.json"


# ---------------------------------------------------------------------------------- ARKit rig
def load_arkit_mapping(path: str | Path | None = None) -> dict[str, dict[str, float]]:
    """``parameter -> {ARKit shape name: weight}`` from ``resources/library/arkit_mapping.json``."""
    path = Path(path) if path is not None else _ARKIT_RESOURCE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        mapping = {str(k): {str(n): float(w) for n, w in v.items()}
                   for k, v in data["mapping"].items()}
    except (OSError, json.JSONDecodeError, KeyError, AttributeError, TypeError, ValueError) as err:
        raise InputFileError(path, f"cannot read the ARKit mapping: {err}", field="mapping") from err
    unknown = set(mapping) - set(PARAMETERS)
    if unknown:
        raise InputFileError(path, f"unknown parameter(s) {sorted(unknown)}", field="mapping")
    return mapping


@dataclass
class ArkitRig(ActionRig):
    """Articulatory parameters -> ARKit-named expression shapes (the ICT Face Model).

    ``shapes``: name -> ``(n, 3)`` mm offsets from neutral on the template's skin vertices.
    ``jaw_full_rad``: the jaw angle that ``jawOpen = 1`` corresponds to. ``mouthClose`` closes
    the lips over an open jaw (ARKit convention): with ``lip_mid`` (the vertex indices of the
    inner upper and lower lip midpoints, FP 2.2 / 2.3) its weight is solved per frame so that at
    full closure the midpoints meet exactly, whatever the other shapes did (the shapes are
    linear); without it, it is weighted by the current ``jawOpen``. Asymmetry shifts weight
    between the ``_L`` and ``_R`` shapes.
    """

    shapes: dict[str, np.ndarray]
    jaw_full_rad: float
    mapping: dict[str, dict[str, float]] = field(default_factory=load_arkit_mapping)
    lip_mid: tuple[int, int] | None = None
    name: str = "arkit"

    def weights(self, params: np.ndarray, *, asymmetry: float = 0.0) -> dict[str, np.ndarray]:
        """ARKit shape weights ``name -> (T,)`` for ``params`` (T, P)."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        jaw_open = np.clip(params[:, _P["jaw"]] / self.jaw_full_rad, 0.0, 1.0)
        close = closure_amount(params[:, _P["lip_close"]])
        out: dict[str, np.ndarray] = {}
        for p, shapes in self.mapping.items():
            if p == "jaw":
                val = jaw_open
            elif p == "lip_close":
                val = close * jaw_open
            else:
                val = params[:, _P[p]]
            for name, wt in shapes.items():
                side = 1.0 + asymmetry if name.endswith("_L") else (
                    1.0 - asymmetry if name.endswith("_R") else 1.0)
                out[name] = out.get(name, 0.0) + wt * side * val
        return {k: np.clip(v, 0.0, 1.5) for k, v in out.items() if k in self.shapes}

    def apply(self, neutral: np.ndarray, params: np.ndarray, *, asymmetry: float = 0.0,
              vertices: np.ndarray | None = None) -> np.ndarray:
        skin = self._apply(neutral, params, asymmetry)
        return skin if vertices is None else skin[:, np.asarray(vertices, dtype=np.int64)]

    def _apply(self, neutral: np.ndarray, params: np.ndarray, asymmetry: float) -> np.ndarray:
        params = np.atleast_2d(np.asarray(params, dtype=float))
        wts = self.weights(params, asymmetry=asymmetry)
        exact = self.lip_mid is not None and "mouthClose" in self.shapes
        if exact:
            wts.pop("mouthClose", None)
        names = sorted(wts)
        w = np.stack([wts[n] for n in names], axis=1)                       # (T, k)
        d = np.stack([self.shapes[n] for n in names], axis=0)               # (k, n, 3)
        skin = np.asarray(neutral, dtype=float)[None] + np.einsum("tk,knd->tnd", w, d)
        if exact:
            iu, il = self.lip_mid
            c = self.shapes["mouthClose"]
            per_unit = float(c[iu, 1] - c[il, 1])                 # change of the gap, < 0
            if per_unit < -1e-3:
                gap = np.clip(skin[:, iu, 1] - skin[:, il, 1], 0.0, None)
                close = closure_amount(params[:, _P["lip_close"]])
                wc = np.clip(close * gap / -per_unit, 0.0, 2.0)
                skin += wc[:, None, None] * c[None]
        return skin


def jaw_full_angle(template, jaw_open_delta: np.ndarray) -> float:
    """Jaw angle (rad) equivalent to a ``jawOpen`` shape ``(n, 3)`` mm: the rotation about the
    template's jaw pivots that moves the chin (FP 2.10, else 2.1) by the same distance."""
    chin_name = "2.10" if "2.10" in template.feature_points else "2.1"
    i = template.feature_points[chin_name]
    pivot = 0.5 * (np.asarray(template.jaw.pivot_left) + np.asarray(template.jaw.pivot_right))
    r = float(np.linalg.norm(template.vertices[i] - pivot))
    d = float(np.linalg.norm(jaw_open_delta[i]))
    return float(2 * np.arcsin(min(0.99, d / (2 * max(r, 1e-6)))))
