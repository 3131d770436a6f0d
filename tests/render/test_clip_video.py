"""Off-screen clip rendering and the MP4 export (ffmpeg from imageio-ffmpeg, audio muxed in)."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from app.errors import Cancelled
from app.export import ExportError, export_clip
from app.export.video import video_frame_map
from app.io.audio import write_wav
from app.model.animation.clip import AnimationClip
from app.model.studio.synthetic_clip import synthetic_clip
from app.render.clip_video import ClipRenderer


def _mouth_clip(template, n=6):
    """Jaw closed on even frames, open on odd ones."""
    c = synthetic_clip(template, seconds=n / 25, fps=25, seed=1)
    w = np.zeros_like(c.weights)
    w[1::2, 0] = 1.0
    return AnimationClip(template, c.times, c.fps, c.target_names, c.target_deltas, w,
                         0.25 * w[:, 0], np.zeros((n, 2)), meta=c.meta)


def _probe(path):
    import imageio_ffmpeg

    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                         capture_output=True, text=True)
    return out.stderr


def test_renderer_shows_the_mouth_move(template):
    clip = _mouth_clip(template)
    with ClipRenderer(clip, size=(160, 192), captions=False) as r:
        closed, opened = r.render(0), r.render(1)
        again = r.render(2)
    assert closed.shape == (192, 160, 3) and closed.dtype == np.uint8
    assert np.array_equal(closed, again)                   # same pose, same picture
    diff = np.abs(closed.astype(int) - opened.astype(int)).sum(axis=2)
    rows = np.flatnonzero(diff.max(axis=1) > 40)
    assert rows.size > 3                                   # the jaw moved visibly ...
    assert rows.min() > 192 * 0.4                          # ... in the lower face only


def test_frame_map_covers_the_audio():
    class C:
        times = np.arange(5) / 10.0 + 0.2
        fps = 10.0
        n_frames = 5

    m = video_frame_map(C, audio_seconds=1.0)
    assert m.tolist() == [0, 0, 0, 1, 2, 3, 4, 4, 4, 4]     # held before and after


def test_mp4_with_audio(template, tmp_path):
    wav = write_wav(tmp_path / "voice.wav", 0.2 * np.sin(np.arange(8000) / 3.0), 16000)  # .5 s
    clip = _mouth_clip(template)
    clip.audio = wav
    calls = []
    path = export_clip(clip, tmp_path / "out" / "take.mp4", size=(160, 160),
                       progress=lambda f, m="": calls.append(f))
    assert path.stat().st_size > 1000 and calls[-1] == 1.0
    info = _probe(path)
    assert "Video: h264" in info and "160x160" in info and "Audio: aac" in info
    dur = re.search(r"Duration: (\d+):(\d+):([\d.]+)", info)
    seconds = int(dur.group(2)) * 60 + float(dur.group(3))
    assert seconds == pytest.approx(0.5, abs=0.08)         # as long as the sound
    import imageio_ffmpeg

    frames = list(imageio_ffmpeg.read_frames(str(path)))[1:]
    assert len(frames) == 13                               # 0.5 s at 25 fps, last pose held
    a, b = (np.frombuffer(f, np.uint8).reshape(160, 160, 3).astype(int) for f in frames[:2])
    assert np.abs(a - b).max() > 40                        # the mouth opens in the video
    assert [p.name for p in path.parent.iterdir()] == ["take.mp4"]


def test_mp4_bad_input_and_cancel(template, tmp_path):
    clip = _mouth_clip(template, n=4)
    clip.audio = tmp_path / "missing.wav"
    with pytest.raises(ExportError, match="audio file not found"):
        export_clip(clip, tmp_path / "a.mp4", size=(96, 96))
    clip.audio = None
    with pytest.raises(ExportError, match="unknown view 'above'"):
        export_clip(clip, tmp_path / "a.mp4", view="above")
    with pytest.raises(ExportError, match="out of range"):
        export_clip(clip, tmp_path / "a.mp4", size=(4, 4))
    with pytest.raises(ExportError, match="crf"):
        export_clip(clip, tmp_path / "a.mp4", crf=80)
    target = tmp_path / "b.mp4"
    target.write_bytes(b"previous")

    def cancel(fraction, message=""):
        if fraction > 0.3:
            raise Cancelled()

    with pytest.raises(Cancelled):
        export_clip(clip, target, size=(96, 96), progress=cancel)
    assert target.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.mp4"]


def test_vtk_gltf_reader_plays_the_glb(template, tmp_path):
    """A third consumer of the GLB: VTK's glTF reader applies the weight and jaw animation
    and gets the clip's skin and tongue at the frame times."""
    import pyvista as pv
    from vtkmodules.vtkIOGeometry import vtkGLTFReader

    clip = synthetic_clip(template, seconds=0.4, fps=25, seed=2)
    path = export_clip(clip, tmp_path / "p.glb")
    reader = vtkGLTFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    assert reader.GetNumberOfAnimations() == 1
    assert reader.GetAnimationDuration(0) == pytest.approx(clip.times[-1], abs=1e-5)
    reader.EnableAnimation(0)
    reader.SetFrameRate(int(clip.fps))
    reader.UpdateInformation()
    n_tongue = len(template.parts["tongue"].vertices)
    for i in (0, 4, clip.n_frames - 1):
        reader.UpdateTimeStep(float(clip.times[i]))
        meshes = [b for b in pv.wrap(reader.GetOutput()).recursive_iterator() if b is not None]
        skin = next(m for m in meshes if m.n_points == template.n_vertices)
        tongue = next(m for m in meshes if m.n_points == n_tongue)
        assert np.abs(np.asarray(skin.points) * 1000 - clip.skin(i)).max() < 1e-3
        assert np.abs(np.asarray(tongue.points) * 1000 - clip.frame(i)["tongue"]).max() < 1e-3
