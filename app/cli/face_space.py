"""``viseme-studio face-space build|design|project``: Face Space from the command line.

The same model code as the Face Space tab (:mod:`app.model.face_space.space`, :mod:`app.model.face_space.character`,
:mod:`app.io.face_space_io`, :mod:`app.io.project.characters`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli.options import add_library_options, open_project
from app.errors import UserError


def add_commands(sub) -> None:
    p = sub.add_parser("face-space", help="design faces with PCA sliders, project faces onto "
                       "the reference persons",
                       description="Face Space: PCA of the reference library's faces (shape and "
                                   "texture), gender/age/roundness sliders, and the projection of "
                                   "a face onto the reference persons. See docs/face-space.md.")
    fsub = p.add_subparsers(title="actions", metavar="ACTION", required=True)

    b = fsub.add_parser("build", help="build the Face Space and print its figures",
                        description="Build the Face Space of a population: the built-in library "
                                    "(default), a stored library (--library), the library of a "
                                    "project (--project) or the ICT Face Model population (--ict).")
    _add_source(b, space=False)
    b.add_argument("--components", type=int, metavar="K",
                   help="shape components to keep (default: all, faces - 1)")
    b.add_argument("--texture-components", type=int, metavar="K",
                   help="texture components to keep (default: all)")
    b.add_argument("--out", type=Path, metavar="FILE.npz", help="save the Face Space here")
    b.set_defaults(func=_cmd_build)

    d = fsub.add_parser("design", help="design a face with attribute and component values",
                        description="Start from the average face (or --from a person or "
                                    "character, or --random SEED), set components, then set the "
                                    "attributes (each one leaves the others unchanged). Write "
                                    "the head with --out (.obj + .mtl + texture PNG, or .glb) "
                                    "and/or store it as a character with --save-as.")
    _add_source(d)
    d.add_argument("--gender", metavar="G", help="0 = female .. 1 = male (or 'female'/'male'); "
                   "add 'sd' for standard deviations from the mean, e.g. 2sd")
    d.add_argument("--age", metavar="YEARS", help="age in years (or e.g. '-1.5sd')")
    d.add_argument("--roundness", metavar="R", help="roundness index (or e.g. '1sd')")
    d.add_argument("--component", action="append", default=[], metavar="K=V",
                   help="shape component K (1 = the largest) at V standard deviations; repeat")
    d.add_argument("--texture-component", action="append", default=[], metavar="K=V",
                   help="texture component K at V standard deviations; repeat")
    d.add_argument("--shape-only", action="store_true",
                   help="apply the attributes to the shape only (keep the texture)")
    d.add_argument("--from", dest="start", metavar="ID",
                   help="start from this library person (e.g. ref03) or project character")
    d.add_argument("--random", type=int, metavar="SEED", help="start from a random face")
    d.add_argument("--out", type=Path, metavar="FILE", help="export the head (.obj or .glb)")
    d.add_argument("--save-as", metavar="NAME",
                   help="store the face as character NAME in --project (saved)")
    d.set_defaults(func=_cmd_design)

    pr = fsub.add_parser("project", help="project a face onto the reference persons",
                         description="Print the weights w_1..w_N of the best affine combination of "
                                     "the reference persons for CHARACTER (a character of "
                                     "--project, a library person id, or an OBJ file on the "
                                     "template topology) and the per-vertex residual.")
    pr.add_argument("character", metavar="CHARACTER")
    _add_source(pr)
    pr.add_argument("--residual-csv", type=Path, metavar="FILE",
                    help="write the per-vertex residual (mm) as CSV")
    pr.add_argument("--store", action="store_true",
                    help="store the weights with the project character (saved)")
    pr.set_defaults(func=_cmd_project)


def _add_source(p, space: bool = True) -> None:
    add_library_options(p, project="project: its library (if it holds one) and its characters",
                        small="the 4-person test library", ict=True)
    p.add_argument("--texture-size", type=int, default=256, metavar="PX",
                   help="texture resolution of the texture space (default 256; 0: shape only)")
    if space:
        p.add_argument("--space", type=Path, metavar="FILE.npz",
                       help="use a Face Space saved by 'face-space build --out'")


def _space(args, project, library=None):
    from app.cli.options import cli_progress
    from app.io import face_space_io as fio

    if getattr(args, "space", None):
        return fio.load_face_space(args.space)
    lib = library or fio.open_population_library(project=project, library_dir=args.library,
                                                 ict=args.ict, small=args.small)
    return fio.face_space_from_library(
        lib, texture_size=args.texture_size or None,
        n_components=getattr(args, "components", None),
        n_texture_components=getattr(args, "texture_components", None),
        progress=cli_progress("face space "))


def _cmd_build(args: argparse.Namespace) -> int:
    from app.io import face_space_io as fio

    project = open_project(args)
    space = _space(args, project)
    s = space.summary()
    print(f"Face Space of {s['faces']} faces ({s['reference_persons']} reference persons), "
          f"{s['skin_vertices']} skin vertices ({s['shape_vertices']} with the parts), "
          f"built in {s['build_s']:.2f} s")
    print(f"  shape:   {s['shape_components']} components, {s['shape_components_98']} keep 98 % "
          "of the variance")
    _print_variance(space.shape)
    if space.texture is not None:
        print(f"  texture: {s['texture_components']} components at "
              f"{s['texture_size'][0]} x {s['texture_size'][1]} px, "
              f"{s['texture_components_98']} keep 98 % of the variance")
        _print_variance(space.texture)
    print("  attributes (label mean, SD):")
    for a in space.shape.attributes.values():
        unit = f" {a.spec.unit}" if a.spec.unit else ""
        print(f"    {a.name:10s} {a.mean:7.2f}{unit}  SD {a.sd:.2f}{unit}")
    if args.out:
        print(f"saved {fio.save_face_space(space, args.out)}")
    return 0


def _print_variance(s) -> None:
    import numpy as np

    cum = np.cumsum(s.explained)
    k = min(10, s.n_components)
    print("    cumulative variance: " + "  ".join(f"{i + 1}:{100 * cum[i]:.1f}%"
                                                 for i in range(k)))


def _parse_value(text: str | None, attr) -> float | None:
    """'0.7' (label units), 'female'/'male', or '2sd' (standard deviations from the mean)."""
    if text is None:
        return None
    t = text.strip().lower()
    words = {"female": 0.0, "male": 1.0, "f": 0.0, "m": 1.0}
    if attr.name == "gender" and t in words:
        return words[t]
    try:
        if t.endswith("sd"):
            return attr.from_sd(float(t[:-2]))
        return float(t)
    except ValueError:
        raise UserError(f"--{attr.name}: {text!r} is not a number (or a number followed by "
                        "'sd')") from None


def _parse_components(items: list[str], k: int, what: str) -> dict[int, float]:
    out = {}
    for item in items:
        try:
            key, val = item.split("=", 1)
            i, v = int(key), float(val)
        except ValueError:
            raise UserError(f"--{what} {item!r}: expected K=V, e.g. 1=2.5") from None
        if not 1 <= i <= k:
            raise UserError(f"--{what} {item!r}: component {i} outside 1..{k}")
        out[i - 1] = v
    return out


def _start_face(space, args, project, library_ids):
    import numpy as np

    if args.start and args.random is not None:
        raise UserError("give --from or --random, not both")
    if args.random is not None:
        return space.random(args.random)
    if args.start:
        if args.start in space.ids:
            return space.person_coefficients(args.start)
        if project is not None:
            from app.io.project.characters import list_characters, load_character

            if args.start in list_characters(project):
                ch = load_character(project, args.start)
                return space.encode(ch.template)
        raise UserError(f"--from {args.start}: no such person in the Face Space population "
                        f"({', '.join(space.ids[:5])}, ...) or character in the project")
    return np.zeros(space.n_shape), (np.zeros(space.n_texture) if space.texture else None)


def _cmd_design(args: argparse.Namespace) -> int:
    from app.export.character import export_character

    if not args.out and not args.save_as:
        raise UserError("nothing to do: give --out FILE (.obj or .glb) and/or --save-as NAME")
    if args.save_as and not args.project:
        raise UserError("--save-as needs --project P.vsproj to store the character in")
    project = open_project(args)
    space = _space(args, project)
    cs, ct = _start_face(space, args, project, space.ids)
    for i, v in _parse_components(args.component, space.n_shape, "component").items():
        cs[i] = v
    if args.texture_component:
        if space.texture is None:
            raise UserError("--texture-component: this Face Space has no texture")
        for i, v in _parse_components(args.texture_component, space.n_texture,
                                      "texture-component").items():
            ct[i] = v
    for name in space.attribute_names:
        value = _parse_value(getattr(args, name, None), space.shape.attributes[name])
        if value is None:
            continue
        span = space.label_range(name)
        if span is not None and not span[0] <= value <= span[1]:
            unit = space.shape.attributes[name].spec.unit
            print(f"note: --{name} {value:g} is outside the faces the Face Space was learned "
                  f"from ({span[0]:g} to {span[1]:g}{' ' + unit if unit else ''}): the face is "
                  "extrapolated")
        cs = space.with_attribute(cs, name, value)
        if space.texture is not None and not args.shape_only:
            ct = space.with_attribute(ct, name, value, texture=True)
    name = args.save_as or (args.out.stem if args.out else "designed")
    from app.model.face_space.character import check_name

    if check_name(name):
        name = "designed"
    ch = space.character(name, cs, ct)
    attrs = ", ".join(f"{a} {space.attribute_value(a, cs):.2f}" for a in space.attribute_names)
    print(f"designed face: {attrs} (shape); projection residual RMS "
          f"{ch.meta['projection_rms_mm']:.2f} mm")
    _print_weights(ch.weights)
    if args.out:
        for p in export_character(ch.template, args.out, name=name):
            print(f"wrote {p}")
    if args.save_as:
        from app.io.project.characters import save_character

        save_character(project, ch)
        print(f"stored character {name!r} in {project.save()}")
    return 0


def _print_weights(weights: dict[str, float]) -> None:
    print("  weights on the reference persons (sum 1):")
    for k, w in weights.items():
        bar = "#" * int(round(min(max(w, 0.0), 1.0) * 40))
        print(f"    {k:8s} {w:+.4f} {bar}")


def _load_obj_vertices(path: Path, n: int):
    from app.errors import InputFileError
    from app.io.scans.meshes import read_obj_vertices

    v = read_obj_vertices(path)
    if v.shape[0] < n:
        raise InputFileError(path, f"{v.shape[0]} vertices, the template's skin has {n}: "
                             "not the template topology")
    return v[:n]


def _cmd_project(args: argparse.Namespace) -> int:
    import numpy as np

    from app.io import face_space_io as fio
    from app.model.face_space.space import affine_projection

    project = open_project(args)
    lib = None
    if getattr(args, "space", None):
        space = fio.load_face_space(args.space)
        refs, ids = space.reference_skins, space.reference_ids
        template = space.template
    else:
        lib = fio.open_population_library(project=project, library_dir=args.library,
                                          ict=args.ict, small=args.small)
        ids = [p.id for p in lib.references]
        refs = np.stack([p.shape for p in lib.references])
        template = lib.template
    name = args.character
    character = None
    if project is not None:
        from app.io.project.characters import list_characters, load_character

        if name in list_characters(project):
            character = load_character(project, name, template)
            skin = character.template.vertices
    if character is None:
        if lib is not None and name in {p.id for p in lib.persons}:
            skin = lib.person(name).shape
        elif Path(name).suffix.lower() == ".obj":
            skin = _load_obj_vertices(Path(name), template.n_vertices)
        else:
            raise UserError(f"{name}: not a character of the project, a library person or an "
                            ".obj file")
    if skin.shape != refs.shape[1:]:
        raise UserError(f"{name}: {skin.shape[0]} skin vertices, the reference persons have "
                        f"{refs.shape[1]}: another topology")
    proj = affine_projection(refs, skin)
    weights = dict(zip(ids, (float(w) for w in proj.weights)))
    r = proj.residual
    print(f"{name}: projection onto {len(ids)} reference persons (hull dimension {proj.rank})")
    _print_weights(weights)
    mean_face = refs.mean(axis=0)
    single = min(float(np.sqrt(np.mean(np.sum((skin - ref) ** 2, axis=1)))) for ref in refs)
    print(f"  residual per vertex: RMS {proj.rms:.3f} mm, mean {r.mean():.3f} mm, "
          f"95th percentile {np.percentile(r, 95):.3f} mm, max {r.max():.3f} mm "
          f"(vertex {int(np.argmax(r))})")
    print(f"  for comparison: best single reference person RMS {single:.3f} mm, mean of the "
          f"references RMS {float(np.sqrt(np.mean(np.sum((skin - mean_face) ** 2, axis=1)))):.3f}"
          " mm")
    if args.residual_csv:
        from app.io.atomic import atomic_write_text

        lines = ["vertex,residual_mm"] + [f"{i},{v:.6f}" for i, v in enumerate(r)]
        atomic_write_text(args.residual_csv, "\n".join(lines) + "\n")
        print(f"wrote {args.residual_csv}")
    if args.store:
        if character is None:
            raise UserError("--store works on a character of --project")
        from app.io.project.characters import save_character

        character.weights = weights
        save_character(project, character)
        print(f"stored the weights with {name!r} in {project.save()}")
    return 0
