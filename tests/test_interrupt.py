"""The Ctrl-C rule (neo_flight/interrupt.py), one for `sim` and `fly`:

- first interrupt: the mission's own landing; second: LAND at once, "landing now", a bounded wait for telemetry;
- an airborne exit sends LAND, except under a pilot override; never RTL; the CLI prints the vehicle's state.

The external test runs the simulated autopilot as its own process (it outlives `neo-flight sim`), interrupts the
CLI twice with real SIGINTs and then asks the vehicle, as a ground station would, what mode it is in.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from neo_flight.app import FollowMission
from neo_flight.config import FlightConfig
from neo_flight.interrupt import LAND_NOW_CUE, describe_vehicle, land_before_exit
from neo_flight.types import MonotonicClock, Telemetry
from sim_sitl.runner import RunOptions, SimRunner

ARDUCOPTER_LAND = 9  # ArduCopter custom_mode LAND (ArduCopter mode numbers: STABILIZE 0, GUIDED 4, RTL 6, LAND 9)


class _Interrupter:
    """A progress callback that presses Ctrl-C (raises KeyboardInterrupt in the loop) at given follow frames."""

    def __init__(self, after_follow: tuple[int, ...]) -> None:
        self.after, self.follow_ticks, self.pressed = list(after_follow), 0, 0

    def __call__(self, p) -> None:
        if p.state in ("follow", "land"):
            self.follow_ticks += 1
        if self.after and self.follow_ticks >= self.after[0]:
            self.after.pop(0)
            self.pressed += 1
            raise KeyboardInterrupt


def _runner(tmp_path, presses):
    bar = _Interrupter(presses)
    r = SimRunner(RunOptions(scenario="default", duration=20.0, out_dir=tmp_path / "run", plots=False, progress=bar))
    return r, bar


def test_second_ctrl_c_lands_now_in_lockstep(tmp_path):
    """Two presses about 0.3 s apart while following: LAND is the vehicle's mode at once, no RTL, 'landing now'."""
    r, bar = _runner(tmp_path, (8, 10))
    with pytest.raises(KeyboardInterrupt):
        r.run()
    assert bar.pressed == 2 and r.mission.interrupts == 2
    rep = r.mission.exit_report
    assert rep.land_sent and rep.confirmed, rep
    assert r.vehicle.mode == "LAND"
    assert "LAND sent (second Ctrl-C" in rep.describe()
    speed = (r.vehicle.model.state.velocity[0] ** 2 + r.vehicle.model.state.velocity[1] ** 2) ** 0.5
    assert speed < 0.5, speed  # ArduCopter LAND holds position: it was stopping, not going anywhere


def test_first_ctrl_c_lands_the_way_the_mission_lands(tmp_path):
    r, bar = _runner(tmp_path, (8,))
    metrics = r.run()
    assert bar.pressed == 1 and r.mission.interrupts == 1
    assert metrics["failsafe"]["outcome"].startswith("landed")
    reasons = [t.reason for t in r.mission.supervisor.transitions]
    assert any(x.startswith("operator_stop") for x in reasons), reasons
    assert not r.mission.exit_report.land_sent and "on the ground" in r.mission.exit_report.describe()


class _Link:
    """A link double for the exit path: records what is sent, reports telemetry we set."""

    def __init__(self, tel: Telemetry) -> None:
        self.tel, self.sent = tel, []

    def telemetry(self) -> Telemetry:
        return self.tel

    def send_velocity(self, cmd) -> None:
        self.sent.append(("velocity", cmd.vx, cmd.vy, cmd.vz))

    def land(self) -> None:
        self.sent.append(("land",))
        self.tel = Telemetry(**{**self.tel.__dict__, "mode": "LAND"})

    def rtl(self) -> None:  # pragma: no cover - must never be called
        self.sent.append(("rtl",))


def _tel(**kw) -> Telemetry:
    base = dict(t=0.0, armed=True, mode="GUIDED", position=(0.0, 0.0, -1.5), altitude=1.5, velocity=(1.0, 0.0, 0.0),
                attitude=(0.0, 0.0, 0.0), battery=80.0, heartbeat_age=0.1, link_ok=True)
    return Telemetry(**{**base, **kw})


def _mission(link) -> FollowMission:
    cues: list = []
    m = FollowMission(FlightConfig(), perception=None, link=link, clock=MonotonicClock(), cue_sinks=[cues.append])
    m.cues = cues  # type: ignore[attr-defined]
    return m


def test_exit_sends_zero_velocity_then_land_and_cues_landing_now():
    link = _Link(_tel())
    m = _mission(link)
    rep = m.land_before_exit("loop failure: boom")
    assert link.sent == [("velocity", 0.0, 0.0, 0.0), ("land",)]
    assert [c.text for c in m.cues] == [LAND_NOW_CUE]
    assert rep.confirmed and "still airborne at 1.5 m in LAND" in rep.describe()


def test_pilot_override_sends_nothing_and_says_so():
    link = _Link(_tel(pilot_override=True, mode="LOITER"))
    rep = _mission(link).land_before_exit("second Ctrl-C")
    assert link.sent == [] and not rep.land_sent
    assert "pilot override in force (mode LOITER)" in rep.describe() and "sent nothing" in rep.describe()


def test_unconfirmed_land_is_reported_as_such():
    class Deaf(_Link):
        def land(self) -> None:
            self.sent.append(("land",))  # the autopilot never shows LAND

    link = Deaf(_tel())
    t0 = time.monotonic()
    rep = land_before_exit(_mission(link), "test", wait_s=0.3)
    assert 0.25 < time.monotonic() - t0 < 2.0  # bounded
    assert rep.land_sent and not rep.confirmed
    assert "no LAND mode seen within" in rep.describe() and "still airborne at 1.5 m in GUIDED" in rep.describe()


def test_describe_vehicle_on_ground_and_unknown():
    assert describe_vehicle(_tel(armed=False)) == "on the ground, disarmed"
    assert describe_vehicle(None) == "state unknown (no telemetry)"


# ---------------------------------------------------------------------- an external vehicle that outlives us

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def external_vehicle():
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "neo_flight.cli", "sitl", "mavlink", "--no-gcs-failsafe",
                             "--mavlink", f"tcpin:127.0.0.1:{port}", "--time-to-ready", "0.5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        yield port
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)


def _ask_vehicle(port: int, seconds: float = 4.0) -> dict:
    """What a ground station sees: mode, armed, height, horizontal speed (last of each in `seconds`)."""
    gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250)
    seen: dict = {}
    try:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            msg = gcs.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
                seen["custom_mode"] = msg.custom_mode
                seen["armed"] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            else:
                seen["alt_m"] = msg.relative_alt / 1000.0
                seen["speed_mps"] = (msg.vx ** 2 + msg.vy ** 2) ** 0.5 / 100.0
    finally:
        gcs.close()
    return seen


@pytest.mark.long
def test_two_sigints_land_an_external_vehicle(tmp_path, external_vehicle):
    port = external_vehicle
    out = tmp_path / "run"
    sim = subprocess.Popen([sys.executable, "-m", "neo_flight.cli", "sim", "--vehicle", "external", "--link",
                            f"tcp:127.0.0.1:{port}", "--out", str(out), "--no-plots", "--duration", "60"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        log = out / "flight.jsonl"
        while time.monotonic() < deadline and sim.poll() is None:
            if log.exists() and '"state":"follow"' in log.read_text(encoding="utf-8", errors="replace"):
                break
            time.sleep(0.3)
        else:
            sim.kill()
            so, se = sim.communicate(timeout=10)
            pytest.fail(f"the sim never started following:\n{so[-1500:]}\n{se[-1500:]}")
        time.sleep(1.0)
        sim.send_signal(signal.SIGINT)
        time.sleep(0.5)  # inside the first landing's cue lead: the mission's own landing has not sent LAND yet
        sim.send_signal(signal.SIGINT)
        stdout, stderr = sim.communicate(timeout=30)
    finally:
        if sim.poll() is None:
            sim.kill()
    assert sim.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr
    assert f"cue [warning] {LAND_NOW_CUE}" in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("interrupted: LAND sent (second Ctrl-C"), last
    assert "telemetry shows it landing" in last and "when we exited" in last
    seen = _ask_vehicle(port)  # the vehicle outlived the CLI: ask it what it is doing
    assert seen.get("custom_mode") == ARDUCOPTER_LAND or seen.get("armed") is False, seen
    assert seen["custom_mode"] != 6  # never RTL
    assert seen["speed_mps"] < 0.5, seen


class _Presses:
    """Frames for FollowMission.run (the `fly` loop) that press Ctrl-C on the given reads."""

    def __init__(self, on: set[int]) -> None:
        self.on, self.n = on, 0

    def __iter__(self):
        return self

    def __next__(self):
        self.n += 1
        if self.n in self.on:
            raise KeyboardInterrupt
        return None


def test_fly_loop_second_ctrl_c_lands_now():
    link = _Link(_tel())
    m = _mission(link)
    with pytest.raises(KeyboardInterrupt):
        m.run(_Presses({1, 2}))
    assert m.interrupts == 2 and ("land",) in link.sent and ("rtl",) not in link.sent
    assert m.exit_report.reason.startswith("second Ctrl-C") and m.exit_report.confirmed


def test_fly_loop_error_lands_before_it_propagates():
    link = _Link(_tel())
    m = _mission(link)

    def broken(frame, errs):
        raise MemoryError("out of memory")  # escapes step(): the loop's own failure path

    m._perceive = broken  # type: ignore[method-assign]
    with pytest.raises(MemoryError):
        m.run(iter([None] * 5))
    assert ("land",) in link.sent and m.exit_report.reason.startswith("loop failure")
