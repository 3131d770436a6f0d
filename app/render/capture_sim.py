"""The simulated capture studio: renders an RGB-D recording of a speaking face with painted dots.

A performance (per-frame skin and parts in the studio frame, e.g.
:class:`app.model.studio.library.Performance`) is rendered off-screen with VTK, frame by frame:

* the person's texture with the 116 dots painted into it in UV space
  (:func:`app.model.head.dot_layout.paint_dots`), so the dots stretch with the skin and are hidden by the
  lips, the teeth and the mouth corners where the geometry hides them;
* eyes, teeth, gums and tongue (one mesh with per-vertex colours), and a studio backdrop (the
  background colour, at a known depth ``WALL_MM``);
* a pinhole camera matching :class:`app.capture.camera.CameraIntrinsics` exactly (view angle and
  window centre from fx, cx, cy); lens distortion is applied afterwards with ``cv2.remap``;
* the z-buffer gives the depth frame (registered to colour by construction).

Defects (:class:`CaptureDefects`): sensor read and shot noise, vignetting, a slight optical blur,
motion blur (where the face moves more than ``blur_threshold_px`` during the 10 ms exposure,
every pixel is smeared along its own motion; ``motion_blur="render"`` averages 3 renders over
the shutter time instead), lens distortion, one gradual lighting change in the take,
depth noise growing with the square of the distance, depth holes at occluding edges and steep
slopes, and random depth dropouts.

Ground truth per frame: skin vertices (head frame), head pose, 3D and 2D dot positions, and
visibility: a dot counts as visible when at least half of 9 points on its disc pass the z-buffer
test and its image is not foreshortened below 15 % of its face-on area.

Colour post-processing, motion blur and PNG encoding of frame i run in a second thread while
frame i + 1 renders; every frame has its own random stream, so the output is the same bytes for
the same seed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.capture.camera import CameraIntrinsics
from app.capture.recording import GroundTruth, RecordingWriter
from app.model.common.normals import weld_matrix
from app.model.common.progress import ProgressFn, report
from app.model.head.dot_layout import (
    DotLayout,
    dot_samples,
    make_dot_layout,
    paint_dots,
    texture_scale_for_dots,
)
from app.model.remesh.scan import eyeball_colors

BACKDROP_RGB = (92, 98, 108)
WALL_MM = 1100.0   # z of the backdrop wall in the camera frame


@dataclass
class CaptureDefects:
    """What the camera does to the ideal image (defaults: a decent RGB-D sensor at 65 cm)."""

    read_noise: float = 1.8          # DN (0..255), Gaussian
    shot_noise: float = 0.35         # DN per sqrt(DN): sigma = shot_noise * sqrt(value)
    optics_blur_px: float = 0.55     # Gaussian point spread, sigma in pixels
    vignetting: float = 0.12         # brightness loss in the image corners
    exposure_s: float = 0.010        # shutter time, for the motion blur
    blur_threshold_px: float = 0.7   # frames whose face moves less than this stay sharp
    motion_blur: str = "image"       # "image": smear along the per-pixel motion (1 render);
                                     # "render": average 3 renders over the shutter time
    light_change: bool = True        # one gradual change of the key light
    light_change_gain: tuple[float, float] = (0.62, 0.8)   # range the key light drops to
    light_change_duration_s: float = 0.8
    depth_noise_mm_at_1m: float = 1.8  # sigma_z = k * (z / 1 m)^2
    depth_edge_mm: float = 12.0      # depth jumps larger than this within 1 px become holes
    depth_slope: float = 6.0         # mm per pixel: steeper surfaces give no depth
    depth_dropout: float = 0.003     # share of random depth holes


@dataclass
class RenderStats:
    """What :func:`render_capture` measured."""

    n_frames: int
    seconds: float
    hidden_share: np.ndarray          # (T,) share of dots hidden per frame
    subframes: np.ndarray             # (T,) renders per frame
    blur_px: np.ndarray | None = None  # (T,) motion of the face during the exposure, px
    out: Path | None = None

    @property
    def hidden_mean(self) -> float:
        return float(self.hidden_share.mean())

    def summary(self) -> str:
        h = self.hidden_share
        blurred = f", {100 * np.mean(self.blur_px > 0.7):.0f}% motion-blurred" \
            if self.blur_px is not None else ""
        return (f"{self.n_frames} frames in {self.seconds:.1f} s "
                f"({self.seconds / max(self.n_frames, 1) * 1000:.0f} ms/frame, "
                f"{self.subframes.mean():.2f} renders/frame{blurred}); hidden dots per frame: "
                f"mean {100 * h.mean():.1f}%, min {100 * h.min():.1f}%, max {100 * h.max():.1f}%")


# --------------------------------------------------------------------------------------- sources
class PosedSequence:
    """A minimal performance from the template alone: jaw angles (and optional skins / poses).

    Has the interface :func:`render_capture` uses (``n_frames``, ``fps``, ``times``, ``skin``,
    ``head_pose``, ``jaw_angle``, ``phones``, ``visemes``, ``frame(i, world=True)``), so the studio
    works without a reference library, e.g. on an imported template.
    """

    def __init__(self, template, jaw_angle: np.ndarray, *, fps: float = 25.0,
                 skin: np.ndarray | None = None, head_pose: np.ndarray | None = None,
                 phones: list[str] | None = None, visemes: list[str] | None = None):
        self.template = template
        self.jaw_angle = np.asarray(jaw_angle, dtype=np.float64).reshape(-1)
        T = self.jaw_angle.size
        self.fps = float(fps)
        self.times = np.arange(T) / self.fps
        base = np.broadcast_to(template.vertices, (T,) + template.vertices.shape) \
            if skin is None else np.asarray(skin, dtype=np.float64)
        self._posed = [template.posed(float(a), skin=base[i]) for i, a in enumerate(self.jaw_angle)]
        self.skin = np.stack([p["skin"] for p in self._posed])
        self.head_pose = np.tile(np.eye(4), (T, 1, 1)) if head_pose is None else np.asarray(head_pose)
        self.phones = list(phones) if phones is not None else ["SIL"] * T
        self.visemes = list(visemes) if visemes is not None else ["neutral"] * T
        self.person_id = "template"
        self.sentence_id = "jaw"

    @property
    def n_frames(self) -> int:
        return int(self.times.size)

    def frame(self, i: int, *, world: bool = False) -> dict[str, np.ndarray]:
        out = {k: v.copy() for k, v in self._posed[i].items()}
        if world:
            h = self.head_pose[i]
            out = {k: v @ h[:3, :3].T + h[:3, 3] for k, v in out.items()}
        return out


class ConcatenatedPerformance:
    """Several performances of one person read one after the other (e.g. a 10 s recording made
    of three prompt sentences), with the interface :func:`render_capture` uses."""

    def __init__(self, performances: list):
        if not performances:
            raise ValueError("no performances to concatenate")
        fps = {float(p.fps) for p in performances}
        if len(fps) != 1:
            raise ValueError(f"performances have different frame rates: {sorted(fps)}")
        self.parts = list(performances)
        self.fps = fps.pop()
        self._offsets = np.cumsum([0] + [p.n_frames for p in self.parts])
        T = int(self._offsets[-1])
        self.times = np.arange(T) / self.fps
        self.skin = np.concatenate([p.skin for p in self.parts])
        self.head_pose = np.concatenate([p.head_pose for p in self.parts])
        self.jaw_angle = np.concatenate([p.jaw_angle for p in self.parts])
        self.phones = [x for p in self.parts for x in p.phones]
        self.visemes = [x for p in self.parts for x in p.visemes]
        self.person_id = getattr(self.parts[0], "person_id", "")
        self.sentence_id = "+".join(str(getattr(p, "sentence_id", "")) for p in self.parts)

    @property
    def n_frames(self) -> int:
        return int(self.times.size)

    def frame(self, i: int, *, world: bool = False) -> dict[str, np.ndarray]:
        k = int(np.searchsorted(self._offsets, i, side="right")) - 1
        return self.parts[k].frame(int(i - self._offsets[k]), world=world)


def _lerp_frames(a: dict, b: dict, t: float) -> dict:
    return {k: a[k] + t * (b[k] - a[k]) for k in a}


def _apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


# --------------------------------------------------------------------------------------- renderer
class CaptureRenderer:
    """One off-screen VTK scene (skin, parts, backdrop, two lights) reused for every frame."""

    def __init__(self, template, texture: np.ndarray, camera: CameraIntrinsics,
                 parts_rest: dict[str, np.ndarray] | None = None):
        import pyvista as pv
        from vtkmodules.vtkCommonCore import vtkLogger

        # VTK tries an X display first and warns when there is none; EGL then renders fine
        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
        if abs(camera.fx - camera.fy) > 1e-6 * camera.fx:
            raise ValueError("the simulated camera needs square pixels (fx == fy)")
        self.pv = pv
        self.camera = camera
        self.template = template
        w, h = camera.width, camera.height
        self.plotter = pv.Plotter(off_screen=True, window_size=(w, h), lighting="none")
        self.plotter.ren_win.SetMultiSamples(0)   # software GL: MSAA costs 4x; optics blur instead
        self.plotter.set_background(np.asarray(BACKDROP_RGB) / 255.0)
        tris = template.triangles()
        self.skin = pv.PolyData(np.asarray(template.vertices, dtype=np.float64),
                                np.column_stack([np.full(len(tris), 3), tris]).ravel())
        self.skin.active_texture_coordinates = np.asarray(template.uv, dtype=np.float64)
        self._skin_weld = weld_matrix(template.vertices)   # UV seam copies share a normal
        tex = pv.Texture(np.ascontiguousarray(texture))
        tex.interpolate = True
        tex.mipmap = True
        self._actors = []
        self._pose: np.ndarray | None = None
        self._actors.append(self.plotter.add_mesh(
            self.skin, texture=tex, ambient=0.18, diffuse=0.85, specular=0.06,
            specular_power=12.0, smooth_shading=True, name="skin"))
        # all parts in one mesh with per-vertex colours: one actor renders much faster than a
        # dozen small ones with software GL
        self.part_names: list[str] = []
        self._part_slices: dict[str, slice] = {}
        verts, faces, colors, start = [], [], [], 0
        for name, part in template.parts.items():
            pv_ = np.asarray((parts_rest or {}).get(name, part.vertices), dtype=np.float64)
            ptris = _quads_to_tris(part.faces)
            if name.startswith("eyeball"):
                # pupil and iris painted on the eyeball too: they show where a separate iris
                # part lies behind the (opaque here) cornea, as in the ICT model
                col = eyeball_colors(pv_)
            else:
                col = np.tile(np.asarray(part.color, dtype=np.float64) * 255.0, (len(pv_), 1))
            verts.append(pv_)
            faces.append(ptris + start)
            colors.append(col)
            self._part_slices[name] = slice(start, start + len(pv_))
            self.part_names.append(name)
            start += len(pv_)
        self.parts_mesh = None
        self._parts_points = None
        if verts:
            pts = np.concatenate(verts)
            ftri = np.concatenate(faces)
            self.parts_mesh = pv.PolyData(pts, np.column_stack([np.full(len(ftri), 3),
                                                                ftri]).ravel())
            self.parts_mesh.point_data["rgb"] = np.clip(np.concatenate(colors), 0, 255
                                                        ).astype(np.uint8)
            self._parts_points = pts.copy()
            self._actors.append(self.plotter.add_mesh(
                self.parts_mesh, scalars="rgb", rgb=True, ambient=0.2, diffuse=0.8,
                specular=0.2, specular_power=30, smooth_shading=True))
        cam = self.plotter.camera
        w2c = np.asarray(camera.world_to_camera, dtype=np.float64)
        r, t = w2c[:3, :3], w2c[:3, 3]
        eye = -r.T @ t
        fwd = r.T @ np.array([0.0, 0.0, 1.0])
        up = r.T @ np.array([0.0, -1.0, 0.0])
        cam.position = tuple(eye)
        cam.focal_point = tuple(eye + 600.0 * fwd)
        cam.up = tuple(up)
        cam.view_angle = float(np.degrees(2.0 * np.arctan(h / (2.0 * camera.fy))))
        vcam = self.plotter.renderer.GetActiveCamera()
        vcam.SetWindowCenter((w - 1.0 - 2.0 * camera.cx) / w, (2.0 * camera.cy + 1.0 - h) / h)
        # backdrop: a grey wall facing the camera WALL_MM away, lit a little unevenly; drawn as
        # the background (a gradient), its depth filled in analytically
        top = np.asarray(BACKDROP_RGB) / 255.0 * 1.06
        self.plotter.set_background(np.asarray(BACKDROP_RGB) / 255.0 * 0.9, top=np.clip(top, 0, 1))
        target = eye + 650.0 * fwd
        right = r.T @ np.array([1.0, 0.0, 0.0])
        self.key = pv.Light(position=tuple(eye + 380 * right + 300 * up), focal_point=tuple(target),
                            color="white", intensity=0.85, light_type="scene light")
        self.fill = pv.Light(position=tuple(eye - 420 * right + 60 * up), focal_point=tuple(target),
                             color=(1.0, 0.96, 0.92), intensity=0.42, light_type="scene light")
        self.plotter.add_light(self.key)
        self.plotter.add_light(self.fill)
        vcam.SetClippingRange(150.0, 1600.0)
        self.plotter.renderer.ResetCameraClippingRange = lambda *a: None  # keep ours
        self.plotter.show(auto_close=False)

    def render(self, geometry: dict[str, np.ndarray], pose: np.ndarray | None = None,
               light_gain: float = 1.0, *, want_depth: bool = True
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """Render one instant: (rgb (h, w, 3) float32 0..255, z-depth (h, w) float32 mm or None).

        ``geometry`` holds ``"skin"`` and part vertex arrays in the head frame; ``pose`` (4, 4) is
        the head-to-studio transform (applied as the actors' matrix, so rigid parts are not
        re-uploaded). Depth is z in the camera frame; the backdrop wall is at ``WALL_MM``.
        """
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkCommonCore import vtkFloatArray, vtkUnsignedCharArray

        m = np.eye(4) if pose is None else np.asarray(pose, dtype=np.float64)
        if self._pose is None or not np.array_equal(m, self._pose):
            self._pose = m.copy()
            for actor in self._actors:
                actor.user_matrix = m
        self.skin.points = geometry["skin"]
        self.skin.compute_normals(inplace=True, cell_normals=False, split_vertices=False,
                                  consistent_normals=False, auto_orient_normals=False)
        if self._skin_weld is not None:
            n = self._skin_weld @ np.asarray(self.skin.point_data["Normals"], dtype=np.float64)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            self.skin.point_data["Normals"] = n.astype(np.float32)
            self.skin.point_data.active_normals_name = "Normals"
        if self.parts_mesh is not None:
            changed = False
            for name in self.part_names:
                v = geometry.get(name)
                sl = self._part_slices[name]
                if v is not None and not np.array_equal(v, self._parts_points[sl]):
                    self._parts_points[sl] = v
                    changed = True
            if changed:
                self.parts_mesh.points = self._parts_points.copy()
                self.parts_mesh.compute_normals(inplace=True, cell_normals=False,
                                                split_vertices=False, consistent_normals=False,
                                                auto_orient_normals=False)
        self.key.intensity = 0.85 * float(light_gain)
        vcam = self.plotter.renderer.GetActiveCamera()
        vcam.SetClippingRange(150.0, 1600.0)
        rw = self.plotter.ren_win
        rw.Render()
        w, h = self.camera.width, self.camera.height
        rgb = vtkUnsignedCharArray()
        rw.GetPixelData(0, 0, w - 1, h - 1, 0, rgb, 0)
        img = vtk_to_numpy(rgb).reshape(h, w, -1)[::-1, :, :3].astype(np.float32)
        if not want_depth:
            return img, None
        zb = vtkFloatArray()
        rw.GetZbufferData(0, 0, w - 1, h - 1, zb)
        z = vtk_to_numpy(zb).reshape(h, w)[::-1].astype(np.float64)
        near, far = vcam.GetClippingRange()
        ndc = 2.0 * z - 1.0
        depth = 2.0 * near * far / ((far + near) - ndc * (far - near))
        depth[z >= 1.0] = WALL_MM
        return img, depth.astype(np.float32)

    def close(self) -> None:
        self.plotter.close()


def _quads_to_tris(faces: np.ndarray) -> np.ndarray:
    """(m, 4) quads -> (k, 3) triangles; a triangle repeats its last index or marks it -1."""
    f = np.asarray(faces, dtype=np.int64)
    f = np.where(f < 0, f[:, 2:3], f)
    t = np.concatenate([f[:, [0, 1, 2]], f[:, [0, 2, 3]]])
    keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    return t[keep]


# --------------------------------------------------------------------------------------- studio
@dataclass
class StudioSetup:
    """Everything fixed for one recording: camera, painted texture, dots and their disc samples."""

    camera: CameraIntrinsics
    layout: DotLayout
    texture: np.ndarray
    sample_tris: np.ndarray
    sample_bary: np.ndarray
    meta: dict = field(default_factory=dict)


def default_camera(template, skin: np.ndarray | None = None, *, size: tuple[int, int] = (640, 480),
                   distance_mm: float = 650.0, distortion=(-0.06, 0.03, 0.0, 0.0, 0.0),
                   fill: float = 0.82) -> CameraIntrinsics:
    """A camera in front of the face, focal length chosen so the face fills ``fill`` of the
    image height (forehead to chin)."""
    v = np.asarray(template.vertices if skin is None else skin, dtype=np.float64)
    face = template.regions.get("face")
    pts = v[face] if face is not None and len(face) else v
    lo, hi = np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0)
    target = 0.5 * (lo + hi)
    target[2] = pts[:, 2].max() - 25.0
    height_mm = max(hi[1] - lo[1], 1.0)
    w, h = size
    focal = fill * h * (distance_mm - (pts[:, 2].max() - target[2])) / height_mm
    return CameraIntrinsics.looking_at_face(target, distance_mm, width=w, height=h,
                                            focal_px=float(focal), distortion=distortion)


def _light_gains(times: np.ndarray, defects: CaptureDefects, rng: np.random.Generator
                 ) -> np.ndarray:
    g = np.ones(times.size)
    if not defects.light_change or times.size < 2:
        return g
    dur = times[-1] - times[0]
    t0 = times[0] + rng.uniform(0.3, 0.6) * dur
    target = rng.uniform(*defects.light_change_gain)
    if rng.random() < 0.35:           # sometimes the light gets brighter instead
        target = 1.0 + (1.0 - target) * 0.6
    s = np.clip((times - t0) / max(defects.light_change_duration_s, 1e-6), 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    return g + (target - 1.0) * s


def _vignette(camera: CameraIntrinsics, amount: float) -> np.ndarray:
    vv, uu = np.mgrid[0:camera.height, 0:camera.width].astype(np.float32)
    r2 = ((uu - camera.cx) ** 2 + (vv - camera.cy) ** 2) / (camera.cx ** 2 + camera.cy ** 2)
    return (1.0 - amount * r2).astype(np.float32)


def render_capture(
    perf,
    template,
    texture: np.ndarray | None,
    out: str | Path,
    *,
    camera: CameraIntrinsics | None = None,
    layout: DotLayout | None = None,
    defects: CaptureDefects | None = None,
    seed: int = 0,
    size: tuple[int, int] = (640, 480),
    n_frames: int | None = None,
    overwrite: bool = False,
    meta: dict | None = None,
    progress: ProgressFn | None = None,
) -> RenderStats:
    """Render ``perf`` into a recording folder ``out`` (see :mod:`app.capture.recording`).

    Args:
        perf: a performance (``app.model.studio.library.Performance`` or :class:`PosedSequence`).
        template: the template of the person (``Library.person_template``), for triangles, UVs,
            parts and the neutral face the dots are placed on.
        texture: (h, w, 3) uint8 person texture in the template's UV layout (None: the
            template's, or plain skin colour).
        camera: default :func:`default_camera` of size ``size``.
        layout: dot layout (default :func:`make_dot_layout` on ``template``).
        defects: :class:`CaptureDefects` (default values).
        seed: drives noise, lighting change and dropouts; same seed, same bytes.
        n_frames: render only the first frames (None: all).
    Returns:
        :class:`RenderStats` (time, hidden-dot shares).
    """
    t_start = time.perf_counter()
    defects = defects or CaptureDefects()
    camera = camera or default_camera(template, size=size)
    if abs(camera.fx - camera.fy) > 1e-6 * camera.fx:
        raise ValueError("the simulated camera needs square pixels (fx == fy)")
    writer = RecordingWriter(out, camera, perf.fps, overwrite=overwrite)   # checks `out` early
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 77]))

    def frame_rng(i: int) -> np.random.Generator:
        """Noise of frame i: its own stream, so the post-processing thread is deterministic."""
        return np.random.default_rng(np.random.SeedSequence([int(seed), 78, i]))

    T = perf.n_frames if n_frames is None else min(int(n_frames), perf.n_frames)
    if T < 1:
        raise ValueError("nothing to render: the performance has no frames")
    tris = template.triangles()
    if texture is None:
        texture = template.texture if template.texture is not None else \
            np.full((256, 256, 3), (205, 160, 135), np.uint8)
    layout = layout or make_dot_layout(template, texture=texture)   # no dots on brows or hair
    report(progress, 0.0, "painting dots")
    scale = texture_scale_for_dots(template, texture.shape[:2], layout)
    big = texture
    if scale > 1.01:
        big = cv2.resize(texture, (int(round(texture.shape[1] * scale)),
                                   int(round(texture.shape[0] * scale))),
                         interpolation=cv2.INTER_CUBIC)
    painted = paint_dots(big, template, layout)
    s_tris, s_bary = dot_samples(layout, template)
    first = perf.frame(0)
    renderer = CaptureRenderer(template, painted, camera,
                               parts_rest={k: v for k, v in first.items() if k != "skin"})
    pin = camera.pinhole()
    remap = camera.undistortion_source_map() if camera.has_distortion else None
    vignette = _vignette(camera, defects.vignetting)
    gains = _light_gains(perf.times[:T], defects, rng)
    w2c = np.asarray(camera.world_to_camera)
    K = layout.n_dots
    dots3 = np.zeros((T, K, 3), np.float32)
    dots2 = np.zeros((T, K, 2), np.float32)
    vis = np.zeros((T, K), bool)
    frac = np.zeros((T, K), np.float32)
    subs = np.zeros(T, np.int16)
    blur = np.zeros(T, np.float32)
    h2c = np.zeros((T, 4, 4))
    face = template.regions.get("face")
    face = np.arange(template.n_vertices) if face is None or not len(face) else face
    meta_all = {"simulated": True, "seed": int(seed), "template": getattr(template, "name", ""),
                "person": getattr(perf, "person_id", ""), "sentence": getattr(perf, "sentence_id", ""),
                "n_dots": K, "dot_texture_scale": round(scale, 3)}
    meta_all.update(meta or {})
    from concurrent.futures import ThreadPoolExecutor

    pending: list = []

    def finish(i: int, rgb: np.ndarray, depth: np.ndarray, blur_args) -> None:
        if blur_args is not None:
            rgb = _image_motion_blur(rgb, depth, *blur_args)
        color, dep = _camera_effects(rgb, depth, camera, remap, vignette, defects, frame_rng(i))
        writer.write_frame(i, color, dep)

    # camera effects and PNG encoding of frame i run in a second thread while frame i + 1 is
    # rendered (one worker, so frames are written in order)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="capture-writer")
    try:
        writer.meta = {"capture": meta_all}
        with writer:
            try:
                frames = [None, perf.frame(0), perf.frame(1) if T > 1 else None]
                poses = np.asarray(perf.head_pose, dtype=np.float64)
                half = 0.5 * defects.exposure_s * perf.fps      # half the shutter time, in frames
                for i in range(T):
                    prev, geo, nxt = frames
                    pose = poses[i]

                    def at(tau: float, geo=geo, prev=prev, nxt=nxt, i=i, pose=pose):
                        """Head-frame geometry and pose at frame i + tau * half (tau in [-1, 1])."""
                        if tau == 0:
                            return geo, pose
                        other, j = (prev, i - 1) if tau < 0 else (nxt, i + 1)
                        f = abs(tau) * half
                        if other is None:       # first or last frame: extrapolate the motion
                            other, j = (nxt, i + 1) if tau < 0 else (prev, i - 1)
                            if other is None:
                                return geo, pose
                            f = -f
                        return _lerp_frames(geo, other, f), pose + f * (poses[j] - pose)

                    # motion of the face during the exposure, in pixels
                    (ga, pa_), (gb, pb_) = at(-1.0), at(1.0)
                    ua = pin.project(camera.to_camera(_apply(pa_, ga["skin"][face])))
                    ub = pin.project(camera.to_camera(_apply(pb_, gb["skin"][face])))
                    motion = float(np.nanmax(np.linalg.norm(ua - ub, axis=1)))
                    n_sub = 1
                    blur_args = None      # image-space motion blur, done by the writer thread
                    img, depth = renderer.render(geo, pose, gains[i])
                    rgb = img
                    if motion > defects.blur_threshold_px:
                        if defects.motion_blur == "render":
                            n_sub = 3
                            for tau in (-1.0, 1.0):
                                g, p = at(tau)
                                rgb = rgb + renderer.render(g, p, gains[i], want_depth=False)[0]
                            rgb = rgb / 3.0
                        else:
                            cz = camera.to_camera(_apply(pose, geo["skin"][face]))
                            blur_args = (pin.project(cz), cz[:, 2], ua, ub)
                    # ground truth at the frame instant, visibility from its z-buffer
                    skin_w = _apply(pose, geo["skin"])
                    c3 = camera.to_camera(layout.positions(skin_w, tris))
                    dots3[i] = c3
                    dots2[i] = camera.project(c3)
                    frac[i] = _visible_fraction(skin_w, tris, s_tris, s_bary, layout, camera, pin, depth)
                    vis[i] = frac[i] >= 0.5
                    subs[i] = n_sub
                    blur[i] = motion
                    h2c[i] = w2c @ pose
                    pending.append(pool.submit(finish, i, rgb, depth, blur_args))
                    while len(pending) > 2 or (pending and pending[0].done()):
                        pending.pop(0).result()       # re-raises a failure of the worker
                    frames = [geo, nxt, perf.frame(i + 2) if i + 2 < perf.n_frames else None]
                    report(progress, 0.02 + 0.96 * (i + 1) / T, f"frame {i + 1}/{T}")
                while pending:
                    pending.pop(0).result()
                gt = GroundTruth(
                    times=np.asarray(perf.times[:T], dtype=np.float64),
                    vertices=np.asarray(perf.skin[:T], dtype=np.float32),
                    neutral_vertices=np.asarray(template.vertices, dtype=np.float32),
                    head_to_camera=h2c, jaw_angle=np.asarray(perf.jaw_angle[:T], dtype=np.float64),
                    dots_3d=dots3, dots_2d=dots2, dots_visible=vis, dots_visible_fraction=frac,
                    dot_names=layout.names, dot_triangles=layout.triangles, dot_bary=layout.bary,
                    phones=np.array([str(p) for p in perf.phones[:T]]),
                    visemes=np.array([str(v) for v in perf.visemes[:T]]),
                    light_gain=gains.astype(np.float32), blur_px=blur,
                    meta={**meta_all, "dot_groups": layout.groups.tolist(),
                          "dot_radius_mm": layout.radius_mm.tolist()})
                writer.set_groundtruth(gt)
            finally:
                # no frame may still be written once the writer removes its temporary folder
                for f in pending:
                    f.cancel()
                pool.shutdown(wait=True)
    finally:
        for f in pending:
            f.cancel()
        pool.shutdown(wait=True)
        renderer.close()
    report(progress, 1.0, "done")
    return RenderStats(n_frames=T, seconds=time.perf_counter() - t_start,
                       hidden_share=1.0 - vis.mean(axis=1), subframes=subs, blur_px=blur,
                       out=Path(out))


def _visible_fraction(skin_w: np.ndarray, tris: np.ndarray, s_tris: np.ndarray,
                      s_bary: np.ndarray, layout: DotLayout, camera: CameraIntrinsics,
                      pin: CameraIntrinsics, depth: np.ndarray, tol_mm: float = 2.0,
                      min_foreshortening: float = 0.15) -> np.ndarray:
    """(K,) share of each dot's disc samples that the camera sees.

    A sample is seen when the z-buffer at its pixel is not more than ``tol_mm`` in front of it.
    A dot seen so obliquely that its image covers less than ``min_foreshortening`` of the area
    it would cover face-on (the polygon of its ring samples, projected) counts as not seen.
    """
    K, S = s_tris.shape
    corners = skin_w[tris[s_tris]]                       # (K, S, 3, 3)
    pts = np.einsum("ksj,ksjc->ksc", s_bary, corners)
    pc = camera.to_camera(pts.reshape(-1, 3))
    uv = pin.project(pc)
    h, w = depth.shape
    with np.errstate(invalid="ignore"):
        u = np.rint(np.nan_to_num(uv[:, 0], nan=-1)).astype(np.int64)
        v = np.rint(np.nan_to_num(uv[:, 1], nan=-1)).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    zb = np.full(len(pc), np.nan)
    zb[inside] = depth[v[inside], u[inside]]
    ok = inside & np.isfinite(zb) & (zb > pc[:, 2] - tol_mm)
    f = ok.reshape(K, S).mean(axis=1)
    # foreshortening from the projected ring (samples 1..S-1, in order around the dot)
    ring = uv.reshape(K, S, 2)[:, 1:]
    x, y = ring[..., 0], ring[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    n_ring = S - 1
    rho = np.linalg.norm(pts[:, 1:] - pts[:, :1], axis=2).mean(axis=1)      # ring radius, mm
    z = np.maximum(pc.reshape(K, S, 3)[:, 0, 2], 1e-6)
    ref = 0.5 * n_ring * np.sin(2 * np.pi / n_ring) * (rho * camera.fx / z) ** 2
    fore = np.nan_to_num(area / np.maximum(ref, 1e-12), nan=0.0)
    return np.where(fore >= min_foreshortening, f, 0.0).astype(np.float32)


def _image_motion_blur(rgb: np.ndarray, depth: np.ndarray, uv: np.ndarray, z: np.ndarray,
                       ua: np.ndarray, ub: np.ndarray, cell: int = 4, max_taps: int = 9
                       ) -> np.ndarray:
    """Smear the image along the motion of the face during the exposure.

    ``uv`` (n, 2) pixel positions and ``z`` (n,) depths of the skin vertices at the frame
    instant, ``ua``/``ub`` (n, 2) their positions at the start and end of the exposure. The
    motion of the vertices the camera sees (z-buffer test) is splatted onto a coarse grid and
    smoothed into a dense field; every pixel then averages samples along its own motion
    (backdrop and hidden surfaces do not move).
    """
    h, w = depth.shape
    ui = np.rint(uv[:, 0]).astype(np.int64)
    vi = np.rint(uv[:, 1]).astype(np.int64)
    ok = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h) & np.isfinite(uv).all(axis=1)
    ok[ok] &= depth[vi[ok], ui[ok]] > z[ok] - 2.0
    if not np.any(ok):
        return rgb
    d = (ub - ua)[ok]
    gh, gw = (h + cell - 1) // cell, (w + cell - 1) // cell
    gi, gj = vi[ok] // cell, ui[ok] // cell
    acc = np.zeros((gh, gw, 3), np.float32)
    np.add.at(acc, (gi, gj, 0), d[:, 0])
    np.add.at(acc, (gi, gj, 1), d[:, 1])
    np.add.at(acc, (gi, gj, 2), 1.0)
    acc = cv2.GaussianBlur(acc, (0, 0), 1.5)
    wgt = acc[..., 2]
    field = np.where((wgt > 0.02)[..., None], acc[..., :2] / np.maximum(wgt, 1e-6)[..., None],
                     0.0).astype(np.float32)
    field = cv2.resize(field, (w, h), interpolation=cv2.INTER_LINEAR)
    # only the face moves: nothing in front of or behind it (backdrop) is smeared
    field[depth >= WALL_MM - 1.0] = 0.0
    taps = int(np.clip(np.ceil(np.abs(d).max()) + 1, 3, max_taps))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    out = np.zeros_like(rgb, dtype=np.float32)
    for s in np.linspace(-0.5, 0.5, taps, dtype=np.float32):
        out += cv2.remap(rgb, xx + s * field[..., 0], yy + s * field[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
    return out / taps


def _camera_effects(rgb: np.ndarray, depth: np.ndarray, camera: CameraIntrinsics,
                    remap, vignette: np.ndarray, d: CaptureDefects, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Lens distortion, blur, vignetting and noise on colour; noise and holes on depth."""
    rgb = np.asarray(rgb, dtype=np.float32)
    depth = np.asarray(depth, dtype=np.float32)
    if remap is not None:
        rgb = cv2.remap(rgb, remap[0], remap[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        depth = cv2.remap(depth, remap[0], remap[1], cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
    if d.optics_blur_px > 0:
        rgb = cv2.GaussianBlur(rgb, (0, 0), d.optics_blur_px)
    rgb *= vignette[..., None]
    np.maximum(rgb, 0.0, out=rgb)
    sigma = np.sqrt(np.float32(d.read_noise ** 2) + np.float32(d.shot_noise ** 2) * rgb)
    rgb += sigma * rng.standard_normal(rgb.shape, dtype=np.float32)
    color = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    valid = np.isfinite(depth)
    zf = np.where(valid, depth, np.float32(0.0))
    # holes at occluding edges and on steep slopes (the projector and sensor see differently)
    k = np.ones((3, 3), np.uint8)
    zmax = cv2.dilate(np.where(valid, depth, np.float32(-1e6)), k)
    zmin = cv2.erode(np.where(valid, depth, np.float32(1e6)), k)
    jump = (zmax - zmin) > d.depth_edge_mm
    gx = cv2.Sobel(zf, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    gy = cv2.Sobel(zf, cv2.CV_32F, 0, 1, ksize=1, scale=0.5)
    steep = (gx * gx + gy * gy) > d.depth_slope ** 2
    holes = jump | steep | (rng.random(depth.shape, dtype=np.float32) < d.depth_dropout)
    sig = np.float32(d.depth_noise_mm_at_1m) * (zf / np.float32(1000.0)) ** 2
    z = zf + sig * rng.standard_normal(depth.shape, dtype=np.float32)
    z[~valid | holes] = np.nan
    return color, z


# --------------------------------------------------------------------------------------- pictures
_STRIP_CLASSES = (("SIL",), ("P", "B", "M"), ("AA", "AE", "AH", "AY", "AW"), ("UW", "OW", "W", "AO"),
                  ("F", "V"), ("IY", "EH", "EY", "IH"), ("TH", "DH", "S", "Z", "CH", "JH"))


def strip_frames(gt, n: int = 6) -> list[int]:
    """Frames that show different mouth shapes: the middle frame of the first phone of each of
    silence, bilabial closure, open vowel, rounded vowel, lip tuck (f/v), spread vowel, ...;
    evenly spread frames fill up the rest."""
    phones = [str(p).upper().rstrip("012") for p in gt.phones]
    T = len(phones)
    runs, start = [], 0
    for i in range(1, T + 1):
        if i == T or phones[i] != phones[start]:
            runs.append((phones[start], start, i - 1))
            start = i
    picked: list[int] = []
    for cls in _STRIP_CLASSES:
        for lab, a, b in runs:
            if lab in cls and (lab != "SIL" or a == 0):
                picked.append((a + b) // 2)
                break
        if len(picked) == n:
            break
    for x in np.linspace(0, T - 1, n):
        if len(picked) >= n:
            break
        if all(abs(int(x) - p) > 3 for p in picked):
            picked.append(int(x))
    return sorted(picked)[:n]


def save_recording_strip(rec, path: str | Path, *, n: int = 6, frames: list[int] | None = None,
                         crop: float = 0.62, mark_hidden: bool = True) -> Path:
    """A strip of ``n`` frames of a recording (spread over it), cropped to the face, labelled
    with time and phoneme; hidden ground-truth dots are circled in red. Returns the PNG path."""
    gt = rec.groundtruth
    if frames is None and gt is not None:
        frames = strip_frames(gt, n)
    idx = frames or [int(round(x)) for x in np.linspace(0, rec.n_frames - 1, n)]
    w, h = rec.camera.width, rec.camera.height
    ch = int(round(h * crop * 1.25))
    cw = int(round(ch * 0.8))
    if gt is not None:
        centre = np.nanmedian(gt.dots_2d[idx].reshape(-1, 2), axis=0)
    else:
        centre = np.array([w / 2, h / 2])
    x0 = int(np.clip(centre[0] - cw / 2, 0, max(w - cw, 0)))
    y0 = int(np.clip(centre[1] - ch / 2, 0, max(h - ch, 0)))
    tiles = []
    for i in idx:
        img = cv2.cvtColor(rec.color(i), cv2.COLOR_RGB2BGR)
        if gt is not None and mark_hidden:
            for (u, v), ok in zip(gt.dots_2d[i], gt.dots_visible[i]):
                if not ok and np.isfinite(u) and np.isfinite(v):
                    cv2.circle(img, (int(round(u)), int(round(v))), 6, (40, 40, 230), 1,
                               cv2.LINE_AA)
        tile = img[y0:y0 + ch, x0:x0 + cw].copy()
        label = f"{i / rec.fps:4.2f} s"
        if gt is not None:
            label += f"  {gt.phones[i]}"
            hidden = int((~gt.dots_visible[i]).sum())
            sub = f"{hidden} hidden" if hidden else "all visible"
            cv2.putText(tile, sub, (6, tile.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(tile, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
        tiles.append(tile)
        tiles.append(np.full((tile.shape[0], 3, 3), 255, np.uint8))
    strip = np.concatenate(tiles[:-1], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), strip)
    return path
