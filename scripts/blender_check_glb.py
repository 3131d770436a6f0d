"""Import a GLB exported by Viseme Studio into Blender (headless, the ``bpy`` module) and report
what Blender made of it, as one JSON line on stdout (prefixed ``RESULT ``):

shape keys of the skin and tongue, the action(s) and their frame ranges, and, for the frames
asked, the largest distance (mm) between Blender's evaluated vertices (shape keys and the jaw
animation applied) and the positions Viseme Studio expects (an ``.npz`` with ``frames`` (k,),
``skin`` (k, n, 3) mm and optionally ``<part>`` (k, m, 3) mm, in our axes; ``<name>__used``
the indices of the vertices that lie on a face, since Blender's importer drops the others).

Run with the Python that has ``bpy`` (scripts/setup.sh installs it into .tools/bpy-venv when
VISEME_STUDIO_BLENDER=1)::

    .tools/bpy-venv/bin/python scripts/blender_check_glb.py out/hello.glb --fps 25 \
        [--expect expected.npz]
"""

from __future__ import annotations

import argparse
import json
import sys

import bpy  # noqa: F401  (Blender as a Python module)
import numpy as np


def _fcurve_count(action) -> int:
    if hasattr(action, "fcurves") and not hasattr(action, "layers"):
        return len(action.fcurves)                      # Blender < 4.4
    n = 0
    for layer in action.layers:                         # slotted actions (4.4+)
        for strip in layer.strips:
            for bag in strip.channelbags:
                n += len(bag.fcurves)
    return n


def _world_vertices_mm(obj, depsgraph) -> np.ndarray:
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    co = co.reshape(-1, 3)
    m = np.array(ev.matrix_world)
    world = co @ m[:3, :3].T + m[:3, 3]
    # Blender is z-up; the glTF importer maps glTF (x, y, z) to Blender (x, -z, y)
    return np.column_stack([world[:, 0], world[:, 2], -world[:, 1]]) * 1000.0


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("glb")
    ap.add_argument("--fps", type=float, required=True)
    ap.add_argument("--expect", help=".npz of expected positions (see the docstring)")
    args = ap.parse_args(argv)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    # the importer places keys at time x fps x fps_base (sic, Blender 5.0): keep fps_base 1
    scene.render.fps = int(round(args.fps))
    scene.render.fps_base = 1.0
    bpy.ops.import_scene.gltf(filepath=args.glb)

    out: dict = {"blender": bpy.app.version_string, "objects": {}, "actions": {}}
    for obj in bpy.data.objects:
        info = {"type": obj.type, "parent": obj.parent.name if obj.parent else None,
                "animated": bool(obj.animation_data and obj.animation_data.action)}
        keys = obj.data.shape_keys if obj.type == "MESH" else None
        if keys is not None:
            info["shape_keys"] = [k.name for k in keys.key_blocks]
            info["shape_keys_animated"] = bool(keys.animation_data
                                               and keys.animation_data.action)
        out["objects"][obj.name] = info
    for action in bpy.data.actions:
        out["actions"][action.name] = {"frame_range": list(action.frame_range),
                                       "fcurves": _fcurve_count(action)}

    if args.expect:
        exp = np.load(args.expect)
        errors: dict[str, list[float]] = {}
        for k, frame in enumerate(exp["frames"]):
            scene.frame_set(int(frame))
            dg = bpy.context.evaluated_depsgraph_get()
            for name in exp.files:
                if name == "frames" or name.endswith("__used") or name not in bpy.data.objects:
                    continue
                got = _world_vertices_mm(bpy.data.objects[name], dg)
                want = exp[name][k]
                if f"{name}__used" in exp.files:  # the importer drops vertices on no face
                    want = want[exp[f"{name}__used"]]
                err = (float(np.max(np.linalg.norm(got - want, axis=1)))
                       if got.shape == want.shape else float("inf"))
                errors.setdefault(name, []).append(err)
        out["max_error_mm"] = {k: max(v) for k, v in errors.items()}
    print("RESULT " + json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
