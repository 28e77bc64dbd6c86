"""AutopilotClock: follows the autopilot's time_boot_ms, extrapolates, never runs backwards."""
from __future__ import annotations

import pytest

from sim_sitl.autopilot_clock import AutopilotClock


class Fake:
    def __init__(self) -> None:
        self.wall = 100.0
        self.ap: float | None = None

    def step(self, wall_dt: float, speedup: float) -> None:
        self.wall += wall_dt
        if self.ap is not None:
            self.ap += wall_dt * speedup


def test_wall_time_before_the_first_message_then_the_autopilots():
    f = Fake()
    clock = AutopilotClock(lambda: f.ap, wall=lambda: f.wall)
    f.step(0.5, 1.0)
    assert clock.now() == pytest.approx(0.5)
    f.ap = 40.0
    assert clock.now() == pytest.approx(40.0)


def test_measures_the_speedup_and_extrapolates_between_messages():
    f = Fake()
    f.ap = 10.0
    clock = AutopilotClock(lambda: f.ap, wall=lambda: f.wall)
    for _ in range(100):  # messages every 0.05 s wall at speedup 5
        f.step(0.05, 5.0)
        clock.now()
    assert clock.rate == pytest.approx(5.0, rel=0.05)
    t = clock.now()
    f.wall += 0.02  # no new message yet: extrapolated at the measured rate
    assert clock.now() == pytest.approx(t + 0.1, rel=0.05)


def test_keeps_running_when_the_autopilot_goes_silent_and_never_runs_backwards():
    f = Fake()
    f.ap = 0.0
    clock = AutopilotClock(lambda: f.ap, wall=lambda: f.wall)
    for _ in range(40):
        f.step(0.05, 2.0)
        clock.now()
    t_silent = clock.now()
    f.wall += 3.0  # silence: a watchdog on this clock must still see time pass
    t_late = clock.now()
    assert t_late - t_silent == pytest.approx(6.0, rel=0.1)
    f.ap += 0.1  # the autopilot speaks again, behind the extrapolation: hold, never back
    assert clock.now() == t_late


def test_an_autopilot_reboot_continues_the_clock():
    f = Fake()
    f.ap = 300.0
    clock = AutopilotClock(lambda: f.ap, wall=lambda: f.wall)
    clock.now()
    f.step(0.1, 1.0)
    before = clock.now()
    f.ap = 0.5  # rebooted
    after = clock.now()
    assert after >= before
    f.step(1.0, 1.0)
    assert clock.now() == pytest.approx(after + 1.0, rel=0.05)


def test_sim_says_an_external_run_is_on_the_autopilots_clock_not_lockstep():
    import argparse

    from neo_flight.app.commands.sim import _clock_words

    assert _clock_words(argparse.Namespace(vehicle="external", realtime=False)) == "on the autopilot's clock"
    assert _clock_words(argparse.Namespace(vehicle="builtin", realtime=False)) == "lockstep"
    assert _clock_words(argparse.Namespace(vehicle="builtin", realtime=True)) == "real time"
