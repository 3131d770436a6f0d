"""Recording folders: colour + depth frames, camera intrinsics and (for simulated captures) ground truth.

Layout (documented for users in ``docs/recording-format.md``)::

    <name>/
        camera.json          intrinsics, lens distortion, depth unit, fps, frame count, metadata
        frames/000000.png    colour frames, 8-bit RGB (or grey), numbered from 000000 without gaps
        depth/000000.png     optional: 16-bit single-channel depth registered to the colour frames,
                             z in ``depth_unit_mm`` millimetres, 0 = no measurement
        groundtruth.npz      optional: what really happened (simulated captures only)

:func:`open_recording` validates such a folder and reads frames lazily; :class:`RecordingWriter`
writes one into a temporary sibling folder and renames it into place when finished, so an
interrupted render never leaves a half-written recording under the final name.
Real RGB-D captures are brought in by exporting them into this layout.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.capture.camera import CameraIntrinsics
from app.errors import InputFileError, read_json_file

FORMAT = "viseme-studio-recording"
VERSION = 1
#: The most frames a recording may declare (a week at 25 frames/s would be 15 million).
MAX_FRAMES = 10_000_000
#: The largest frame file read (bytes).
MAX_FRAME_BYTES = 512 * 1024 * 1024
_FRAME_RE = re.compile(r"^(\d{6})\.png$")


# --------------------------------------------------------------------------------------- npz
def write_npz_deterministic(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an ``.npz`` whose bytes depend only on the arrays (fixed zip timestamps, sorted names).

    ``numpy.savez`` stamps the current time into the zip, so two identical saves differ; this one
    does not, which makes "same seed, same bytes" testable. Loads with ``np.load(allow_pickle=False)``.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            a = np.asarray(arrays[name])
            if a.dtype == object:
                raise TypeError(f"array '{name}' has dtype object; it would need pickle")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, a if a.flags.c_contiguous else a.copy(order="C"),
                                          allow_pickle=False)
    Path(path).write_bytes(buf.getvalue())


# --------------------------------------------------------------------------------------- ground truth
@dataclass
class GroundTruth:
    """What really happened during a simulated recording (T frames, K dots, n skin vertices).

    Attributes:
        times: (T,) float64 seconds, frame i at i / fps.
        vertices: (T, n, 3) float32 template skin in the head frame, mm.
        neutral_vertices: (n, 3) float32 the person's neutral skin (where the dots were painted).
        head_to_camera: (T, 4, 4) float64 rigid transform of the head frame into the camera frame.
        jaw_angle: (T,) float64 rad.
        dots_3d: (T, K, 3) float32 dot centres in the camera frame, mm.
        dots_2d: (T, K, 2) float32 dot centres in the (distorted) colour image, pixels.
        dots_visible: (T, K) bool, at least half of the dot is seen by the camera.
        dots_visible_fraction: (T, K) float32 in [0, 1], share of the dot's disc that is seen.
        dot_names: (K,) str.
        dot_triangles: (K,) int64 index into ``template.triangles()``.
        dot_bary: (K, 3) float64 barycentric coordinates of the dot centre in that triangle.
        phones: (T,) str phoneme under each frame ("sil" for silence).
        visemes: (T,) str viseme label of each frame.
        light_gain: (T,) float32 key-light intensity factor (the lighting change), 1 = nominal.
        blur_px: (T,) float32 largest image motion of the face during the exposure (the length
            of the motion-blur streaks), pixels.
        meta: free-form JSON-able dict (person, sentence, seed, template name ...).
    """

    times: np.ndarray
    vertices: np.ndarray
    neutral_vertices: np.ndarray
    head_to_camera: np.ndarray
    jaw_angle: np.ndarray
    dots_3d: np.ndarray
    dots_2d: np.ndarray
    dots_visible: np.ndarray
    dots_visible_fraction: np.ndarray
    dot_names: np.ndarray
    dot_triangles: np.ndarray
    dot_bary: np.ndarray
    phones: np.ndarray
    visemes: np.ndarray
    light_gain: np.ndarray
    blur_px: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_dots(self) -> int:
        return int(self.dot_names.shape[0])

    def hidden_share(self) -> np.ndarray:
        """(T,) share of the dots that are hidden in each frame."""
        return 1.0 - self.dots_visible.mean(axis=1)


# name -> (dtype kind, shape spec); "T", "K", "n" are checked to agree across arrays
_GT_SPEC: dict[str, tuple[str, tuple]] = {
    "times": ("f", ("T",)),
    "vertices": ("f", ("T", "n", 3)),
    "neutral_vertices": ("f", ("n", 3)),
    "head_to_camera": ("f", ("T", 4, 4)),
    "jaw_angle": ("f", ("T",)),
    "dots_3d": ("f", ("T", "K", 3)),
    "dots_2d": ("f", ("T", "K", 2)),
    "dots_visible": ("b", ("T", "K")),
    "dots_visible_fraction": ("f", ("T", "K")),
    "dot_names": ("U", ("K",)),
    "dot_triangles": ("i", ("K",)),
    "dot_bary": ("f", ("K", 3)),
    "phones": ("U", ("T",)),
    "visemes": ("U", ("T",)),
    "light_gain": ("f", ("T",)),
    "blur_px": ("f", ("T",)),
}
_GT_DTYPES = {"times": np.float64, "vertices": np.float32, "neutral_vertices": np.float32,
              "head_to_camera": np.float64,
              "jaw_angle": np.float64, "dots_3d": np.float32, "dots_2d": np.float32,
              "dots_visible": np.bool_, "dots_visible_fraction": np.float32,
              "dot_names": np.str_, "dot_triangles": np.int64, "dot_bary": np.float64,
              "phones": np.str_, "visemes": np.str_, "light_gain": np.float32,
              "blur_px": np.float32}


def save_groundtruth(gt: GroundTruth, path: str | Path) -> None:
    """Write ``groundtruth.npz`` (deterministic bytes; metadata as a JSON string array)."""
    arrays = {}
    for name, dt in _GT_DTYPES.items():
        a = np.asarray(getattr(gt, name))
        arrays[name] = a.astype(dt) if dt is not np.str_ else a.astype(str)
    arrays["meta_json"] = np.array(json.dumps(gt.meta, sort_keys=True))
    write_npz_deterministic(path, arrays)


# name -> (lo, hi) bounds of the values of a ground-truth array (mm, px, rad, s, shares)
_GT_BOUNDS: dict[str, tuple[float, float]] = {
    "times": (0.0, 24 * 3600.0), "vertices": (-1e5, 1e5), "neutral_vertices": (-1e5, 1e5),
    "head_to_camera": (-1e6, 1e6), "jaw_angle": (-np.pi, np.pi), "dots_3d": (-1e6, 1e6),
    "dots_2d": (-1e6, 1e6), "dots_visible_fraction": (0.0, 1.0), "dot_bary": (-1e-6, 1.0 + 1e-6),
    "light_gain": (0.0, 100.0), "blur_px": (0.0, 1e5), "dot_triangles": (0, 2**31 - 1),
}


def load_groundtruth(path: str | Path, n_frames: int | None = None) -> GroundTruth:
    """Read and validate ``groundtruth.npz``; ``n_frames`` (if given) must match its frame count.

    Every array is checked before it is allocated (dtype, axes, sizes agreeing across arrays)
    and after (finite, within plausible bounds: :data:`_GT_BOUNDS`); times start at or after 0
    and increase; ``head_to_camera`` is rigid; barycentric weights sum to 1.
    """
    from app.guarded import NpzReader, json_text_array

    path = Path(path)
    dims: dict[str, int] = {}
    if n_frames is not None:
        dims["T"] = int(n_frames)
    data: dict[str, np.ndarray] = {}
    with NpzReader(path, "a ground-truth file (.npz)") as z:
        for name, (kind, spec) in _GT_SPEC.items():
            kinds = {"f": "fiu", "i": "iu", "b": "b", "U": "U"}[kind]
            dtype, shape = z.header(name)
            if dtype.kind not in kinds:
                raise InputFileError(path, f"expected dtype kind '{kind}', got {dtype}", field=name)
            if len(shape) != len(spec):
                raise InputFileError(path, f"expected {len(spec)} dimensions, got shape {shape}",
                                     field=name)
            for axis, want in enumerate(spec):
                got = shape[axis]
                if isinstance(want, str):
                    if want in dims and dims[want] != got:
                        what = {"T": "frames", "K": "dots", "n": "vertices"}[want]
                        raise InputFileError(path, f"has {got} {what} on axis {axis}, expected "
                                             f"{dims[want]}", field=name)
                    dims[want] = got
                elif got != want:
                    raise InputFileError(path, f"axis {axis} has length {got}, expected {want}",
                                         field=name)
            a = z.get(name)
            if a.dtype.kind in "fiu" and a.size:
                if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                    raise InputFileError(path, "contains NaN or infinite values", field=name)
                lo, hi = _GT_BOUNDS.get(name, (-np.inf, np.inf))
                if a.min() < lo or a.max() > hi:
                    raise InputFileError(path, f"values from {a.min():.6g} to {a.max():.6g} lie "
                                               f"outside [{lo:g}, {hi:g}]", field=name)
            if a.dtype.kind == "U" and a.dtype.itemsize > 4 * 256:
                raise InputFileError(path, f"strings of up to {a.dtype.itemsize // 4} characters",
                                     field=name)
            data[name] = a
        meta = json_text_array(z, "meta_json") if "meta_json" in z else {}
    if not isinstance(meta, dict):
        raise InputFileError(path, "expected a JSON object", field="meta_json")
    if dims.get("T", 0) < 1:
        raise InputFileError(path, "no frames", field="times")
    if np.any(np.diff(data["times"]) <= 0):
        raise InputFileError(path, "frame times must increase", field="times")
    r = data["head_to_camera"][:, :3, :3].astype(np.float64)
    rtr = np.einsum("tji,tjk->tik", r, r)
    if (np.abs(rtr - np.eye(3)).max(initial=0.0) > 1e-4 or np.any(np.linalg.det(r) < 0)
            or np.abs(data["head_to_camera"][:, 3] - [0, 0, 0, 1]).max(initial=0.0) > 1e-9):
        raise InputFileError(path, "not a rigid transform in every frame", field="head_to_camera")
    bary = data["dot_bary"]
    if bary.size and np.abs(bary.sum(axis=1) - 1.0).max() > 1e-6:
        raise InputFileError(path, "barycentric weights must sum to 1", field="dot_bary")
    fields = {name: np.asarray(data[name]).astype(dt) if dt is not np.str_ else data[name]
              for name, dt in _GT_DTYPES.items()}
    return GroundTruth(**fields, meta=meta)


def _read_png(p: Path, size: tuple[int, int] | None, what: str, *,
              size_source: str = "camera.json says", missing: str = "missing") -> np.ndarray:
    """Decode the PNG file ``p`` (a regular file; its header size is checked against ``size``
    (width, height) before any pixel is allocated)."""
    from app.guarded import read_regular_bytes

    raw = read_regular_bytes(p, what, max_bytes=MAX_FRAME_BYTES, missing=missing)
    if raw[:8] != b"\x89PNG\r\n\x1a\n" or len(raw) < 33 or raw[12:16] != b"IHDR":
        raise InputFileError(p, f"not a readable PNG image (damaged or another format): "
                                f"expected {what}")
    w, h = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    if size is not None and (w, h) != size:
        raise InputFileError(p, f"image is {w}x{h} but {size_source} {size[0]}x{size[1]}")
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputFileError(p, "not a readable PNG image (damaged)")
    return img


# --------------------------------------------------------------------------------------- reading
class Recording:
    """A validated recording folder; frames are read on demand."""

    def __init__(self, path: Path, camera: CameraIntrinsics, fps: float, n_frames: int,
                 has_depth: bool, meta: dict):
        self.path = path
        self.camera = camera
        self.fps = fps
        self.n_frames = n_frames
        self.has_depth = has_depth
        self.meta = meta
        self._groundtruth: GroundTruth | None = None

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return (f"Recording({str(self.path)!r}, {self.n_frames} frames at {self.fps:g} fps, "
                f"{self.camera.width}x{self.camera.height}, depth={self.has_depth})")

    @property
    def times(self) -> np.ndarray:
        """(T,) seconds."""
        return np.arange(self.n_frames) / self.fps

    def frame_path(self, i: int) -> Path:
        return self.path / "frames" / f"{self._check_index(i):06d}.png"

    def depth_path(self, i: int) -> Path:
        return self.path / "depth" / f"{self._check_index(i):06d}.png"

    def _check_index(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} out of range 0..{self.n_frames - 1}")
        return i

    def color(self, i: int) -> np.ndarray:
        """(h, w, 3) uint8 RGB colour frame i (grey frames are expanded to 3 channels)."""
        p = self.frame_path(i)
        img = _read_png(p, self.camera.size, "an 8-bit colour frame")
        if img.dtype != np.uint8:
            raise InputFileError(p, f"expected 8-bit colour, got {img.dtype}")
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        elif img.ndim != 3 or img.shape[2] not in (3, 4):
            raise InputFileError(p, f"expected an RGB image, got shape {img.shape}")
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        else:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        self._check_size(p, img)
        return img

    def gray(self, i: int) -> np.ndarray:
        """(h, w) uint8 luminance of frame i (what a dot tracker works on)."""
        return cv2.cvtColor(self.color(i), cv2.COLOR_RGB2GRAY)

    def depth_raw(self, i: int) -> np.ndarray:
        """(h, w) uint16 depth frame i in units of ``camera.depth_unit_mm``, 0 = no data."""
        if not self.has_depth:
            raise InputFileError(self.path, "this recording has no depth/ folder")
        p = self.depth_path(i)
        d = _read_png(p, self.camera.size, "a 16-bit depth frame")
        if d.dtype != np.uint16 or d.ndim != 2:
            raise InputFileError(p, f"expected a 16-bit single-channel depth image, got "
                                 f"{d.dtype} with shape {d.shape}")
        self._check_size(p, d)
        return d

    def depth_mm(self, i: int) -> np.ndarray:
        """(h, w) float32 z-depth of frame i in millimetres, NaN where there is no measurement."""
        d = self.depth_raw(i).astype(np.float32) * np.float32(self.camera.depth_unit_mm)
        d[d == 0] = np.nan
        return d

    def _check_size(self, p: Path, img: np.ndarray) -> None:
        h, w = img.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise InputFileError(p, f"image is {w}x{h} but camera.json says "
                                 f"{self.camera.width}x{self.camera.height}")

    @property
    def groundtruth(self) -> GroundTruth | None:
        """The ground truth (validated on first access), or None for a real capture."""
        p = self.path / "groundtruth.npz"
        if self._groundtruth is None and (p.exists() or p.is_symlink()):
            self._groundtruth = load_groundtruth(p, self.n_frames)
        return self._groundtruth


def _numbered_pngs(folder: Path) -> list[int]:
    """Frame numbers of ``NNNNNN.png`` files in ``folder``; must run 0..n-1 without gaps."""
    nums = []
    stray = []
    for entry in os.listdir(folder):
        m = _FRAME_RE.match(entry)
        if m:
            nums.append(int(m.group(1)))
        elif not entry.startswith("."):
            stray.append(entry)
    if stray:
        raise InputFileError(folder / sorted(stray)[0], "unexpected file: frames must be named "
                             "NNNNNN.png (six digits, from 000000)")
    nums.sort()
    if not nums:
        raise InputFileError(folder, "no frames (expected 000000.png, 000001.png, ...)")
    for want, got in enumerate(nums):
        if want != got:
            raise InputFileError(folder / f"{want:06d}.png",
                                 f"missing: frames must be numbered without gaps "
                                 f"(found {len(nums)} frames up to {nums[-1]:06d}.png)")
    return nums


def read_camera_json(path: Path) -> tuple[CameraIntrinsics, float, dict]:
    """Parse ``camera.json``: (intrinsics, fps, the whole JSON object).

    ``fps`` must lie in [1, 10000]; ``n_frames``, when present, is a whole number >= 1."""
    from app.guarded import integer, number, string

    d = read_json_file(path, missing="missing: a recording folder needs camera.json")
    if not isinstance(d, dict):
        raise InputFileError(path, "expected a JSON object")
    fmt = string(d, "format", path, default=FORMAT, max_len=200)
    if fmt != FORMAT:
        raise InputFileError(path, f"not a recording description (format {fmt!r}, expected "
                             f"{FORMAT!r})", field="format")
    version = d.get("version", VERSION)
    if type(version) is not int or not 1 <= version <= VERSION:
        raise InputFileError(path, f"unsupported version {version!r:.20} (this program "
                             f"reads up to {VERSION})", field="version")
    camera = CameraIntrinsics.from_dict(d, path)
    fps = number(d, "fps", path, lo=1.0, hi=10000.0, unit="frames/s")
    if "n_frames" in d and d["n_frames"] is not None:
        d = dict(d, n_frames=integer(d, "n_frames", path, lo=1, hi=MAX_FRAMES))  # 25.0 -> 25
    return camera, float(fps), d


def open_recording(path: str | Path) -> Recording:
    """Open and validate a recording folder (see the module docstring for the layout).

    Checks ``camera.json``, that frames are numbered without gaps, that the depth frames (if any)
    match the colour frames one to one, and the size of the first frame; raises
    :class:`InputFileError` naming the file and problem.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputFileError(path, "not a folder: a recording is a folder with camera.json, "
                             "frames/ and depth/")
    camera, fps, d = read_camera_json(path / "camera.json")
    frames = path / "frames"
    if not frames.is_dir():
        raise InputFileError(frames, "missing: a recording needs a frames/ folder of NNNNNN.png")
    n = len(_numbered_pngs(frames))
    declared = d.get("n_frames")
    if declared is not None and declared != n:
        raise InputFileError(path / "camera.json", f"says {declared} frames but frames/ holds {n} "
                             f"(truncated recording?)", field="n_frames")
    depth = path / "depth"
    has_depth = depth.is_dir()
    if has_depth:
        nd = len(_numbered_pngs(depth))
        if nd != n:
            raise InputFileError(depth, f"holds {nd} depth frames but frames/ holds {n}")
    rec = Recording(path, camera, fps, n, has_depth, d)
    rec.color(0)
    if has_depth:
        rec.depth_raw(0)
    return rec


# --------------------------------------------------------------------------------------- writing
class RecordingWriter:
    """Write a recording folder atomically::

        with RecordingWriter(out, camera, fps=25) as w:
            for i, (rgb, depth_mm) in enumerate(frames):
                w.write_frame(i, rgb, depth_mm)
            w.set_groundtruth(gt)
        # the folder appears under ``out`` only here; on an exception nothing is left behind

    ``overwrite=True`` replaces an existing recording folder at ``out``.
    """

    def __init__(self, out: str | Path, camera: CameraIntrinsics, fps: float, *,
                 meta: dict | None = None, overwrite: bool = False, with_depth: bool = True):
        self.out = Path(out)
        self.camera = camera
        self.fps = float(fps)
        self.meta = dict(meta or {})
        self.overwrite = overwrite
        self.with_depth = with_depth
        if self.out.exists():
            if not overwrite:
                raise InputFileError(self.out, "already exists (use overwrite to replace it)")
            if not self.out.is_dir() or (any(self.out.iterdir())
                                         and not (self.out / "camera.json").exists()):
                raise InputFileError(self.out, "exists and is not a recording folder; refusing "
                                     "to replace it")
        self.tmp = self.out.parent / f".{self.out.name}.tmp-{os.getpid()}"
        self._n = 0
        self._gt: GroundTruth | None = None

    def __enter__(self) -> RecordingWriter:
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        (self.tmp / "frames").mkdir(parents=True)
        if self.with_depth:
            (self.tmp / "depth").mkdir()
        return self

    def write_frame(self, i: int, rgb: np.ndarray, depth_mm: np.ndarray | None = None) -> None:
        """Write frame ``i`` (frames must come in order 0, 1, ...).

        ``rgb``: (h, w, 3) uint8; ``depth_mm``: (h, w) float mm with NaN or 0 for no data.
        """
        if i != self._n:
            raise ValueError(f"frames must be written in order: expected {self._n}, got {i}")
        h, w = rgb.shape[:2]
        if (w, h) != self.camera.size or rgb.dtype != np.uint8:
            raise ValueError(f"frame {i}: expected uint8 {self.camera.size}, got {rgb.dtype} "
                             f"{w}x{h}")
        cv2.imwrite(str(self.tmp / "frames" / f"{i:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if self.with_depth:
            if depth_mm is None:
                raise ValueError(f"frame {i}: this writer expects depth frames")
            raw = np.nan_to_num(np.asarray(depth_mm, dtype=np.float64) / self.camera.depth_unit_mm,
                                nan=0.0)
            raw = np.clip(np.rint(raw), 0, 65535).astype(np.uint16)
            cv2.imwrite(str(self.tmp / "depth" / f"{i:06d}.png"), raw)
        self._n += 1

    def set_groundtruth(self, gt: GroundTruth) -> None:
        self._gt = gt

    def camera_json(self) -> dict:
        d = dict(self.meta)
        d.update({"format": FORMAT, "version": VERSION,
             "axes": "camera frame: x right, y down, z forward (OpenCV), mm; pixel centres at "
                     "integer coordinates",
             **self.camera.to_dict(), "fps": self.fps, "n_frames": self._n,
             "depth_registered_to_color": True})
        return d

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            if self._n == 0:
                raise ValueError("no frames were written")
            if self._gt is not None:
                if self._gt.n_frames != self._n:
                    raise ValueError(f"ground truth has {self._gt.n_frames} frames, recording "
                                     f"{self._n}")
                save_groundtruth(self._gt, self.tmp / "groundtruth.npz")
            (self.tmp / "camera.json").write_text(json.dumps(self.camera_json(), indent=1) + "\n",
                                                  encoding="utf-8")
            if self.out.exists():
                old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
                os.replace(self.out, old)
                os.replace(self.tmp, self.out)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(self.tmp, self.out)
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
