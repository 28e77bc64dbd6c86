"""MavlinkLink against the real PX4 v1.16 firmware (SITL with SIH, ../shared/sitl; skipped where absent).

PX4 SITL runs at speedup 1 (real time). One instance serves the module; instance 5 is system 6, so the
link must bind the id it is given, not the first talker. Full-length flights are marked long.
"""
from __future__ import annotations

import math
import time

import pytest

from drivers.mavlink import MavlinkLink
from drivers.mavlink_params import PX4_MIN_HOLD_S
from neo_flight.types import VelocityCommand
from sitl_rig import Px4Sitl, need_px4, wait as _wait


def wait(pred, timeout: float) -> bool:
    return _wait(pred, timeout, period=0.05)


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    need_px4()
    sitl = Px4Sitl(tmp_path_factory.mktemp("px4"))
    link = None
    try:
        sitl.start()
        link = MavlinkLink(sitl.url, target_system=sitl.system_id)
        link.connect(timeout=30.0)
        yield sitl, link
    finally:
        if link is not None:
            link.close()
        sitl.stop()


def _modes_seen(link: MavlinkLink, seconds: float, cmd: VelocityCommand | None = None) -> set[str]:
    seen = set()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if cmd is not None:
            link.send_velocity(cmd)
        seen.add(link.telemetry().mode)
        time.sleep(0.05)
    return seen


def test_px4_binds_its_system_id_and_learns_px4(px4):
    sitl, link = px4
    assert link.autopilot == "px4" and link.target_system == sitl.system_id == 6
    assert link.telemetry().link_ok and not link.telemetry().armed
    assert link._keeper.peer is not None  # udpin: replies go to PX4's address only
    # The link set PX4's offboard-loss timeout (drivers/mavlink_params.py: at least 0.5 s on PX4, whose
    # expiry is a failsafe) and PX4 confirmed it; the stopping envelope counts that value.
    assert wait(lambda: link.setpoint_hold_s is not None, 10.0), link._hold_state
    assert link.setpoint_hold_s == pytest.approx(PX4_MIN_HOLD_S, abs=1e-3)
    assert link.read_param("COM_OF_LOSS_T") == pytest.approx(PX4_MIN_HOLD_S, abs=1e-3)


@pytest.mark.long
def test_px4_takeoff_offboard_velocity_and_hold_never_lapses(px4):
    sitl, link = px4
    link.arm(timeout=60.0)  # the setpoint stream starts first: PX4 refuses OFFBOARD arming without it
    assert link.telemetry().armed
    link.takeoff(2.5)
    assert wait(lambda: link.telemetry().altitude > 2.2 and link.telemetry().mode == "AUTO.LOITER", 30.0)
    seen = _modes_seen(link, 4.0, VelocityCommand(1.0, 0.0, 0.0, 0.0))
    v = link.telemetry().velocity
    assert link.telemetry().mode == "OFFBOARD" and math.hypot(v[0], v[1]) > 0.4  # README: 0.5-0.8 m/s
    link.hold()
    seen |= _modes_seen(link, 3.0)
    tel = link.telemetry()
    # hold() switched to Hold before the stream ended: PX4's offboard-loss failsafe (Position) never fired.
    assert tel.mode == "AUTO.LOITER" and "POSCTL" not in seen and not tel.pilot_override
    assert tel.altitude > 1.5


@pytest.mark.long
def test_px4_offboard_loss_is_the_firmwares_failsafe(px4):
    """The companion dies in OFFBOARD: PX4 leaves OFFBOARD by itself within its timeout (COM_OF_LOSS_T, which
    the link set to 0.5 s; PX4's default is 1 s) plus margin."""
    sitl, link = px4
    if not link.telemetry().armed:
        link.arm(timeout=60.0)
        link.takeoff(2.5)
        assert wait(lambda: link.telemetry().altitude > 2.2, 30.0)
    _modes_seen(link, 2.0, VelocityCommand(0.5, 0.0, 0.0, 0.0))
    assert link.telemetry().mode == "OFFBOARD"
    link.close()  # the companion process is gone: no zero setpoint, no Hold
    watcher = MavlinkLink(sitl.url, target_system=sitl.system_id)
    try:
        watcher.connect(timeout=10.0)
        assert wait(lambda: watcher.telemetry().mode not in ("OFFBOARD", "UNKNOWN"), 5.0)
        assert watcher.telemetry().mode in ("POSCTL", "AUTO.LAND", "AUTO.LOITER", "AUTO.RTL", "ALTCTL")
        watcher.land()  # land() with disarm on the real firmware
        assert wait(lambda: not watcher.telemetry().armed, 60.0)
        assert watcher.telemetry().landed
    finally:
        watcher.close()
