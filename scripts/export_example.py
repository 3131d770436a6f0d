"""Export a synthetic clip (not speech: smooth mouth motion, app/model/studio/synthetic_clip.py) on the
built-in template to every format, and print the time (wall clock, and CPU time of this
process and its children such as ffmpeg) and size of each export with the machine's load. The README's export figures come from this script.

    python scripts/export_example.py                      # 10 s at 25 fps into out/export_example
    python scripts/export_example.py --targets 46 --signed 16 --only glb baked.glb
    python scripts/export_example.py --validate           # also run the Khronos validator

``--targets N`` pads the clip to N morph targets (mixes of the built-in ones), e.g. 46 for the
16 Viseme Space modes plus 30 emotion shapes, to measure GLB sizes as the animation engine's
clips will have them; ``--signed 16`` makes the first 16 weights signed, as Viseme Space
coordinates are (each such target then gets a mirror target in the GLB). The audio is espeak-ng speech when espeak-ng is installed (else a tone).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.export import export_clip  # noqa: E402
from app.io.audio import write_wav  # noqa: E402
from app.io.template_io import load_builtin_template  # noqa: E402
from app.model.animation.clip import AnimationClip  # noqa: E402
from app.model.studio.synthetic_clip import synthetic_clip  # noqa: E402

OUTPUTS = {"glb": "example.glb", "baked.glb": "example_baked.glb", "mp4": "example.mp4",
           "obj": "example_obj.obj", "ply": "example_ply.ply", "csv": "example.csv",
           "curves.csv": "example.curves.csv"}
SENTENCE = ("Please put the blue book back on the top shelf, and bring me the bright red "
            "pencil from the kitchen table.")


def _audio(folder: Path, seconds: float) -> Path:
    wav = folder / "example_voice.wav"
    if shutil.which("espeak-ng"):
        subprocess.run(["espeak-ng", "-s", "150", "-w", str(wav), SENTENCE], check=True,
                       capture_output=True)
    else:
        t = np.arange(int(seconds * 16000)) / 16000.0
        write_wav(wav, 0.2 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(6 * t)), 16000)
    return wav


def _pad_targets(clip: AnimationClip, n: int, seed: int) -> AnimationClip:
    m = len(clip.target_names)
    if n <= m:
        return clip
    rng = np.random.default_rng(seed)
    mix = rng.normal(size=(n - m, m)) / np.sqrt(m)
    deltas = np.concatenate([clip.target_deltas, np.einsum("km,mnd->knd", mix,
                                                           clip.target_deltas)])
    t = clip.times
    extra = 0.3 * (1 + np.sin(2 * np.pi * rng.uniform(0.2, 1.0, n - m)[None] * t[:, None]
                              + rng.uniform(0, 6, n - m)[None])) / 2
    names = (*clip.target_names, *(f"extra_{k + 1:02d}" for k in range(n - m)))
    return AnimationClip(clip.character, t, clip.fps, names, deltas,
                         np.concatenate([clip.weights, extra], axis=1), clip.jaw_angle,
                         clip.tongue, audio=clip.audio, name=clip.name, meta=clip.meta)


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.iterdir())
    return path.stat().st_size


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument("--targets", type=int, default=0, help="pad to this many morph targets")
    ap.add_argument("--signed", type=int, default=0,
                    help="make the first N weights signed, as Viseme Space coordinates are")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "export_example")
    ap.add_argument("--only", nargs="*", choices=sorted(OUTPUTS), help="formats to export")
    ap.add_argument("--size", type=int, nargs=2, default=(640, 640), help="MP4 width height")
    ap.add_argument("--validate", action="store_true", help="run the Khronos validator")
    args = ap.parse_args(argv)

    args.out.mkdir(parents=True, exist_ok=True)
    template = load_builtin_template()
    clip = synthetic_clip(template, seconds=args.seconds, fps=args.fps, seed=0,
                          audio=_audio(args.out, args.seconds), name="example")
    clip = _pad_targets(clip, args.targets, seed=1)
    if args.signed:
        w = clip.weights.copy()
        k = min(args.signed, w.shape[1])
        w[:, :k] = 2.0 * w[:, :k] - w[:, :k].mean(axis=0)
        clip = AnimationClip(clip.character, clip.times, clip.fps, clip.target_names,
                             clip.target_deltas, w, clip.jaw_angle, clip.tongue,
                             audio=clip.audio, name=clip.name, meta=clip.meta)
    print(f"clip: {clip.n_frames} frames at {clip.fps:g} fps ({clip.duration:.2f} s), "
          f"{len(clip.target_names)} morph targets, {template.n_vertices} skin vertices")
    print(f"load before: {os.getloadavg()[0]:.2f} (1-min average, {os.cpu_count()} cores)")
    print(f"{'format':<12} {'seconds':>8} {'cpu s':>8} {'size':>12}  file")
    for key in args.only or list(OUTPUTS):
        path = args.out / OUTPUTS[key]
        options = {"baked": True} if key == "baked.glb" else {}
        if key == "mp4":
            options["size"] = tuple(args.size)
        t0, c0 = time.perf_counter(), os.times()
        written = export_clip(clip, path, **options)
        dt, c1 = time.perf_counter() - t0, os.times()
        cpu = sum(getattr(c1, k) - getattr(c0, k) for k in ("user", "system", "children_user",
                                                          "children_system"))
        print(f"{key:<12} {dt:8.2f} {cpu:8.2f} {_size(written) / 1e6:10.2f} MB  {written}",
              flush=True)
    print(f"load after: {os.getloadavg()[0]:.2f}")
    if args.validate:
        glbs = [str(args.out / OUTPUTS[k]) for k in ("glb", "baked.glb")
                if (args.out / OUTPUTS[k]).exists()]
        out = subprocess.run(["node", str(ROOT / "scripts" / "gltf_validate.js"), *glbs],
                             capture_output=True, text=True)
        import json

        for rep in json.loads(out.stdout or "[]"):
            i = rep["issues"]
            print(f"validator: {Path(rep['file']).name}: {i['numErrors']} errors, "
                  f"{i['numWarnings']} warnings, {i['numInfos']} infos, {i['numHints']} hints")
    return 0


if __name__ == "__main__":
    sys.exit(main())
