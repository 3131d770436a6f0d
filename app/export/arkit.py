"""ARKit-52 blendshape weights in the CSV layout that iPhone face-capture apps write (Epic's Live
Link Face): for a character on the ICT Face Model topology.

Columns (the app's order): ``Timecode`` (``HH:MM:SS:FF.fff``: frame ``FF`` at the clip's rate,
``.fff`` the thousandths of a frame), ``BlendShapeCount`` (61), the 52 ARKit blendshapes
(``EyeBlinkLeft`` ... ``TongueOut``), then the head and eye rotations (``HeadYaw`` ...
``RightEyeRoll``), which are 0 here (the clips do not turn the head or the eyes).

Per frame, the weights are the non-negative ones (bounded to [0, 1], as ARKit's are) whose
combination of the ICT model's expression shapes best explains the skin's deformation in least
squares over all skin vertices. ICT's expressions are the ARKit set with left and right split;
``BrowInnerUp`` and ``CheekPuff``, single shapes in ARKit, solve as the sum of ICT's two sides;
``TongueOut`` has no ICT shape and stays 0. "Left" is the person's left in both. Since the
skin of frame ``i`` is ``neutral + sum_k w[i, k] D_k``, the solve needs only the Gram matrix of
the expression basis and its products with the clip's targets (no per-frame vertex work).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.errors import UserError
from app.export._common import ExportError, os_error, prepare_output
from app.io.atomic import atomic_open
from app.model.common.progress import ProgressFn, report

#: The Live Link Face CSV columns after ``Timecode`` and ``BlendShapeCount``.
LIVE_LINK_BLENDSHAPES = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward",
    "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight",
    "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight",
    "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft",
    "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft",
    "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft",
    "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft", "CheekSquintRight", "NoseSneerLeft",
    "NoseSneerRight", "TongueOut",
)
LIVE_LINK_ROTATIONS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                       "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
LIVE_LINK_HEADER = ("Timecode", "BlendShapeCount", *LIVE_LINK_BLENDSHAPES, *LIVE_LINK_ROTATIONS)


def ict_names_for(arkit: str) -> tuple[str, ...]:
    """ICT expression names that make up one ARKit blendshape (``EyeBlinkLeft`` ->
    ``('eyeBlink_L',)``, ``BrowInnerUp`` -> ``('browInnerUp_L', 'browInnerUp_R')``)."""
    base = arkit[0].lower() + arkit[1:]
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if base.endswith(side) and base not in ("mouthLeft", "mouthRight", "jawLeft",
                                                "jawRight"):
            return (base[: -len(side)] + suffix,)
    if base in ("browInnerUp", "cheekPuff"):
        return (base + "_L", base + "_R")
    return (base,)


def default_ict_model() -> Path | None:
    from app.datasets import dataset

    d = dataset("ict-facekit")
    return None if d is None else d / "ict_face_model_light.npz"


def arkit_basis(ict_model: str | Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(ARKit names with an ICT shape, basis (k, n, 3) mm, ICT skin faces (m, 4))``."""
    from app.io.ict import load_ict_expressions

    names, deltas, faces = load_ict_expressions(ict_model)
    index = {n: i for i, n in enumerate(names)}
    out_names, basis = [], []
    for a in LIVE_LINK_BLENDSHAPES:
        parts = ict_names_for(a)
        if all(p in index for p in parts):
            out_names.append(a)
            basis.append(np.sum([deltas[index[p]] for p in parts], axis=0))
    return out_names, np.stack(basis).astype(np.float64), faces


def check_ict_topology(character, faces: np.ndarray, where: str | Path) -> None:
    """Raise :class:`ExportError` unless ``character`` is on the ICT skin topology."""
    same = (character.n_vertices == int(faces.max()) + 1 if faces.size else False) and \
        character.faces.shape == faces.shape and np.array_equal(character.faces, faces)
    if not same:
        raise ExportError(where, f"ARKit weights need a character on the ICT Face Model "
                                 f"topology; {character.name!r} has {character.n_vertices} "
                                 f"skin vertices and {len(character.faces)} faces (ICT: "
                                 f"{int(faces.max()) + 1} and {len(faces)}); export feature "
                                 f"points (.csv) or a .glb instead")


def solve_arkit_weights(clip, basis: np.ndarray,
                        progress: ProgressFn | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame weights (T, k) in [0, 1] of ``basis`` (k, n, 3) that best explain the skin
    deformation of ``clip`` in least squares, and the RMS residual per frame (T,) mm."""
    from scipy.linalg import cho_factor, cho_solve, solve_triangular
    from scipy.optimize import lsq_linear

    k = basis.shape[0]
    b2 = basis.reshape(k, -1)
    d2 = np.asarray(clip.target_deltas, dtype=np.float64).reshape(len(clip.target_names), -1)
    gram = b2 @ b2.T + 1e-9 * np.eye(k)          # (k, k)
    cross = b2 @ d2.T                             # (k, m)
    dd = d2 @ d2.T                                # (m, m)
    r = np.linalg.cholesky(gram).T                # gram = r^T r
    n_vals = b2.shape[1]
    out = np.zeros((clip.n_frames, k))
    resid = np.zeros(clip.n_frames)
    cf = cho_factor(gram)
    for i, w in enumerate(np.asarray(clip.weights, dtype=np.float64)):
        rhs = cross @ w                           # B^T d
        y = solve_triangular(r, rhs, trans="T")  # r^-T B^T d
        a = cho_solve(cf, rhs)
        if a.min() < -1e-9 or a.max() > 1.0 + 1e-9:
            a = lsq_linear(r, y, bounds=(0.0, 1.0), method="bvls").x
        a = np.clip(a, 0.0, 1.0) + 0.0           # + 0.0: no "-0" in the file
        out[i] = a
        sq = w @ dd @ w - 2 * a @ rhs + a @ gram @ a  # ||B a - d||^2
        resid[i] = np.sqrt(max(sq, 0.0) / (n_vals / 3))
        if i % 25 == 0:
            report(progress, 0.1 + 0.8 * (i + 1) / clip.n_frames, f"solving frame {i + 1}")
    return out, resid


def live_link_timecode(t: float, fps: float) -> str:
    """``HH:MM:SS:FF.fff`` of ``t`` seconds at ``fps`` (frame within the second, thousandths
    of a frame)."""
    t = max(0.0, float(t))
    whole = int(np.floor(t + 1e-9))
    frames = (t - whole) * fps
    ff = int(np.floor(frames + 1e-6))
    sub = int(round((frames - ff) * 1000)) % 1000
    h, rem = divmod(whole, 3600)
    m, s = divmod(rem, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.{sub:03d}"


def arkit_weights(clip, ict_model: str | Path | None = None, *, where: str | Path = "",
                  progress: ProgressFn | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T, 52) weights in :data:`LIVE_LINK_BLENDSHAPES` order and the residual (T,) mm."""
    model = Path(ict_model) if ict_model else default_ict_model()
    if model is None:
        raise UserError("ARKit export needs the ICT Face Model (ict_face_model_light.npz): "
                        "give its path, or set VISEME_STUDIO_DATA to the folder holding "
                        "ict-facekit/")
    names, basis, faces = arkit_basis(model)
    check_ict_topology(clip.character, faces, where or model)
    report(progress, 0.1, "expression basis loaded")
    w, resid = solve_arkit_weights(clip, basis, progress)
    full = np.zeros((clip.n_frames, len(LIVE_LINK_BLENDSHAPES)))
    for j, n in enumerate(names):
        full[:, LIVE_LINK_BLENDSHAPES.index(n)] = w[:, j]
    return full, resid


def export_arkit_csv(clip, path: str | Path, *, ict_model: str | Path | None = None,
                     progress: ProgressFn | None = None) -> Path:
    """Write the ARKit-52 weights of ``clip`` in the Live Link Face CSV layout (see the module
    docstring). ``ict_model``: the ICT Face Model ``.npz`` (default: the shared data's)."""
    path = prepare_output(path)
    weights, _ = arkit_weights(clip, ict_model, where=path, progress=progress)
    rows = [",".join(LIVE_LINK_HEADER)]
    zeros = ",".join(["0"] * len(LIVE_LINK_ROTATIONS))
    count = len(LIVE_LINK_BLENDSHAPES) + len(LIVE_LINK_ROTATIONS)
    for t, w in zip(clip.times, weights):
        vals = ",".join(f"{x:.6f}" for x in w)
        rows.append(f"{live_link_timecode(t, clip.fps)},{count},{vals},{zeros}")
    try:
        with atomic_open(path, "w") as f:
            f.write("\n".join(rows) + "\n")
    except OSError as err:
        raise os_error(path, err) from None
    report(progress, 1.0, "CSV written")
    return path
