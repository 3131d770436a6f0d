"""glTF 2.0 binary (``.glb``) export of an :class:`~app.model.animation.clip.AnimationClip`.

Scene (units: metres, as glTF wants; our axes are glTF's: +y up, +z forward, +x the person's
left)::

    <clip name>                      root node
      skin                           the character's skin: mesh with morph targets
      eyeball_l, upper_teeth, ...    the parts that stay with the skull
      jaw                            animated rotation + translation (the JawModel transform)
        lower_teeth, lower_gums      the parts that follow the jaw
        tongue                       with two morph targets: tongue_tip, tongue_back

Two layouts of the skin animation:

* ``baked=False`` (default): the clip's morph targets (the 16 Viseme Space modes, emotion
  shapes ...) are the mesh's morph targets, named in ``mesh.extras.targetNames`` (Blender makes
  them shape keys of those names), and the per-frame weights are a LINEAR weight animation.
  Signed weights or weights above 1 (Viseme Space coordinates are both) are kept in [0, 1] by
  a mirror target ``<name>_neg`` and a per-target scale (``mesh.extras.targetSources``), since
  Blender's importer and several engines clamp weights to [0, 1]
  (:func:`unit_range_targets`; ``unit_weights=False`` writes the clip's targets as they are).
* ``baked=True``: one morph target per frame holding that frame's skin (``frame_00000`` ...)
  and a weight animation that is one-hot at each frame, LINEAR in between. This is the
  "morph target sequence" layout (three.js ``AnimationClip.CreateFromMorphTargetSequence``,
  MD2-style vertex animation): it needs no knowledge of the modes, plays in any glTF 2.0
  viewer and in Blender (a shape key per frame), and at most two targets are non-zero at any
  time, so it also plays on renderers that cap the number of active morph targets (often 4
  or 8). The weights are a sparse accessor, so the file grows linearly with the frame count.
  Texture-based vertex animation (VAT) needs a custom shader per engine, so it is not used.

Colours: the skin's texture (or plain colour) and each part's colour are the materials' base
colours; the inside of the mouth (the cavity darkening towards the throat, the teeth with a gum
band, the gums and tongue in shade) is a per-vertex ``COLOR_0`` of factors that glTF multiplies
with them, as the app's renderer does (:mod:`app.model.head.interior`).

Keys are at the clip's frame times (s); time 0 is the start of the audio. When the clip has
audio longer than the frames, a last key at the end of the audio holds the final pose, so the
animation lasts as long as the sound. The scene's ``extras`` hold fps, the audio file name and
duration, and the clip's viseme and word timings when it has them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib as gl

from app.export._common import audio_duration, clip_summary, jsonable, os_error, prepare_output
from app.export.gltf_builder import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    GlbBuilder,
    batch_vertex_normals,
    vertex_normals,
)
from app.io.atomic import atomic_write_bytes
from app.model.common.progress import ProgressFn, report
from app.model.head.interior import interior_shading
from app.model.head.template import quads_to_triangles
from app.model.studio.actions import posed_tongue

M_PER_MM = 0.001
SKIN_COLOR = (0.87, 0.69, 0.60)
_CHUNK = 64  # frames per batch of baked targets


def export_glb(clip, path: str | Path, *, baked: bool = False, morph_normals: bool = True,
               texture: bool = True, unit_weights: bool = True,
               progress: ProgressFn | None = None) -> Path:
    """Write ``clip`` as a GLB at ``path`` (atomically). ``baked``: one morph target per frame
    instead of the clip's targets (see the module docstring); ``morph_normals``: store normal
    deltas with each target (better shading in engines; Blender recomputes normals anyway);
    ``texture``: embed the character's texture as the skin's base colour; ``unit_weights``:
    keep every animated weight in [0, 1] (see :func:`unit_range_targets`)."""
    path = prepare_output(path)
    data = build_glb(clip, baked=baked, morph_normals=morph_normals, texture=texture,
                     unit_weights=unit_weights, progress=progress)
    try:
        atomic_write_bytes(path, data)
    except OSError as err:
        raise os_error(path, err) from None
    report(progress, 1.0, "GLB written")
    return path


def build_glb(clip, *, baked: bool = False, morph_normals: bool = True, texture: bool = True,
              unit_weights: bool = True, progress: ProgressFn | None = None) -> bytes:
    """The GLB file of ``clip`` as bytes (see :func:`export_glb`)."""
    t = clip.character
    b = GlbBuilder()
    tris = t.triangles()
    index_type = np.uint16 if t.n_vertices < 65535 else np.uint32
    rest = np.asarray(t.vertices, dtype=np.float64)
    rest_normals = vertex_normals(rest, tris)

    # ---------------------------------------------------------------- the skin
    skin_material = _skin_material(b, t, texture)
    shading = interior_shading(t, SKIN_COLOR)
    attrs = gl.Attributes(
        POSITION=b.accessor((rest * M_PER_MM).astype(np.float32), gl.VEC3, target=ARRAY_BUFFER,
                            minmax=True, name="skin_position"),
        NORMAL=b.accessor(rest_normals.astype(np.float32), gl.VEC3, target=ARRAY_BUFFER,
                          name="skin_normal"))
    if t.uv is not None and len(t.uv) == t.n_vertices:
        uv = np.column_stack([t.uv[:, 0], 1.0 - t.uv[:, 1]]).astype(np.float32)  # glTF: v down
        attrs.TEXCOORD_0 = b.accessor(uv, gl.VEC2, target=ARRAY_BUFFER, name="skin_uv")
    attrs.COLOR_0 = interior_colors(b, shading.skin_shade if texture and t.texture is not None
                                    else shading.skin_plain, "skin")
    mesh_extras: dict = {}
    weights = None
    if baked:
        target_names = [f"frame_{i:05d}" for i in range(clip.n_frames)]
        targets = _baked_targets(b, clip, rest, rest_normals, tris, morph_normals, progress)
    else:
        names, deltas, weights = list(clip.target_names), clip.target_deltas, clip.weights
        if unit_weights:
            names, deltas, weights, sources = unit_range_targets(names, deltas, weights)
            mesh_extras["targetSources"] = sources
        target_names = names
        targets = _mode_targets(b, deltas, names, rest, rest_normals, tris, morph_normals,
                                progress)
    mesh_extras["targetNames"] = target_names
    prim = gl.Primitive(attributes=attrs, material=skin_material, mode=gl.TRIANGLES,
                        indices=b.accessor(tris.astype(index_type).ravel(), gl.SCALAR,
                                           target=ELEMENT_ARRAY_BUFFER, name="skin_indices"),
                        targets=targets or None)
    skin_mesh = b.add("meshes", gl.Mesh(name="skin", primitives=[prim],
                                        weights=[0.0] * len(targets) if targets else None,
                                        extras=jsonable(mesh_extras)))
    skin_node = b.add("nodes", gl.Node(name="skin", mesh=skin_mesh))

    # ---------------------------------------------------------------- the parts
    skull_nodes, jaw_children = [], []
    tongue_node = None
    for name, part in t.parts.items():
        ptris = quads_to_triangles(part.faces)
        if len(ptris) == 0:
            continue
        pv = np.asarray(part.vertices, dtype=np.float64)
        pn = vertex_normals(pv, ptris)
        pattrs = gl.Attributes(
            POSITION=b.accessor((pv * M_PER_MM).astype(np.float32), gl.VEC3,
                                target=ARRAY_BUFFER, minmax=True, name=f"{name}_position"),
            NORMAL=b.accessor(pn.astype(np.float32), gl.VEC3, target=ARRAY_BUFFER,
                              name=f"{name}_normal"))
        if name in shading.parts:
            pattrs.COLOR_0 = interior_colors(b, shading.parts[name], name)
        ptargets, pnames = [], []
        if name == "tongue":
            for tname, tip, back in (("tongue_tip", 1.0, 0.0), ("tongue_back", 0.0, 1.0)):
                moved = posed_tongue(pv, tip, back)
                ptargets.append(_target(b, moved - pv, vertex_normals(moved, ptris) - pn
                                        if morph_normals else None, f"{name}_{tname}"))
                pnames.append(tname)
        mat = _part_material(b, part)
        pprim = gl.Primitive(attributes=pattrs, material=mat, mode=gl.TRIANGLES,
                             indices=b.accessor(ptris.astype(
                                 np.uint16 if len(pv) < 65535 else np.uint32).ravel(), gl.SCALAR,
                                 target=ELEMENT_ARRAY_BUFFER, name=f"{name}_indices"),
                             targets=ptargets or None)
        mesh = b.add("meshes", gl.Mesh(name=name, primitives=[pprim],
                                       weights=[0.0] * len(ptargets) if ptargets else None,
                                       extras={"targetNames": pnames} if pnames else {}))
        node = b.add("nodes", gl.Node(name=name, mesh=mesh))
        if name == "tongue":
            tongue_node = node
        (jaw_children if part.follows == "jaw" else skull_nodes).append(node)
    jaw_extras = {"pivot_left_m": t.jaw.pivot_left * M_PER_MM,
                  "pivot_right_m": t.jaw.pivot_right * M_PER_MM,
                  "glide_m_per_rad": t.jaw.glide_per_rad * M_PER_MM}
    jaw_node = b.add("nodes", gl.Node(name="jaw", children=jaw_children,
                                      extras=jsonable(jaw_extras)))
    root = b.add("nodes", gl.Node(name=clip.name, children=[skin_node, *skull_nodes, jaw_node]))
    summary = clip_summary(clip)
    summary["morph_layout"] = "per_frame" if baked else "modes"
    b.gltf.scenes = [gl.Scene(name=clip.name, nodes=[root], extras=jsonable(summary))]
    b.gltf.scene = 0

    # ---------------------------------------------------------------- the animation
    _animation(b, clip, weights, skin_node, len(targets), jaw_node, tongue_node)
    report(progress, 0.98, "packing GLB")
    return b.to_bytes()


# --------------------------------------------------------------------------- morph targets
def _target(b: GlbBuilder, dpos_mm: np.ndarray, dnormal: np.ndarray | None, name: str) -> dict:
    out = {"POSITION": b.accessor((np.asarray(dpos_mm) * M_PER_MM).astype(np.float32), gl.VEC3,
                                  target=ARRAY_BUFFER, minmax=True, name=f"{name}_dpos")}
    if dnormal is not None:
        out["NORMAL"] = b.accessor(np.asarray(dnormal, dtype=np.float32), gl.VEC3,
                                   target=ARRAY_BUFFER, name=f"{name}_dnormal")
    return out


def unit_range_targets(names: list[str], deltas: np.ndarray, weights: np.ndarray):
    """Rewrite morph targets so that every weight of the animation lies in [0, 1], losslessly.

    Blender's glTF importer (5.0) widens a shape key's slider range from the first key only, so
    later weights below 0 or above 1 are clamped, and several engines clamp to [0, 1] too;
    Viseme Space coordinates are signed and not bounded by 1. A target whose weights go
    negative gets a mirror target ``<name>_neg`` (delta -D); a target (or mirror) whose
    weights exceed 1 is stored scaled by its largest weight. Returns ``(names, deltas (m', n,
    3), weights (T, m'), sources)``, ``sources[j] = [clip target name, factor]`` with the
    exported delta = factor x the clip's delta (so clip weight = factor x exported weight).
    """
    w = np.asarray(weights, dtype=np.float64)
    d = np.asarray(deltas, dtype=np.float32)
    out_n, out_d, out_w, sources = [], [], [], []
    for k, name in enumerate(names):
        pos, neg = float(max(w[:, k].max(), 0.0)), float(max(-w[:, k].min(), 0.0))
        if pos > 0.0 or neg == 0.0:
            s = max(pos, 1.0)
            out_n.append(name)
            out_d.append(d[k] * s)
            out_w.append(np.clip(w[:, k], 0.0, None) / s)
            sources.append([name, s])
        if neg > 0.0:
            s = max(neg, 1.0)
            out_n.append(f"{name}_neg")
            out_d.append(d[k] * -s)
            out_w.append(np.clip(-w[:, k], 0.0, None) / s)
            sources.append([name, -s])
    return (out_n, np.stack(out_d) if out_d else d[:0], np.stack(out_w, axis=1) if out_w
            else w[:, :0], sources)


def _mode_targets(b, deltas, names, rest, rest_normals, tris, morph_normals,
                  progress) -> list[dict]:
    out = []
    m = len(names)
    for k, name in enumerate(names):
        delta = np.asarray(deltas[k], dtype=np.float64)
        dn = (vertex_normals(rest + delta, tris) - rest_normals) if morph_normals else None
        out.append(_target(b, delta, dn, f"skin_{name}"))
        report(progress, 0.9 * (k + 1) / max(m, 1), f"morph target {k + 1}/{m}")
    return out


def _baked_targets(b, clip, rest, rest_normals, tris, morph_normals, progress) -> list[dict]:
    out = []
    n_frames = clip.n_frames
    for start in range(0, n_frames, _CHUNK):
        stop = min(n_frames, start + _CHUNK)
        skins = clip.skins(start, stop).astype(np.float64)
        normals = batch_vertex_normals(skins, tris) if morph_normals else None
        for j in range(stop - start):
            dn = normals[j] - rest_normals if morph_normals else None
            out.append(_target(b, skins[j] - rest, dn, f"frame_{start + j:05d}"))
        report(progress, 0.9 * stop / n_frames, f"baking frame {stop}/{n_frames}")
    return out


# --------------------------------------------------------------------------- materials
def interior_colors(b: GlbBuilder, factors: np.ndarray, name: str) -> int:
    """A ``COLOR_0`` accessor of (n, 3) colour factors in [0, 1] (the inside of the mouth, see
    :mod:`app.model.head.interior`): glTF multiplies them with the material's base colour and
    texture, as the app's renderer does."""
    return b.accessor(np.clip(factors, 0.0, 1.0).astype(np.float32), gl.VEC3,
                      target=ARRAY_BUFFER, name=f"{name}_color")


def _skin_material(b: GlbBuilder, t, texture: bool) -> int:
    pbr = gl.PbrMetallicRoughness(metallicFactor=0.0, roughnessFactor=0.65)
    if texture and t.texture is not None:
        img = b.png_image(t.texture, "skin_texture")
        sampler = b.add("samplers", gl.Sampler(magFilter=gl.LINEAR,
                                               minFilter=gl.LINEAR_MIPMAP_LINEAR,
                                               wrapS=gl.CLAMP_TO_EDGE, wrapT=gl.CLAMP_TO_EDGE))
        tex = b.add("textures", gl.Texture(source=img, sampler=sampler, name="skin_texture"))
        pbr.baseColorTexture = gl.TextureInfo(index=tex)
    else:
        pbr.baseColorFactor = [*SKIN_COLOR, 1.0]
    return b.add("materials", gl.Material(name="skin", pbrMetallicRoughness=pbr))


def _part_material(b: GlbBuilder, part) -> int:
    pbr = gl.PbrMetallicRoughness(baseColorFactor=[*part.color, part.opacity],
                                  metallicFactor=0.0,
                                  roughnessFactor=0.25 if "eye" in part.name else 0.55)
    mat = gl.Material(name=part.name, pbrMetallicRoughness=pbr)
    if part.opacity < 1.0:
        mat.alphaMode = gl.BLEND
        mat.doubleSided = True
    return b.add("materials", mat)


# --------------------------------------------------------------------------- animation
def _key_times(clip) -> tuple[np.ndarray, np.ndarray]:
    """(keys (K,) s, frame index of each key (K,)): the frames, plus a hold key at the end
    of the audio when it outlasts them."""
    times = np.asarray(clip.times, dtype=np.float64)
    frames = np.arange(clip.n_frames)
    end = audio_duration(clip.audio)
    if end is not None and end > times[-1] + 1e-4:
        times = np.append(times, end)
        frames = np.append(frames, clip.n_frames - 1)
    return times, frames


def _animation(b, clip, weights, skin_node, n_targets, jaw_node, tongue_node) -> None:
    """The clip's animation; ``weights`` (T, n_targets) of the skin, or None for the baked
    one-hot layout."""
    keys, frames = _key_times(clip)
    n_keys = len(keys)
    t_in = b.accessor(keys.astype(np.float32), gl.SCALAR, minmax=True, name="key_times")
    samplers, channels = [], []

    def channel(node: int, path: str, output: int) -> None:
        samplers.append(gl.AnimationSampler(input=t_in, output=output,
                                            interpolation="LINEAR"))
        channels.append(gl.AnimationChannel(sampler=len(samplers) - 1,
                                            target=gl.AnimationChannelTarget(node=node,
                                                                             path=path)))

    if n_targets:
        if weights is None:
            idx = np.arange(n_keys) * n_targets + frames
            out = b.sparse_accessor(n_keys * n_targets, gl.SCALAR, idx, np.ones(n_keys),
                                    name="skin_weights")
        else:
            out = b.accessor(np.asarray(weights)[frames].astype(np.float32).ravel(), gl.SCALAR,
                             name="skin_weights")
        channel(skin_node, "weights", out)
    if tongue_node is not None:
        channel(tongue_node, "weights",
                b.accessor(np.clip(clip.tongue[frames], 0, None).astype(np.float32).ravel(),
                           gl.SCALAR, name="tongue_weights"))
    angles = clip.jaw_angle[frames]
    axis = clip.character.jaw.axis
    quat = np.column_stack([np.outer(np.sin(angles / 2), axis), np.cos(angles / 2)])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    trans = np.array([clip.character.jaw.transform(a)[:3, 3] for a in angles]) * M_PER_MM
    channel(jaw_node, "rotation", b.accessor(quat.astype(np.float32), gl.VEC4,
                                             name="jaw_rotation"))
    channel(jaw_node, "translation", b.accessor(trans.astype(np.float32), gl.VEC3,
                                                name="jaw_translation"))
    b.add("animations", gl.Animation(name=clip.name, samplers=samplers, channels=channels,
                                     extras={"fps": clip.fps, "frames": clip.n_frames}))
