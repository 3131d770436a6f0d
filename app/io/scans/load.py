"""Scans for the Remesh stage: the library's cylindrical layout or any head mesh.

:func:`load_any_scan` reads a cylindrical scan (``.npz`` or a range/texture folder, see
:mod:`app.io.scans.cylindrical`) or a mesh (:mod:`app.io.scans.meshes`). A mesh comes in any unit (metres,
centimetres, millimetres, inches or none) and with any of the usual up axes; :func:`guess_frame`
works them out from the head's size and shape and says how sure it is, so the tab can show the
guess with a one-click fix; :func:`mesh_to_scan` then converts to millimetres in the head frame
(x to the person's left, y up, z forward) and resamples the mesh into the cylindrical form
around the head's vertical axis. :func:`coverage_report` tells where the scan has no data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InputFileError
from app.io.scans.meshes import MESH_SUFFIXES, MeshData, read_mesh
from app.model.remesh.orient import AXES, frame_matrix  # noqa: F401 (re-exported)
from app.model.remesh.scan import CylindricalScan, ScanGrid, mesh_to_cylindrical_scan

#: unit name -> millimetres per file unit
UNITS_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0, "in": 25.4}
#: Below this orientation confidence the import says the axes are a guess.
ORIENTATION_FLOOR = 0.5
_TYPICAL_HEAD_MM = 220.0     # the largest extent of a face or head mesh: 130..380 mm
#: The extent (mm) a mesh must have, in the chosen unit, to be resampled as a head: a face mask
#: is about 100 mm, a bust with shoulders under 1 m; beyond these it is not a head (or not in
#: that unit), and resampling at 1 mm would take gigabytes.
MIN_HEAD_MM, MAX_HEAD_MM = 20.0, 3000.0


@dataclass
class FrameGuess:
    """How a mesh file's units and axes map to the head frame, with confidences in [0, 1]."""

    unit: str
    up: str
    forward: str
    unit_confidence: float
    axes_confidence: float
    size_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    notes: list[str] = field(default_factory=list)
    unit_given: bool = False         # chosen by the user, not guessed
    axes_given: bool = False
    #: the notes (of ``notes``) that doubt the guessed unit / axes: dropped when the user
    #: chooses them
    unit_notes: list[str] = field(default_factory=list)
    axes_notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        w, h, d = self.size_mm
        unit = "as chosen" if self.unit_given else f"{100 * self.unit_confidence:.0f}% sure"
        axes = "as chosen" if self.axes_given else f"{100 * self.axes_confidence:.0f}% sure"
        return (f"units {self.unit} ({unit}), up {self.up}, face towards {self.forward} "
                f"({axes}); head {w:.0f} x {h:.0f} x {d:.0f} mm (width x height x depth)")


def guess_unit(vertices: np.ndarray) -> tuple[str, float]:
    """(unit, confidence): the unit in which the mesh's largest extent is nearest a typical
    head (in log scale); sure within a factor 1.7 of it."""
    big = float(np.ptp(vertices, axis=0).max())
    best, best_d = "mm", np.inf
    for name, k in UNITS_MM.items():
        d = abs(np.log(big * k / _TYPICAL_HEAD_MM))
        if d < best_d:
            best, best_d = name, d
    return best, float(np.clip(1.0 - (best_d - np.log(1.7)) / np.log(2.0), 0.0, 1.0))


def guess_frame(mesh: MeshData, template=None) -> FrameGuess:
    """Units from the head's size; up and front from its shape: the head template fitted in each
    of the 24 axis-aligned orientations (:func:`app.model.remesh.orient.orient_head`), the
    confidence from the winner's margin over the best other orientation."""
    from app.model.remesh.orient import orient_head, surface_samples

    v = mesh.vertices
    ext = np.ptp(v, axis=0)
    big = float(ext.max())
    best, ucon = guess_unit(v)
    unit_notes, axes_notes, notes = [], [], []

    def note(text: str, about: list | None = None) -> None:
        notes.append(text)
        if about is not None:
            about.append(text)

    if ucon < 0.5:
        note(f"the mesh's size ({big:g} file units) fits no usual unit well", unit_notes)
    if template is None:
        from app.io.template_io import load_builtin_template

        template = load_builtin_template()
    pts = surface_samples(v, mesh.faces, 6000)
    o = orient_head(pts * UNITS_MM[best], template)
    if not 0.75 <= o.scale <= 1.33:
        # the template wanted a very different size: a unit 2.54 times off (a large head in
        # inches reads as centimetres by its size) fits better in the other one
        for alt, k in UNITS_MM.items():
            ratio = k / UNITS_MM[best]
            if alt != best and 1 / 3 < ratio < 3:
                o2 = orient_head(pts * k, template)
                if o2.score > o.score and 0.75 <= o2.scale <= 1.33:
                    best, o = alt, o2
                    ucon = min(ucon, 0.6)
                    note(f"units {alt}: the size alone suggested otherwise", unit_notes)
    r = frame_matrix(o.up, o.forward)
    size = tuple(float(x) for x in np.abs(r) @ ext * UNITS_MM[best])
    if o.confidence < ORIENTATION_FLOOR:
        note(f"the orientation is a guess (the best other way up fits only "
             f"{100 * (1 - o.runner_up / max(o.score, 1e-9)):.0f}% worse): check that the face "
             f"looks forward and up is up", axes_notes)
    if o.tilt_deg > 12.0:
        note(f"the head is turned {o.tilt_deg:.0f} degrees from the file's axes")
    if o.scale <= 0.71 or o.scale >= 1.39:
        note(f"the head is {o.scale:.1f} times the template's size in {best}: check the units",
             unit_notes)
    return FrameGuess(best, o.up, o.forward, ucon, o.confidence, size, notes,
                      unit_notes=unit_notes, axes_notes=axes_notes)


def mesh_to_scan(mesh: MeshData, unit: str, up: str, forward: str, *,
                 grid: ScanGrid | None = None) -> CylindricalScan:
    """Convert ``mesh`` to millimetres in the head frame and resample it into a cylindrical
    scan around the head's vertical axis (through the centre of the head's horizontal extent,
    taken above the mouth so that a neck or shoulders do not pull it)."""
    if unit not in UNITS_MM:
        raise ValueError(f"unknown unit {unit!r}; use one of {', '.join(UNITS_MM)}")
    r = frame_matrix(up, forward)
    v = (mesh.vertices @ r.T) * UNITS_MM[unit]
    ext = float(np.ptp(v, axis=0).max()) if len(v) else 0.0
    if not MIN_HEAD_MM <= ext <= MAX_HEAD_MM:
        raise ValueError(f"the mesh is {ext:.3g} mm across in {unit}: not a head in that unit "
                         f"(a head is {MIN_HEAD_MM:g}..{MAX_HEAD_MM:g} mm); choose its unit")
    y0, y1 = v[:, 1].min(), v[:, 1].max()
    upper = v[v[:, 1] > y0 + 0.45 * (y1 - y0)]
    ax = (float((upper[:, 0].min() + upper[:, 0].max()) / 2),
          float((upper[:, 2].min() + upper[:, 2].max()) / 2))
    # a face-only mesh (a mask): put the axis behind the face, about a head's half depth
    depth = np.ptp(upper[:, 2])
    if depth < 0.45 * np.ptp(upper[:, 0]):
        ax = (ax[0], float(upper[:, 2].max() - 95.0))
    grid = grid or ScanGrid(n_angles=512, height_step=1.0)
    faces, face_uv, extra = mesh.faces, mesh.face_uv, []
    colors = mesh.vertex_colors
    if mesh.texture is None and colors is None and mesh.face_colors is not None:
        extra_mask = np.ones(len(faces), dtype=bool)       # plain materials only
    elif mesh.texture is not None and mesh.textured is not None:
        extra_mask = ~mesh.textured                        # eyes, teeth beside a textured skin
    else:
        extra_mask = np.zeros(len(faces), dtype=bool)
    if extra_mask.any() and mesh.face_colors is not None:
        # faces with a plain material colour: each corner of those faces gets the colour
        ef = faces[extra_mask]
        ev = v[ef.reshape(-1)]
        ec = np.repeat(mesh.face_colors[extra_mask].astype(np.float64), ef.shape[1], axis=0)
        extra.append((ev, np.arange(len(ev)).reshape(-1, ef.shape[1]), ec))
        if extra_mask.all():
            faces = np.zeros((0, faces.shape[1]), dtype=np.int64)
        else:
            faces = faces[~extra_mask]
            face_uv = face_uv[~extra_mask] if face_uv is not None else None
    if len(faces) == 0:                                    # everything is in ``extra``
        ev, ef, ec = extra.pop()
        v, faces, colors = ev, ef, ec
    return mesh_to_cylindrical_scan(
        v, faces, mesh.uv, mesh.texture, face_uv=face_uv,
        vertex_colors=colors if mesh.texture is None else None, extra=extra,
        grid=grid, axis_xz=ax, uv_origin=mesh.uv_origin,
        source=f"{mesh.source} (units {unit}, up {up}, forward {forward})")


def load_any_scan(path: str | Path, *, unit: str | None = None, up: str | None = None,
                  forward: str | None = None, template=None
                  ) -> tuple[CylindricalScan, FrameGuess | None]:
    """A cylindrical scan from ``path``: a scan file/folder as is, or a mesh resampled (its
    units and axes guessed unless given). Returns (scan, guess or None for scan files)."""
    from app.io.scans.cylindrical import load_scan

    path = Path(path)
    if path.is_dir() or path.suffix.lower() == ".npz":
        return load_scan(path), None
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputFileError(path, "not a scan: give a .scan.npz, a scan folder or a mesh "
                                   f"({', '.join(MESH_SUFFIXES)})")
    mesh = read_mesh(path)
    if unit and up and forward:
        g = FrameGuess(unit, up, forward, 1.0, 1.0)
        g.size_mm = tuple(float(x) for x in np.abs(frame_matrix(up, forward))
                          @ np.ptp(mesh.vertices, axis=0) * UNITS_MM[unit])
    else:
        g = guess_frame(mesh, template)
    g.notes = mesh.notes + g.notes
    if unit:
        g.unit, g.unit_confidence, g.unit_given = unit, 1.0, True
        g.notes = [n for n in g.notes if n not in g.unit_notes]
    if up or forward:
        g.up, g.forward = up or g.up, forward or g.forward
        g.axes_confidence, g.axes_given = 1.0, True
        g.notes = [n for n in g.notes if n not in g.axes_notes]
    if unit or up or forward:                # the size in the chosen units and axes
        try:
            r = frame_matrix(g.up, g.forward)
        except ValueError as err:
            raise InputFileError(path, str(err)) from None
        ext = np.ptp(mesh.vertices, axis=0)
        g.size_mm = tuple(float(x) for x in np.abs(r) @ ext * UNITS_MM[g.unit])
    try:
        scan = mesh_to_scan(mesh, g.unit, g.up, g.forward)
    except ValueError as err:
        raise InputFileError(path, str(err)) from None
    r = scan.radius[np.isfinite(scan.radius)]
    if r.size == 0 or r.max() > 5000.0:
        raise InputFileError(path, f"resampled around its vertical axis ({g.describe()}) the "
                                   f"mesh gives {'no range data' if r.size == 0 else 'radii beyond 5 m'}"
                                   f": not a head, or wrong units or axes (choose them)")
    return scan, g


def coverage_report(scan: CylindricalScan) -> dict:
    """Share of the grid with data overall and in the front (face) half; the largest hole in
    the front half (mm^2), and a sentence for people."""
    from scipy import ndimage

    ok = scan.valid
    a = np.abs(np.angle(np.exp(1j * scan.angles)))
    front = a < np.pi / 2
    face = ok[:, front]
    lab, n = ndimage.label(~face)
    sizes = np.bincount(lab.ravel())[1:] if n else np.zeros(0)
    # holes touching the top or bottom rim are the scan's edge, not holes
    rim = set(np.unique(lab[0])) | set(np.unique(lab[-1]))
    inner = [s for k, s in enumerate(sizes, 1) if k not in rim]
    r_face = float(np.nanpercentile(scan.radius, 90)) if ok.any() else 0.0
    cell = scan.height_step * r_face * scan.angle_step
    biggest = float(max(inner) * cell) if inner else 0.0
    rep = {"coverage": float(ok.mean()), "front_coverage": float(face.mean()),
           "largest_front_hole_mm2": biggest}
    back = ok[:, ~front].mean() if (~front).any() else 0.0
    msg = [f"{100 * rep['coverage']:.0f}% of the grid has range data "
           f"({100 * rep['front_coverage']:.0f}% of the front half)"]
    if back < 0.2:
        msg.append("no data at the back of the head: it follows the template there")
    if biggest > 1500:
        msg.append(f"a hole of {biggest:.0f} mm^2 in the face: unreliable there")
    rep["message"] = "; ".join(msg)
    return rep
