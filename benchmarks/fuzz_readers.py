"""Mutation fuzzing of every reader: hostile input must give one clear error, nothing else.

Seeds are real sample files: the prompt sentences shipped in ``resources/`` written in every
phoneme format, the built-in template, a small reference library, a small saved project, a tiny
recording with ground truth, a scan, a dot layout, a synthesised WAV, and, when present, the
third-party samples in ``../shared/data`` (Montreal Forced Aligner TextGrids, espeak-ng/MBROLA
``.pho`` files, the ICT Face Model). Each input is one seeded mutation of one seed: bit flips,
byte edits, truncation, inserted, repeated or deleted lines, huge / non-finite / negative / long
numbers, very long lines and labels, control characters, deep nesting and wrong types (JSON),
forged or hostile ``.npy`` members (pickled objects, structured dtypes, 0-d arrays, headers
declaring 2^40 elements, NaN and 1e300 values, wrong dtypes), and special files in place of the
file (a FIFO, a symlink to ``/dev/zero``, a folder, an empty file).

Every input runs in a worker process (forked once per reader and re-forked after a crash or a
hang), with an address-space limit so that a runaway allocation shows up as MemoryError. An
outcome is one of

* ``ok``: read, and the result passes the reader's sanity checks;
* ``refused``: a :class:`app.errors.UserError` whose text is one line (the wanted outcome for
  broken input);
* ``unhandled``: any other exception, or a multi-line error message;
* ``hang``: no answer within ``--timeout`` seconds;
* ``crash``: the worker died (a signal, e.g. SIGSEGV or SIGABRT);
* ``nonsense``: read without complaint, but the result breaks the reader's sanity checks
  (times beyond 24 h, NaN weights, a non-rigid rotation ...).

Usage (prints the table; ``--budget`` splits a time budget over the readers)::

    python benchmarks/fuzz_readers.py --budget 600
    python benchmarks/fuzz_readers.py --inputs 2000 --readers lab,tsv --seed 3 --save-dir out/fuzz

Inputs are reproducible: input ``i`` of reader ``r`` with ``--seed s`` is always the same.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import resource
import select
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO, REPO / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from fuzz_mutations import (  # noqa: E402  (the mutations, beside this file)
    mutate_npz,
    mutate_text,
    mutate_wav,
    special_file,
)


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


# The sanity checks are written here, independently of the readers' own limits.
MAX_TIME = 24 * 3600.0
STYLE_BOUNDS = {"amplitude": (0.05, 5.0), "speed": (0.05, 5.0), "asymmetry": (-1.0, 1.0),
                "rounding": (0.0, 1.0), "jaw_bias": (-0.5, 0.5), "token_jitter": (0.0, 1.0),
                "timing_jitter_s": (0.0, 0.2)}
TEXTURE_BOUNDS = {"tone": (0.0, 1.0), "redness": (0.0, 1.0), "blotch": (0.0, 1.0),
                  "freckles": (0.0, 1.0), "moles": (0.0, 100.0), "brow_darkness": (0.0, 1.0),
                  "beard": (0.0, 1.0), "lines": (0.0, 1.0), "seed": (0, 2**31 - 1)}


def _phone_check(track, target) -> str | None:
    from app.model.phonemes import PHONE_SET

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
        from app.model.library import load_prompts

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


def build_readers(root: Path) -> dict[str, Reader]:
    """Every reader of the program with its seeds (made in ``root``)."""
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
    return readers


def _transcription_reader(root: Path, seeds: Seeds) -> Reader:
    from app.io import phoneme_files as pf
    from app.model.transcription import transcribe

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
    from app.io.project import Project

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
    from app.io.scan_io import load_scan, save_scan
    from app.model.scan import CylindricalScan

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
    from app.capture.dots import DotLayout, save_dot_layout

    layout = DotLayout(names=np.array(["lip_0", "lip_1", "cheek_l"]), triangles=np.array([3, 8, 40]),
                       bary=np.array([[0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3], [1.0, 0.0, 0.0]]),
                       groups=np.array(["lips", "lips", "cheek"]),
                       radius_mm=np.array([1.25, 1.25, 1.6]), template_name="generic head")
    p = root / "dots.json"
    save_dot_layout(layout, p)
    return p.read_bytes()


def _read_dots(target):
    from app.capture.dots import load_dot_layout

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


# ------------------------------------------------------------------------------- running
@dataclass
class Tally:
    inputs: int = 0
    harness: int = 0
    ok: int = 0
    refused: int = 0
    unhandled: int = 0
    hangs: int = 0
    crashes: int = 0
    nonsense: int = 0
    seconds: float = 0.0
    examples: dict[str, list] = field(default_factory=dict)

    def note(self, outcome: str, detail: str, index: int) -> None:
        setattr(self, {"hang": "hangs", "crash": "crashes"}.get(outcome, outcome),
                getattr(self, {"hang": "hangs", "crash": "crashes"}.get(outcome, outcome)) + 1)
        if outcome not in ("ok", "refused", "harness"):
            key = f"{outcome}: {detail}"[:200]
            self.examples.setdefault(key, []).append(index)


def _one(reader: Reader, seed: int, reader_id: int, i: int, work: Path) -> tuple[str, str]:
    """Run input ``i``: (outcome, detail)."""
    from app.errors import UserError

    rng = np.random.default_rng([seed, reader_id, i])
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        target = reader.make(rng, work)
    except Exception as err:  # a bug of the harness, not of the reader
        return "harness", f"making the input failed: {type(err).__name__}: {str(err)[:80]}"
    try:
        result = reader.read(target)
    except UserError as err:
        text = str(err)
        if "\n" in text or "\r" in text:
            return "unhandled", "multi-line error message"
        if len(text) > 1000 + len(str(work)):
            return "unhandled", f"overlong error message ({len(text)} characters)"
        return "refused", ""
    except RecursionError:
        return "unhandled", "RecursionError"
    except Exception as err:
        tb = traceback.extract_tb(err.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)
                      if "/app/" in f.filename), "?")
        return "unhandled", f"{type(err).__name__} at {where}: {str(err)[:80]}"
    try:
        problem = reader.check(result, target)
    except Exception as err:  # the result is so broken that the sanity check itself fails
        problem = f"check failed: {type(err).__name__}: {str(err)[:80]}"
    return ("nonsense", problem) if problem else ("ok", "")


def _worker(reader: Reader, seed: int, reader_id: int, start: int, stop: int, work: Path,
            wfd: int, mem_limit: int) -> None:
    """Child process: run inputs start..stop-1, one line per input on ``wfd``."""
    if mem_limit:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_AS, (mem_limit, mem_limit))
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # what libraries print (praatio, libpng) is not the harness's output
    os.dup2(devnull, 2)
    out = os.fdopen(wfd, "w", buffering=1)
    for i in range(start, stop):
        out.write(f"start {i}\n")
        outcome, detail = _one(reader, seed, reader_id, i, work)
        out.write(json.dumps([i, outcome, detail]) + "\n")
    out.close()
    os._exit(0)


def run_reader(reader: Reader, reader_id: int, *, seed: int, n: int | None, budget: float | None,
               timeout: float, work: Path, mem_limit: int = 6 << 30, save_dir: Path | None = None,
               log: Callable[[str], None] | None = None) -> Tally:
    """Feed ``n`` inputs (or as many as ``budget`` seconds allow) to one reader."""
    tally = Tally()
    t0 = time.monotonic()
    i = 0
    limit = n if n is not None else 10 ** 12
    while i < limit and (budget is None or time.monotonic() - t0 < budget):
        stop = min(limit, i + 100_000)
        rfd, wfd = os.pipe()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child
            os.close(rfd)
            try:
                _worker(reader, seed, reader_id, i, stop, work, wfd, mem_limit)
            finally:
                os._exit(3)
        os.close(wfd)
        buf, current, last_start = b"", None, time.monotonic()
        dead = False
        with os.fdopen(rfd, "rb", buffering=0) as r:
            while True:
                if budget is not None and time.monotonic() - t0 >= budget and current is None:
                    os.kill(pid, signal.SIGKILL)
                    os.waitpid(pid, 0)
                    dead = True
                    break
                ready, _, _ = select.select([r], [], [], 0.2)
                if not ready:
                    if current is not None and time.monotonic() - last_start > timeout:
                        os.kill(pid, signal.SIGKILL)
                        os.waitpid(pid, 0)
                        tally.inputs += 1
                        tally.note("hang", reader.name, current)
                        _save(save_dir, reader, reader_id, seed, current, work, "hang")
                        i = current + 1
                        dead = True
                        break
                    continue
                chunk = r.read(65536)
                if not chunk:
                    break
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    text = line.decode()
                    if text.startswith("start "):
                        current = int(text[6:])
                        last_start = time.monotonic()
                        continue
                    idx, outcome, detail = json.loads(text)
                    current = None
                    tally.inputs += 1
                    tally.note(outcome, detail, idx)
                    if outcome not in ("ok", "refused", "harness"):
                        _save(save_dir, reader, reader_id, seed, idx, work, outcome)
                    i = idx + 1
        if not dead:
            _, status = os.waitpid(pid, 0)
            if current is not None:  # died inside an input: a crash
                tally.inputs += 1
                sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
                tally.note("crash", f"signal {sig}" if sig else f"exit {status}", current)
                i = current + 1
        if log:
            log(f"  {reader.name}: {tally.inputs} inputs, {time.monotonic() - t0:.0f} s")
    tally.seconds = time.monotonic() - t0
    return tally


def _save(save_dir: Path | None, reader: Reader, reader_id: int, seed: int, i: int, work: Path,
          outcome: str) -> None:
    """Keep a reproducer of a bad outcome (regenerated from its seed)."""
    if save_dir is None:
        return
    dest = save_dir / f"{reader.name.replace(' ', '_').replace('/', '_')}-{i}-{outcome}"
    if dest.exists():
        return
    tmp = work.parent / f"save-{i}"
    with contextlib.suppress(Exception):
        rng = np.random.default_rng([seed, reader_id, i])
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        reader.make(rng, tmp)
        save_dir.mkdir(parents=True, exist_ok=True)
        for p in tmp.iterdir():  # never copy special files (a FIFO would block)
            if p.is_file() and not p.is_symlink():
                dest.mkdir(exist_ok=True)
                shutil.copy2(p, dest / p.name)
    shutil.rmtree(tmp, ignore_errors=True)


def run(readers: list[str] | None = None, *, seed: int = 0, n: int | dict[str, int] | None = None,
        budget: float | None = None, timeout: float = 20.0, save_dir: Path | None = None,
        log: Callable[[str], None] | None = None) -> dict[str, Tally]:
    """Fuzz the chosen readers (all by default): ``n`` inputs each (or ``n[name]``), or as many
    as ``budget`` seconds allow, split by the readers' costs."""
    with tempfile.TemporaryDirectory(prefix="viseme-fuzz-") as tmp:
        root = Path(tmp)
        with _quiet():
            table = build_readers(root / "seeds")
        names = [r for r in (readers or list(table)) if r in table]
        unknown = set(readers or []) - set(table)
        if unknown:
            raise SystemExit(f"unknown readers {sorted(unknown)}; choose from {sorted(table)}")
        total_cost = sum(table[r].cost for r in names)
        out = {}
        for name in names:
            k = list(table).index(name)  # stable ids: input i of a reader is the same in any run
            share = None if budget is None else budget * table[name].cost / total_cost
            count = n.get(name, 0) if isinstance(n, dict) else n
            out[name] = run_reader(table[name], k + 1, seed=seed, n=count, budget=share,
                                   timeout=timeout, work=root / "work" / name,
                                   save_dir=save_dir, log=log)
        return out


@contextlib.contextmanager
def _quiet():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def table_markdown(results: dict[str, Tally], readers: dict[str, str] | None = None) -> str:
    rows = ["| reader | inputs | refused | read fine | unhandled exceptions | hangs | crashes | "
            "nonsense accepted |", "|---|---|---|---|---|---|---|---|"]
    for name, t in results.items():
        rows.append(f"| {name} | {t.inputs} | {t.refused} | {t.ok} | {t.unhandled} | {t.hangs} | "
                    f"{t.crashes} | {t.nonsense} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readers", help="comma-separated readers (default: all)")
    ap.add_argument("--inputs", type=int, help="inputs per reader")
    ap.add_argument("--budget", type=float, help="total time budget in seconds (split by cost)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=20.0,
                    help="seconds an input may take before it counts as a hang (default 20)")
    ap.add_argument("--save-dir", type=Path, help="keep reproducers of bad outcomes here")
    args = ap.parse_args(argv)
    if args.inputs is None and args.budget is None:
        args.inputs = 200
    t0 = time.time()
    results = run(args.readers.split(",") if args.readers else None, seed=args.seed,
                  n=args.inputs, budget=args.budget, timeout=args.timeout,
                  save_dir=args.save_dir, log=lambda m: print(m, file=sys.stderr, flush=True))
    print(table_markdown(results))
    load = os.getloadavg()[0]
    print(f"\n{sum(t.inputs for t in results.values())} inputs in {time.time() - t0:.0f} s "
          f"(seed {args.seed}, load average {load:.1f})")
    bad = {n: t for n, t in results.items() if t.unhandled or t.hangs or t.crashes or t.nonsense}
    for name, t in bad.items():
        print(f"\n{name}:")
        for key, idx in sorted(t.examples.items(), key=lambda kv: -len(kv[1]))[:12]:
            print(f"  {len(idx):6d} x {key}  (e.g. input {idx[0]})")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
