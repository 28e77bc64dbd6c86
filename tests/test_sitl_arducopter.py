"""MavlinkLink against the real ArduCopter firmware (SITL from ../shared/sitl; skipped where absent).

One booted SITL (speedup 5) serves the flight tests of this module, in order; each test first brings the
vehicle to the state it needs (`airborne`). Durations the firmware decides (GUIDED's timeout) are measured
on the autopilot's own clock (time_boot_ms), never on the wall clock: the machine is shared and SITL's
speedup is only a ceiling. The link's own wall-clock rates are scaled by the speedup (stream_hz,
command_expiry) so the firmware sees what it would at speedup 1.
"""
from __future__ import annotations

import logging
import math
import time

import pytest

from drivers.mavlink import MavlinkLink, mavlink
from neo_flight.errors import LinkLost
from neo_flight.types import VelocityCommand
from neo_flight.config import LinkConfig
from sim_sitl.autopilot_clock import AutopilotClock
from sim_sitl.external_vehicle import WAITING_FOR_POSITION, ExternalVehicle
from sitl_rig import ArduCopterSitl, Gcs, need_arducopter

SPEEDUP = 5.0
FIXTURE_GUIDED_TIMEOUT_S = 0.5


def wait(pred, timeout: float, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()


def speed(link: MavlinkLink) -> float:
    v = link.telemetry().velocity
    return math.hypot(v[0], v[1]) if math.isfinite(v[0]) else math.nan


def fly(link: MavlinkLink, cmd: VelocityCommand, autopilot_s: float) -> None:
    """Stream `cmd` as a mission loop would, for `autopilot_s` seconds of the autopilot's clock."""
    t0 = link.autopilot_time_s
    while link.autopilot_time_s - t0 < autopilot_s:
        link.send_velocity(VelocityCommand(cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate))
        time.sleep(0.02)


def airborne(link: MavlinkLink, alt: float = 2.0) -> None:
    """Armed, flying and still in GUIDED at about `alt` m, whatever the previous test left."""
    if link.telemetry().pilot_override:
        link.acknowledge_override()
    tel = link.telemetry()
    if tel.armed and tel.mode != "GUIDED":
        link.set_mode("GUIDED")  # e.g. LOITER at zero throttle (SITL's RC) descends and would disarm
    if not link.telemetry().armed:
        assert wait(lambda: link.telemetry().landed, 60.0)
        link.arm(timeout=60.0)
        link.takeoff(alt)
    elif link.telemetry().landed:
        link.takeoff(alt)  # armed on the ground (it would auto-disarm): climb again
    elif link.telemetry().altitude < alt - 0.3:
        t_end = time.monotonic() + 30.0
        while link.telemetry().altitude < alt - 0.2 and time.monotonic() < t_end:
            link.send_velocity(VelocityCommand(0.0, 0.0, -1.0, 0.0))
            time.sleep(0.02)
    assert wait(lambda: link.telemetry().altitude > alt - 0.3, 30.0), link.telemetry()
    link.hold()
    assert wait(lambda: speed(link) < 0.1, 20.0)


@pytest.fixture(scope="module")
def fc(tmp_path_factory):
    """One booted ArduCopter SITL with a connected companion link (system 1 bound, ArduPilot learnt)."""
    need_arducopter()
    sitl = ArduCopterSitl(tmp_path_factory.mktemp("arducopter"), speedup=SPEEDUP)
    link = None
    try:
        sitl.start()
        # GUID_TIMEOUT is on the firmware's clock: 0.5 s there is 0.1 s of this wall-clock link's time, which
        # its scaled 50 Hz stream keeps; the 0.1 s default would be 0.02 s wall (the mission runs on the
        # autopilot's clock instead: tests/test_sitl_mission.py).
        link = MavlinkLink(sitl.url(0), stream_hz=10.0 * SPEEDUP, command_expiry=0.5 / SPEEDUP,
                           startup_grace=15.0 / SPEEDUP + 2.0, guided_timeout_s=FIXTURE_GUIDED_TIMEOUT_S)
        link.connect(timeout=20.0)
        yield sitl, link
    finally:
        if link is not None:
            link.close()
        sitl.stop()


def test_connect_binds_system_1_before_any_position(fc):
    sitl, link = fc
    tel = link.telemetry()
    assert link.target_system == 1 and link.autopilot == "ardupilot"
    assert tel.link_ok and tel.mode == "STABILIZE" and not tel.armed
    # The firmware sends no position before its EKF has an origin (GPS lock, seconds after boot).
    assert math.isnan(tel.position[0]) and math.isnan(tel.altitude)
    assert wait(lambda: link.autopilot_time_s is not None, 5.0)


def test_arming_through_prearm_refusals_and_guided_asked_again(fc, caplog):
    sitl, link = fc
    caplog.set_level(logging.INFO, logger="drivers.mavlink")
    link.arm(timeout=90.0)
    tel = link.telemetry()
    assert tel.armed and tel.mode == "GUIDED" and not tel.pilot_override
    refusals = [r.getMessage() for r in caplog.records if r.getMessage().startswith(("autopilot: PreArm:",
                                                                                     "autopilot: Arm:"))]
    assert refusals, "the firmware refused arming before the EKF was ready, with its reasons"
    # ArduCopter sets STABILIZE again when its boot completes: the link asked for GUIDED again.
    assert link.stats.mode_reasks >= 1


def test_takeoff(fc):
    sitl, link = fc
    if not link.telemetry().armed:
        link.arm(timeout=60.0)
    t0 = link.autopilot_time_s
    link.takeoff(1.8)
    assert wait(lambda: link.telemetry().altitude > 1.7, 30.0), link.telemetry()
    took = link.autopilot_time_s - t0
    assert 1.0 < took < 15.0  # README of the firmware: about 5 s to 1.8 m
    assert not link.telemetry().pilot_override


def test_body_ned_velocity_is_tracked(fc):
    sitl, link = fc
    airborne(link)
    yaw = link.telemetry().yaw
    fly(link, VelocityCommand(1.0, 0.0, 0.0, 0.0), 4.0)
    samples = []
    t0 = link.autopilot_time_s
    while link.autopilot_time_s - t0 < 3.0:
        link.send_velocity(VelocityCommand(1.0, 0.0, 0.0, 0.0))
        v = link.telemetry().velocity
        samples.append((v[0], v[1]))
        time.sleep(0.02)
    vn = sum(s[0] for s in samples) / len(samples)
    ve = sum(s[1] for s in samples) / len(samples)
    assert 0.9 < math.hypot(vn, ve) < 1.1
    # Body forward is along the heading (type_mask 0x05C7 holds the heading at zero yaw rate).
    assert abs(math.remainder(math.atan2(ve, vn) - yaw, 2 * math.pi)) < math.radians(10)
    assert abs(math.remainder(link.telemetry().yaw - yaw, 2 * math.pi)) < math.radians(5)


def test_hold_stops_and_stays(fc):
    sitl, link = fc
    airborne(link)
    fly(link, VelocityCommand(1.0, 0.0, 0.0, 0.0), 3.0)
    link.hold()
    t0 = link.autopilot_time_s
    assert wait(lambda: speed(link) < 0.1, 20.0)
    assert link.autopilot_time_s - t0 < 4.0
    p0 = link.telemetry().position
    t1 = link.autopilot_time_s
    assert wait(lambda: link.autopilot_time_s - t1 > 3.0, 20.0)
    p1 = link.telemetry().position
    assert math.dist(p0[:2], p1[:2]) < 0.5 and link.telemetry().mode == "GUIDED"


def test_link_expiry_sends_zero_and_the_drone_stops(fc):
    sitl, link = fc
    airborne(link)
    expired0 = link.stats.expired_commands
    fly(link, VelocityCommand(1.0, 0.0, 0.0, 0.0), 3.0)  # then the mission stops refreshing
    assert wait(lambda: link.stats.expired_commands > expired0, 5.0)
    t0 = link.autopilot_time_s
    assert wait(lambda: speed(link) < 0.05, 30.0)
    assert link.autopilot_time_s - t0 < 6.0


def test_hung_mission_guided_timeout_stops_the_drone(fc):
    """A process that hangs sends nothing at all: the firmware's own GUIDED timeout stops the drone. The
    link set it at connect (GUID_TIMEOUT = guided_timeout_s, here 0.5 s; the firmware's default is 3 s)."""
    sitl, link = fc
    hold = link.setpoint_hold_s
    assert hold == pytest.approx(FIXTURE_GUIDED_TIMEOUT_S, abs=1e-3), "the firmware confirmed it"
    airborne(link)
    other = Gcs(sitl.url(2), heartbeat_hz=2.0 * SPEEDUP)  # a second sender on SERIAL2 plays the mission
    try:
        t_last = link.autopilot_time_s
        while link.autopilot_time_s - t_last < 4.0 or speed(link) < 0.9:
            other.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x05C7, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.1 / SPEEDUP)
            if link.autopilot_time_s - t_last > 30.0:
                pytest.fail("the firmware never reached 1 m/s")
        t_last = link.autopilot_time_s  # the last setpoint: now the mission "hangs"
        trace = []
        while link.autopilot_time_s - t_last < 8.0:
            trace.append((link.autopilot_time_s - t_last, speed(link)))
            time.sleep(0.02)
    finally:
        other.close()
    moving = [t for t, s in trace if s > 0.9]
    stopped = [t for t, s in trace if s < 0.05]
    # Held the setpoint only until our timeout, then the firmware's stop (about 1.2 s from 1 m/s to < 0.1).
    assert moving and max(moving) < hold + 0.6, f"kept 1 m/s past GUID_TIMEOUT: {trace[:20]}"
    assert stopped and min(stopped) < hold + 3.0, f"GUIDED's timeout stopped the drone: {trace[-5:]}"
    assert link.telemetry().mode == "GUIDED" and not link.telemetry().pilot_override


def test_pilot_override_from_a_second_gcs_is_reported_not_fought(fc):
    sitl, link = fc
    airborne(link)
    gcs = Gcs(sitl.url(1), heartbeat_hz=2.0 * SPEEDUP)
    try:
        fly(link, VelocityCommand(0.5, 0.0, 0.0, 0.0), 1.0)
        gcs.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                       mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0, 0, 0, 0, 0)  # LOITER
        t_end = time.monotonic() + 10.0
        while not link.telemetry().pilot_override and time.monotonic() < t_end:
            link.send_velocity(VelocityCommand(0.5, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        tel = link.telemetry()
        assert tel.pilot_override and tel.mode == "LOITER"
        sent0, dropped0 = link.stats.setpoints_sent, link.stats.dropped_velocity
        t0 = link.autopilot_time_s
        while link.autopilot_time_s - t0 < 5.0:  # the mission keeps asking: the link drops it
            link.send_velocity(VelocityCommand(0.5, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        assert link.stats.setpoints_sent == sent0 and link.stats.dropped_velocity > dropped0
        assert link.telemetry().mode == "LOITER", "the link never switched back"
    finally:
        gcs.close()
    link.acknowledge_override()
    link.set_mode("GUIDED")  # LOITER at SITL's zero throttle would descend


def test_statustext_reaches_a_second_gcs(fc):
    sitl, link = fc
    gcs = Gcs(sitl.url(1), heartbeat_hz=2.0 * SPEEDUP)
    try:
        time.sleep(0.5)  # the firmware routes to a channel once it has heard on it
        link.send_text("NeoFlight cue: stop, obstacle ahead", "warning")
        m = gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "obstacle ahead" in str(m.text), 5.0)
    finally:
        gcs.close()
    assert m is not None, "our STATUSTEXT was routed by the firmware to the other ground station"
    assert m.get_srcSystem() == 1 and m.get_srcComponent() == 191
    assert m.severity == mavlink.MAV_SEVERITY_WARNING


def test_land_then_disarm(fc):
    sitl, link = fc
    airborne(link)
    link.land()
    assert link.telemetry().mode == "LAND"
    assert wait(lambda: not link.telemetry().armed, 60.0)
    tel = link.telemetry()
    assert tel.landed and not tel.pilot_override and tel.altitude < 0.3


def test_rtl_returns_home_and_lands(fc):
    sitl, link = fc
    if link.telemetry().armed:
        link.land()
        assert wait(lambda: not link.telemetry().armed, 60.0)
    airborne(link)  # arms here: ArduCopter's home is where it armed
    home = link.telemetry().position
    fly(link, VelocityCommand(2.0, 0.0, 0.0, 0.0), 3.0)
    assert math.dist(link.telemetry().position[:2], home[:2]) > 3.0
    link.rtl()
    assert link.telemetry().mode == "RTL"
    assert wait(lambda: not link.telemetry().armed, 90.0)
    tel = link.telemetry()
    assert math.dist(tel.position[:2], home[:2]) < 1.5 and not tel.pilot_override and tel.landed


def test_gcs_failsafe_is_the_firmwares_and_reported(fc):
    """FS_GCS_ENABLE=1 and the ground station goes silent: ArduCopter's failsafe acts; the link reports it,
    stops commanding and never switches back. The companion's own heartbeat (system 1) does not mask it."""
    sitl, link = fc
    airborne(link)
    gcs = Gcs(sitl.url(1), heartbeat_hz=4.0 * SPEEDUP)
    try:
        assert gcs.set_param("FS_OPTIONS", 0) and gcs.set_param("FS_GCS_ENABLE", 1)
        fly(link, VelocityCommand(0.3, 0.0, 0.0, 0.0), 3.0)
        assert link.telemetry().mode == "GUIDED" and not link.telemetry().pilot_override
        gcs.heartbeats = False  # the ground station goes silent; the companion keeps its heartbeat
        t0 = link.autopilot_time_s
        while not link.telemetry().pilot_override and link.autopilot_time_s - t0 < 20.0:
            link.send_velocity(VelocityCommand(0.3, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        took = link.autopilot_time_s - t0
        tel = link.telemetry()
        assert tel.pilot_override and tel.mode in ("RTL", "LAND", "SMART_RTL"), tel
        assert took > 4.0  # FS_GCS_TIMEOUT is 5 s
        sent0 = link.stats.setpoints_sent
        t1 = link.autopilot_time_s
        while link.autopilot_time_s - t1 < 3.0:
            link.send_velocity(VelocityCommand(0.3, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        assert link.stats.setpoints_sent == sent0 and link.telemetry().mode == tel.mode
    finally:
        gcs.close()


def test_firmware_restart_drops_tcp_and_the_link_comes_back(fc, capfd):
    """The autopilot process dies (TCP EOF) and comes back: link_ok false, typed error, reconnect, resume."""
    sitl, link = fc
    sitl.stop()
    assert wait(lambda: not link.telemetry().link_ok, 5.0)
    assert link.stats.link_drops >= 1
    with pytest.raises(LinkLost):
        link.send_velocity(VelocityCommand(0.0, 0.0, 0.0, 0.0))
    sitl.start()
    assert wait(lambda: link.telemetry().link_ok, 15.0), "reconnected within the bounded backoff"
    assert link.stats.reconnects >= 1 and link.target_system == 1
    assert wait(lambda: link.autopilot_time_s is not None, 5.0)
    n0 = link.stats.by_type.get("ATTITUDE", 0)
    t0 = link.autopilot_time_s
    assert wait(lambda: link.autopilot_time_s > t0 + 2.0, 10.0)
    # Streams asked again: 10 Hz ATTITUDE on the autopilot's clock (its default on SERIAL0 is lower).
    rate = (link.stats.by_type.get("ATTITUDE", 0) - n0) / (link.autopilot_time_s - t0)
    assert rate > 7.0
    out = capfd.readouterr()
    assert "EOF on TCP socket" not in out.out + out.err and len(out.out) < 2000


def test_external_vehicle_waits_for_the_position_then_anchors_on_the_autopilots_clock(tmp_path):
    """`sim --vehicle external`'s vehicle side: no world anchor before the firmware's EKF origin."""
    sitl = ArduCopterSitl(tmp_path, speedup=10.0)
    ev = None
    clock = AutopilotClock(lambda: ev.link.autopilot_time_s if ev is not None else None)
    said = []
    try:
        sitl.start()
        ev = ExternalVehicle(LinkConfig(), url=sitl.url(0), autopilot=None, clock=clock, tlog=None,
                             start=(1.0, -2.0, 0.5))
        ev.link.connect(timeout=10.0)
        assert ev.pose() == ((1.0, -2.0, 0.0), 0.5)  # nothing to anchor on yet: the start pose, no origin
        assert ev.origin is None
        waited = ev.wait_for_pose(120.0, lambda state, t: said.append(state))
        assert WAITING_FOR_POSITION in said and waited > 0.5
        (n, e, d), yaw = ev.pose()
        assert math.hypot(n - 1.0, e + 2.0) < 0.3 and abs(math.remainder(yaw - 0.5, 2 * math.pi)) < 0.05
        assert 3.0 < clock.rate < 12.0  # the clock runs at the autopilot's speed (10x at most; CPU shared)
    finally:
        if ev is not None:
            ev.link.close()
        sitl.stop()
