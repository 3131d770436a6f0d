"""The readers under test for ``benchmarks/fuzz_readers.py``: seeds (real sample files), how
input i is made from them, how it is read, and the sanity checks a result must pass (written
here, independently of the readers' own limits)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fuzz_mutations import mutate_npz, mutate_text, mutate_wav, special_file


# ------------------------------------------------------------------------------- seeds
@dataclass
class Reader:
    """One reader under test: ``make(rng, work) -> target`` builds input i in folder ``work``;
    ``read(target) -> result``; ``check(result, target) -> str | None`` names nonsense."""

    name: str
    make: Callable
    read: Callable
    check: Callable
    cost: float = 1.0   # share of a time budget (relative)


#: "text": a file a person can read and edit as text (lines, JSON): the target is 10^5 inputs;
#: "binary": .npz arrays, WAV, PNG frames, glTF binary, C3D, or a folder mixing them: 10^4.
KINDS = {"textgrid": "text", "lab": "text", "tsv": "text", "pho": "text", "transcription": "text",
         "camera": "text", "dots": "text", "library": "text", "project": "binary",
         "recording": "binary", "groundtruth": "binary", "scan": "binary", "template": "binary",
         "ict": "binary", "audio": "binary", "obj": "text", "ply": "binary", "gltf": "binary",
         "mesh_import": "binary", "character_obj": "text", "markers_csv": "text",
         "c3d": "binary", "markers_npz": "binary", "manifest": "text",
         "face_space": "binary", "project_contents": "binary"}

#: How the table names each reader.
LABELS = {"textgrid": "TextGrid", "lab": "HTK .lab", "tsv": "TSV/CSV", "pho": ".pho",
          "transcription": "transcription JSON", "camera": "camera.json", "dots": "dot layout",
          "library": "library", "obj": "OBJ mesh (+ MTL, texture)",
          "character_obj": "character OBJ (viseme-space, face-space)",
          "markers_csv": "marker CSV", "manifest": "sequence export manifest",
          "project": "project folder", "project_contents": "project: performances, characters",
          "recording": "recording folder (frames, ground truth)",
          "groundtruth": "ground-truth .npz", "scan": "scan (.npz and folder)",
          "template": "template .npz", "ict": "ICT model .npz", "audio": "audio (WAV)",
          "face_space": "Face Space .npz", "markers_npz": "marker .npz (AnimFace)",
          "ply": "PLY mesh (binary, ASCII)", "gltf": "GLB / glTF mesh", "c3d": "marker C3D",
          "mesh_import": "mesh import as a scan"}


# The sanity checks are written here, independently of the readers' own limits.
MAX_TIME = 24 * 3600.0
STYLE_BOUNDS = {"amplitude": (0.05, 5.0), "speed": (0.05, 5.0), "asymmetry": (-1.0, 1.0),
                "rounding": (0.0, 1.0), "jaw_bias": (-0.5, 0.5), "token_jitter": (0.0, 1.0),
                "timing_jitter_s": (0.0, 0.2)}
TEXTURE_BOUNDS = {"tone": (0.0, 1.0), "redness": (0.0, 1.0), "blotch": (0.0, 1.0),
                  "freckles": (0.0, 1.0), "moles": (0.0, 100.0), "brow_darkness": (0.0, 1.0),
                  "beard": (0.0, 1.0), "lines": (0.0, 1.0), "seed": (0, 2**31 - 1)}


def _phone_check(track, target) -> str | None:
    from app.model.speech.phonemes import PHONE_SET

    lines = 1
    with contextlib.suppress(OSError):
        with open(target, "rb") as fh:
            lines = fh.read().count(b"\n") + 1
    for p in track.phones:
        if not (math.isfinite(p.start) and math.isfinite(p.end) and 0 <= p.start < p.end
                <= MAX_TIME):
            return f"phone {p.label} {p.start}-{p.end} s"
        if p.label not in PHONE_SET:
            return f"label {p.label!r}"
    if len(track.phones) > 64 * lines + 2 * len(track.words) + 8:
        return f"{len(track.phones)} phones from {lines} lines"
    return None


def _interval_ok(s, e) -> bool:
    return math.isfinite(s) and math.isfinite(e) and 0 <= s < e <= MAX_TIME


class Seeds:
    """The seed files, made once per run in ``root``."""

    def __init__(self, root: Path):
        from app.model.studio.library import load_prompts

        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        self.tracks = [s.phoneme_track() for s in load_prompts()][:6]
        self.data = _shared_data()

    def phoneme_files(self, suffix: str) -> list[bytes]:
        from app.io import phoneme_files as pf

        out = []
        writer = {".TextGrid": pf.write_textgrid, ".lab": pf.write_lab, ".tsv": pf.write_table,
                  ".csv": pf.write_table, ".pho": pf.write_pho}[suffix]
        for k, t in enumerate(self.tracks):
            p = self.root / f"seed{k}{suffix}"
            writer(t, p)
            out.append(p.read_bytes())
            if suffix == ".lab":
                pf.write_lab(t, p, style="festival")
                out.append(p.read_bytes())
        if self.data is not None:
            pattern = {".TextGrid": "mfa-aligned-speech/*.TextGrid", ".pho": "espeak-mbrola/*.pho",
                       ".lab": "*/*.lab"}.get(suffix)
            if pattern:
                out += [p.read_bytes() for p in sorted(self.data.glob(pattern))[:6]]
        return out


def _shared_data() -> Path | None:
    from app.datasets import dataset

    d = dataset("mfa-aligned-speech")
    return d.parent if d is not None else None


def _file_reader(name: str, suffix: str, seeds: list[bytes], read, check, *, kind: str = "text",
                 cost: float = 1.0) -> Reader:
    def make(rng, work: Path):
        target = work / f"input{suffix}"
        seed = seeds[int(rng.integers(0, len(seeds)))]
        if rng.random() < 0.04:
            target.write_bytes(seed)
            special_file(target, rng)
            return target
        if kind == "text":
            data = mutate_text(seed, rng, json_like=suffix == ".json")
        elif kind == "npz":
            data = mutate_npz(seed, rng)
        else:
            data = mutate_wav(seed, rng)
        target.write_bytes(data)
        return target

    return Reader(name, make, read, check, cost)


def _folder_reader(name: str, seed_dir: Path, files: list[str], read, check, *,
                   cost: float = 1.0) -> Reader:
    """Mutates one file of a copy of ``seed_dir`` (text, .npz or PNG by its suffix)."""

    def make(rng, work: Path):
        target = work / seed_dir.name
        shutil.copytree(seed_dir, target, symlinks=True)
        rel = files[int(rng.integers(0, len(files)))]
        f = target / rel
        if rng.random() < 0.06:
            special_file(f, rng)
            return target
        data = f.read_bytes()
        if f.suffix == ".npz":
            data = mutate_npz(data, rng)
        elif f.suffix == ".png":
            b = bytearray(data)
            if rng.random() < 0.5 and len(b) > 24:  # forge the IHDR size
                b[16:24] = int(rng.choice([1, 2 ** 16, 2 ** 31 - 1])).to_bytes(4, "big") * 2
            else:
                for _ in range(int(rng.integers(1, 6))):
                    b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
            data = bytes(b)
        else:
            data = mutate_text(data, rng, json_like=f.suffix == ".json")
        f.write_bytes(data)
        return target

    return Reader(name, make, read, check, cost)


def build_readers(root: Path, names=None) -> dict[str, Reader]:
    """Every reader of the program with its seeds (made in ``root``); ``names``: the readers
    wanted (None: all; readers with costly seeds are only built when wanted)."""
    from app.io import phoneme_files as pf

    seeds = Seeds(root)
    readers: dict[str, Reader] = {}
    readers["textgrid"] = _file_reader("TextGrid", ".TextGrid", seeds.phoneme_files(".TextGrid"),
                                       pf.read_textgrid, _phone_check, cost=4)
    readers["lab"] = _file_reader("HTK .lab", ".lab", seeds.phoneme_files(".lab"), pf.read_lab,
                                  _phone_check, cost=2)
    readers["tsv"] = _file_reader("TSV/CSV", ".tsv", seeds.phoneme_files(".tsv")
                                  + seeds.phoneme_files(".csv"), pf.read_table, _phone_check,
                                  cost=2)
    readers["pho"] = _file_reader(".pho", ".pho", seeds.phoneme_files(".pho"), pf.read_pho,
                                  _phone_check, cost=2)
    readers["transcription"] = _transcription_reader(root, seeds)
    readers["project"] = _project_reader(root)
    rec = _recording_seed(root)
    readers["camera"] = _file_reader("camera.json", ".json", [(rec / "camera.json").read_bytes()],
                                     _read_camera, _camera_check, cost=2)
    readers["recording"] = _folder_reader(
        "recording folder", rec, ["camera.json", "groundtruth.npz", "frames/000000.png",
                                  "depth/000000.png", "frames/000001.png"],
        _read_recording, _recording_check, cost=2)
    readers["groundtruth"] = _file_reader("ground-truth .npz", ".npz",
                                          [(rec / "groundtruth.npz").read_bytes()],
                                          _read_groundtruth, _gt_check, kind="npz", cost=2)
    readers["scan"] = _scan_reader(root)
    readers["dots"] = _file_reader("dot layout", ".json", [_dots_seed(root)], _read_dots,
                                   _dots_check, cost=2)
    from app.io.template_io import builtin_template_path

    readers["template"] = _file_reader("template .npz", ".npz",
                                       [builtin_template_path().read_bytes()], _read_template,
                                       _template_check, kind="npz", cost=3)
    ict = _ict_seed(root)
    if ict is not None:
        readers["ict"] = _file_reader("ICT model .npz", ".npz", [ict], _read_ict, _template_check,
                                      kind="npz", cost=2)
    readers["library"] = _file_reader("library", ".json", [_library_seed()], _read_library,
                                      _library_check, cost=3)
    readers["audio"] = _file_reader("audio", ".wav", [_wav_seed(root)], _read_audio,
                                    _audio_check, kind="wav", cost=2)
    from fuzz_seeds_more import more_readers

    readers.update(more_readers(root / "more", seeds.data, names))
    return readers


def _transcription_reader(root: Path, seeds: Seeds) -> Reader:
    from app.io import phoneme_files as pf
    from app.model.speech.transcription import transcribe

    blobs = []
    for k, t in enumerate(seeds.tracks[:3]):
        p = root / f"tr{k}.json"
        pf.write_transcription_json(transcribe(t), p)
        blobs.append(p.read_bytes())

    def check(tr, target):
        for v in tr.visemes:
            if not _interval_ok(v.start, v.end):
                return f"viseme {v.viseme} {v.start}-{v.end}"
        for s, e in tr.tongue:
            if not _interval_ok(s, e):
                return f"tongue {s}-{e}"
        if not (0 <= tr.bilabial_lead <= 0.5 and 0 <= tr.min_pause <= 1):
            return f"bilabial lead {tr.bilabial_lead}, min pause {tr.min_pause}"
        return _phone_check(tr.phonemes, target)

    return _file_reader("transcription JSON", ".json", blobs, pf.read_transcription_json, check,
                        cost=2)


def _project_reader(root: Path) -> Reader:
    from app.io.project.document import Project

    p = Project.new("fuzz")
    p.set_value("settings", {"fps": 25, "name": "take 1", "weights": [0.25, 0.75],
                             "nested": {"a": [1, 2, {"b": None}]}})
    p.set_value("flag", True)
    p.set_array("dots", np.arange(24, dtype=np.float32).reshape(2, 4, 3))
    p.set_array("labels", np.array(["sil", "p", "a"]))
    folder = p.save(root / "seed.vsproj")
    files = ["project.json"] + [f"arrays/{f.name}" for f in sorted((folder / "arrays").iterdir())]

    def read(target):
        return Project.load(target)

    def check(proj, target):
        values, arrays = proj.snapshot()
        for k, a in arrays.items():
            if a.dtype.hasobject or a.dtype.names is not None:
                return f"array {k} of dtype {a.dtype}"
        json.dumps(values, allow_nan=False)
        return None

    return _folder_reader("project", folder, files, read, check, cost=2)


def _recording_seed(root: Path) -> Path:
    from app.capture.camera import CameraIntrinsics
    from app.capture.recording import GroundTruth, RecordingWriter

    T, K, n, W, H = 2, 3, 5, 32, 24
    cam = CameraIntrinsics.looking_at_face(np.zeros(3), width=W, height=H, focal_px=40.0)
    rng = np.random.default_rng(0)
    h2c = np.repeat(np.eye(4)[None], T, axis=0)
    gt = GroundTruth(times=np.arange(T) / 25.0, vertices=rng.normal(size=(T, n, 3)),
                     neutral_vertices=rng.normal(size=(n, 3)), head_to_camera=h2c,
                     jaw_angle=np.zeros(T), dots_3d=rng.normal(size=(T, K, 3)),
                     dots_2d=rng.uniform(0, 20, size=(T, K, 2)),
                     dots_visible=np.ones((T, K), bool), dots_visible_fraction=np.ones((T, K)),
                     dot_names=np.array(["d0", "d1", "d2"]), dot_triangles=np.arange(K),
                     dot_bary=np.full((K, 3), 1 / 3), phones=np.array(["sil", "p"]),
                     visemes=np.array(["neutral", "bilabial_widened"]),
                     light_gain=np.ones(T), blur_px=np.zeros(T), meta={"person": "fuzz"})
    out = root / "rec"
    with RecordingWriter(out, cam, fps=25, overwrite=True) as w:
        for i in range(T):
            w.write_frame(i, rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                          np.full((H, W), 600.0))
        w.set_groundtruth(gt)
    return out


def _read_camera(target):
    from app.capture.recording import read_camera_json

    return read_camera_json(Path(target))


def _camera_check(result, target) -> str | None:
    cam, fps, d = result
    if not (1 <= cam.width <= 100_000 and 1 <= cam.height <= 100_000):
        return f"size {cam.width}x{cam.height}"
    if not (0 < cam.fx <= 1e6 and 0 < cam.fy <= 1e6):
        return f"focal {cam.fx} {cam.fy}"
    if not (-cam.width <= cam.cx <= 2 * cam.width and -cam.height <= cam.cy <= 2 * cam.height):
        return f"principal point {cam.cx} {cam.cy}"
    if not 1e-4 <= cam.depth_unit_mm <= 100:
        return f"depth unit {cam.depth_unit_mm}"
    if not 1 <= fps <= 10000:
        return f"fps {fps}"
    nf = d.get("n_frames")
    if nf is not None and (type(nf) is not int or nf < 1):
        return f"n_frames {nf!r:.30}"
    if not np.all(np.isfinite(cam.dist_coeffs)) or np.abs(cam.dist_coeffs).max() > 1e4:
        return f"distortion {cam.dist_coeffs}"
    return None


def _read_recording(target):
    from app.capture.recording import open_recording

    rec = open_recording(target)
    gt = rec.groundtruth
    frames = [rec.color(i) for i in range(rec.n_frames)]
    if rec.has_depth:
        frames += [rec.depth_mm(i) for i in range(rec.n_frames)]
    return rec, gt, frames


def _recording_check(result, target) -> str | None:
    rec, gt, frames = result
    problem = _camera_check((rec.camera, rec.fps, rec.meta), target)
    if problem:
        return problem
    return _gt_check(gt, target) if gt is not None else None


def _read_groundtruth(target):
    from app.capture.recording import load_groundtruth

    return load_groundtruth(target)


def _gt_check(gt, target) -> str | None:
    t = gt.times
    if t.size == 0 or t.min() < 0 or np.any(np.diff(t) <= 0) or t.max() > 86400:
        return "times"
    r = gt.head_to_camera[:, :3, :3]
    if np.abs(np.einsum("tji,tjk->tik", r, r) - np.eye(3)).max() > 1e-3:
        return "non-rigid head_to_camera"
    if np.abs(gt.dot_bary.sum(axis=1) - 1).max(initial=0) > 1e-5 or gt.dot_bary.min() < -1e-5:
        return "barycentric weights"
    for name in ("vertices", "dots_3d", "dots_2d", "jaw_angle", "light_gain", "blur_px"):
        a = getattr(gt, name)
        if not np.all(np.isfinite(a)) or np.abs(a).max(initial=0) > 1e6:
            return f"{name} values"
    if not (0 <= gt.dots_visible_fraction.min(initial=0) and gt.dots_visible_fraction.max(
            initial=0) <= 1):
        return "visible fraction"
    return None


def _scan_reader(root: Path) -> Reader:
    from app.io.scans.cylindrical import load_scan, save_scan
    from app.model.remesh.scan import CylindricalScan

    rng = np.random.default_rng(1)
    radius = rng.uniform(60, 110, (12, 16)).astype(np.float32)
    radius[0, :3] = np.nan
    scan = CylindricalScan(radius=radius, texture=rng.integers(0, 255, (12, 16, 3), np.uint8),
                           angle0=-1.0, angle_step=0.1, height0=120.0, height_step=1.0,
                           axis_x=0.0, axis_z=-10.0, meta={"source": "fuzz"})
    npz = save_scan(scan, root / "seed.scan.npz")
    folder = save_scan(scan, root / "seedscan")

    def check(s, target) -> str | None:
        if not (0 < s.angle_step <= np.pi and 0 < s.height_step <= 100):
            return f"steps {s.angle_step} {s.height_step}"
        for f in ("angle0", "height0", "axis_x", "axis_z"):
            if not abs(getattr(s, f)) <= 1e4:
                return f"{f} {getattr(s, f)}"
        r = s.radius[np.isfinite(s.radius)]
        if r.size == 0 or r.min() < 0 or r.max() > 5000:
            return "no range data or radius out of range"
        return None

    file_reader = _file_reader("scan", ".npz", [npz.read_bytes()], load_scan, check, kind="npz")
    folder_reader = _folder_reader("scan", folder, ["scan.json", "range.png", "texture.png"],
                                   load_scan, check)

    def make(rng, work):
        return (file_reader if rng.random() < 0.6 else folder_reader).make(rng, work)

    return Reader("scan", make, load_scan, check, cost=2)


def _dots_seed(root: Path) -> bytes:
    from app.model.head.dot_layout import DotLayout, save_dot_layout

    layout = DotLayout(names=np.array(["lip_0", "lip_1", "cheek_l"]), triangles=np.array([3, 8, 40]),
                       bary=np.array([[0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3], [1.0, 0.0, 0.0]]),
                       groups=np.array(["lips", "lips", "cheek"]),
                       radius_mm=np.array([1.25, 1.25, 1.6]), template_name="generic head")
    p = root / "dots.json"
    save_dot_layout(layout, p)
    return p.read_bytes()


def _read_dots(target):
    from app.model.head.dot_layout import load_dot_layout

    return load_dot_layout(target, n_triangles=5000)


def _dots_check(layout, target) -> str | None:
    if not np.all(np.isfinite(layout.radius_mm)) or layout.radius_mm.min() <= 0:
        return f"radius {layout.radius_mm}"
    b = layout.bary
    if not np.all(np.isfinite(b)) or b.min() < -1e-6 or np.abs(b.sum(axis=1) - 1).max() > 1e-5:
        return "barycentric weights"
    if len(set(layout.names.tolist())) != layout.n_dots:
        return "duplicate names"
    if layout.triangles.min() < 0 or layout.triangles.max() >= 5000:
        return "triangle index"
    return None


def _read_template(target):
    from app.io.template_io import load_template

    return load_template(target)


def _template_check(t, target) -> str | None:
    v = np.asarray(t.vertices)
    if not np.all(np.isfinite(v)) or np.abs(v).max() > 1e4:
        return f"vertices up to {np.abs(v).max():.3g}"
    if t.faces.dtype.kind not in "iu":
        return f"faces of dtype {t.faces.dtype}"
    if t.texture is not None and (t.texture.dtype != np.uint8 or t.texture.ndim != 3):
        return f"texture {t.texture.dtype} {t.texture.shape}"
    for p in t.parts.values():
        if np.abs(p.vertices).max(initial=0) > 1e4:
            return f"part {p.name} vertices"
    return None


def _ict_seed(root: Path) -> bytes | None:
    """The ICT model without its identity deltas (unused by the importer; keeps inputs small)."""
    from app.datasets import dataset

    d = dataset("ict-facekit")
    if d is None:
        return None
    with np.load(d / "ict_face_model_light.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("identity")}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _read_ict(target):
    from app.io.ict import load_ict_template

    return load_ict_template(target)


def _library_seed() -> bytes:
    from app.io.library_io import build_default_library, dumps, library_to_json

    return dumps(library_to_json(build_default_library(small=True))).encode()


def _read_library(target):
    from app.io.library_io import load_library

    return load_library(target)


def _library_check(lib, target) -> str | None:
    if lib.seed < 0 or (lib.texture_size is not None and min(lib.texture_size) < 8):
        return f"seed {lib.seed}, texture size {lib.texture_size}"
    for p in lib.persons:
        for k, v in p.style.to_dict().items():
            lo, hi = STYLE_BOUNDS.get(k, (-1e3, 1e3))
            if not (math.isfinite(v) and lo <= v <= hi):
                return f"style {k}={v}"
        for k, (lo, hi) in TEXTURE_BOUNDS.items():
            v = p.texture_params.get(k)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                return f"texture {k}={v!r:.30}"
        if not np.all(np.isfinite(p.shape)) or not math.isfinite(p.roundness):
            return "shape"
    return None


def _wav_seed(root: Path) -> bytes:
    from app.io.audio import write_wav

    t = np.arange(int(0.6 * 16000)) / 16000
    x = 0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t))
    x += 0.01 * np.random.default_rng(0).normal(size=t.size)
    p = write_wav(root / "seed.wav", x, 16000)
    return p.read_bytes()


def _read_audio(target):
    from app.io.audio import read_audio

    return read_audio(target)


def _audio_check(audio, target) -> str | None:
    import soundfile as sf

    if not np.all(np.isfinite(audio.samples)):
        return "NaN samples"
    if audio.duration > 60:
        return f"{audio.duration:.0f} s of audio from a 0.6 s file"
    rate = sf.info(str(target)).samplerate
    if rate < 4000:
        return f"header rate {rate} Hz"
    return None
