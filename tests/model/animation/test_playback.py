"""The playback model: one time path, a wall clock that never drifts, loops and frame steps."""

from __future__ import annotations

import pytest

from app.model.animation.playback import Playback


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_set_time_is_published_and_clamped():
    pb = Playback(0.0, 2.0, 25.0)
    seen = []
    pb.subscribe(lambda t, f: seen.append((round(t, 6), f)))
    pb.set_time(0.5)
    pb.set_time(-3)
    pb.set_time(99)
    assert seen[0] == (0.5, 12) and seen[1] == (0.0, 0)
    assert pb.n_frames == 51 and seen[2][1] == 50
    pb.set_time(0.0)
    pb.step(3)
    assert pb.frame == 3 and abs(pb.time - 0.12) < 1e-9
    pb.step(-10)
    assert pb.frame == 0


def test_wall_clock_drops_late_frames_instead_of_drifting():
    clock = FakeClock()
    pb = Playback(0.0, 2.0, 25.0, clock=clock)
    frames = []
    pb.subscribe(lambda t, f: frames.append(f))
    pb.play()
    clock.now += 0.041
    assert pb.tick() and pb.frame == 1
    clock.now += 0.5                          # a long stall: jump to the right frame
    pb.tick()
    assert pb.frame == int((0.541) * 25)
    clock.now += 0.001
    assert not pb.tick()                      # same frame: nobody is told
    clock.now += 5.0
    pb.tick()
    assert not pb.playing and pb.frame == pb.n_frames - 1


def test_loop_wraps_and_set_time_while_playing_reanchors():
    clock = FakeClock()
    pb = Playback(0.0, 2.0, 25.0, clock=clock)
    pb.set_loop(0.4, 0.8)
    pb.play()
    assert abs(pb.time - 0.4) < 1e-9          # playing starts inside the loop
    clock.now += 0.5                          # 0.9 -> wraps to 0.5
    pb.tick()
    assert pb.playing and abs(pb.time - 0.5) < 1e-6
    pb.set_time(0.6)
    clock.now += 0.04
    pb.tick()
    assert abs(pb.time - 0.64) < 1e-6
    with pytest.raises(ValueError):
        pb.set_loop(0.5, 0.51)
    states = []
    pb.subscribe(on_state=states.append)
    pb.toggle()
    assert states == [False] and not pb.playing
