"""Sound in the window (issue 25, item 18), against a real audio server: the test starts a
private PulseAudio with a null sink, plays a performance whose sound is a tone, and records the
sink's monitor: the tone is heard while playing, silence after pause; scrubbing plays snippets.
Without a device the playhead runs on the clock as before, and the tab says so."""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import numpy as np
import pytest

TSV = ("start\tend\tphone\n0.0\t0.2\tSIL\n0.2\t0.3\tM\n0.3\t0.5\tAA\n0.5\t0.6\tP\n"
       "0.6\t0.8\tIY\n0.8\t4.0\tSIL\n")
RATE = 16000


@pytest.fixture
def pulse(tmp_path, monkeypatch):
    """A PulseAudio server of the test's own (a null sink, a socket in tmp_path)."""
    if shutil.which("pulseaudio") is None or shutil.which("parec") is None:
        pytest.skip("PulseAudio is not installed (scripts/setup.sh installs it)")
    run = tmp_path / "pulse"
    run.mkdir()
    for k in ("PULSE_RUNTIME_PATH", "XDG_RUNTIME_DIR", "HOME"):
        monkeypatch.setenv(k, str(run))
    monkeypatch.setenv("PULSE_SERVER", f"unix:{run}/native")
    monkeypatch.delenv("VISEME_STUDIO_NO_SOUND", raising=False)
    server = subprocess.Popen(
        ["pulseaudio", "-n", "--daemonize=no", "--exit-idle-time=-1", "--use-pid-file=no",
         "-F", "/dev/null", "--load=module-null-sink sink_name=vs_null",
         f"--load=module-native-protocol-unix socket={run}/native auth-anonymous=1",
        ],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        if subprocess.run(["pactl", "info"], capture_output=True).returncode == 0:
            break
        time.sleep(0.05)
    else:
        server.kill()
        pytest.fail("the test's PulseAudio server did not start")
    subprocess.run(["pactl", "set-default-sink", "vs_null"], check=True, capture_output=True)
    yield run
    server.terminate()
    server.wait(timeout=10)


class Recorder:
    """parec on the null sink's monitor: what the window played."""

    def __init__(self, path):
        self.path = path
        self.proc = subprocess.Popen(
            ["parec", "-d", "vs_null.monitor", "--format=s16le", f"--rate={RATE}",
             "--channels=1", "--latency-msec=20"], stdout=open(path, "wb"),
            stderr=subprocess.DEVNULL)

    def samples(self) -> np.ndarray:
        return np.fromfile(self.path, dtype="<i2").astype(np.float64) / 32768.0

    def stop(self) -> np.ndarray:
        self.proc.terminate()
        self.proc.wait(timeout=5)
        return self.samples()


def _rms(x):
    return float(np.sqrt(np.mean(x ** 2))) if len(x) else 0.0


def _performance_with_tone(qtbot, win, tmp_path):
    from app.io.audio import write_wav

    tab = win.tab_pages["Animate"]
    win.tabs.setCurrentWidget(tab)
    tsv = tmp_path / "ma.tsv"
    tsv.write_text(TSV)
    t = np.arange(int(4.0 * RATE)) / RATE
    wav = tmp_path / "tone.wav"
    write_wav(wav, (0.5 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), RATE)
    job = tab.generate(phonemes=str(tsv), show_dialog=False)
    qtbot.waitUntil(lambda: not job.running and tab.doc is not None, timeout=30_000)
    assert tab.use_audio(str(wav))
    return tab


def test_play_and_scrub_with_sound(pulse, make_window, qtbot, tmp_path, monkeypatch,
                                   synthetic_model):
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    win = make_window(size=(1280, 800))
    tab = _performance_with_tone(qtbot, win, tmp_path)
    rec = Recorder(tmp_path / "rec.raw")
    qtbot.wait(300)
    before = len(rec.samples())
    assert _rms(rec.samples()) < 0.01                         # nothing before Play
    tab.playback.set_time(0.0)
    tab.play_button.click()
    assert tab.playback.playing
    qtbot.wait(300)
    assert tab.sound is not None and tab.sound.available, tab.sound and tab.sound.reason
    # a busy machine may hold the device back for a while at first: wait for the sound
    qtbot.waitUntil(lambda: tab.sound.frames_written > 0.5 * RATE, timeout=3000)
    qtbot.wait(100)
    tab.playback.tick()
    # the sound is where the playhead is (a late device start is skipped, not lagged behind)
    # (the next sample given is up to the device's latency ahead of the playhead)
    lead = tab.sound.position - tab.playback.time
    assert -0.1 < lead < 0.35, (tab.sound.position, tab.playback.time)
    assert tab.sound.frames_written > 0.2 * RATE
    tab.play_button.click()                                   # pause
    assert not tab.playback.playing and not tab.sound.playing
    qtbot.wait(400)
    heard = rec.samples()
    played = heard[before:]
    # the tone was heard: loud, and at 440 Hz
    loud = played[np.abs(played) > 0.05]
    # (on a busy machine the recorder itself drops much of what it gets, and what it keeps is
    # partly silence: a few hundredths of a second of the tone, at its pitch, are proof that the
    # window's sound reached the server; the silence before play and after pause is checked)
    assert len(loud) > 0.03 * RATE and _rms(played) > 0.03, (
        f"{len(loud)} loud samples of {len(played)}", _rms(played))
    spec = np.abs(np.fft.rfft(played * np.hanning(len(played))))
    peak = np.argmax(spec[1:]) + 1
    assert abs(peak * RATE / len(played) - 440) < 15, peak * RATE / len(played)
    # after the pause: silence
    qtbot.wait(300)
    after = rec.stop()[len(heard):]
    assert _rms(after) < 0.01, _rms(after)

    # scrubbing on the ruler plays short snippets under the playhead
    tl = tab.timeline
    from PySide6.QtCore import QPoint, Qt

    n0 = tab.sound.frames_written
    y = 8
    qtbot.mousePress(tl, Qt.LeftButton, pos=QPoint(int(tl.x_of(0.3)), y))
    for x in (0.4, 0.5, 0.6):
        qtbot.mouseMove(tl, QPoint(int(tl.x_of(x)), y))
        qtbot.wait(40)
    qtbot.mouseRelease(tl, Qt.LeftButton, pos=QPoint(int(tl.x_of(0.6)), y))
    qtbot.wait(150)
    assert tab.sound.frames_written > n0


def test_without_a_device_the_clock_plays_alone(make_window, qtbot, tmp_path, monkeypatch,
                                               synthetic_model):
    monkeypatch.setenv("VISEME_STUDIO_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("VISEME_STUDIO_NO_SOUND", "1")
    win = make_window(size=(1280, 800))
    tab = _performance_with_tone(qtbot, win, tmp_path)
    tab.playback.set_time(0.0)
    t0 = time.perf_counter()
    tab.play_button.click()
    qtbot.wait(600)
    tab.playback.tick()
    elapsed = time.perf_counter() - t0
    assert abs(tab.playback.time - elapsed) < 0.15                 # on the wall clock
    assert not tab.sound.available and "Playing without sound" in tab.status.text()
    tab.play_button.click()
    assert os.environ["VISEME_STUDIO_NO_SOUND"] == "1"
