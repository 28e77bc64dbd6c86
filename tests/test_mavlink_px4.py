"""MavlinkLink's PX4 path against MavlinkVehicle(autopilot="px4") over real loopback sockets, in lockstep."""
from __future__ import annotations

import math

import pytest

from drivers.mavlink import VELOCITY_TYPE_MASK, MavlinkLink, mavlink
from neo_flight.errors import CommandRejected
from neo_flight.types import SimClock, VelocityCommand
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from lockstep_rig import DT, LockstepFlying

# PX4 v1.16 HEARTBEAT custom_mode values as seen on SITL (issue 8), stated independently of encode_mode.
PX4_CUSTOM = {"OFFBOARD": 0x00060000, "AUTO.LOITER": 0x03040000, "POSCTL": 0x00030000,
              "AUTO.LAND": 0x06040000, "AUTO.TAKEOFF": 0x02040000, "AUTO.RTL": 0x05040000}


class Rig(LockstepFlying):
    """A SimClock, one PX4-flavoured vehicle and one lockstep link, stepped together."""

    def __init__(self, vehicle_kw: dict | None = None, link_kw: dict | None = None) -> None:
        self.clock = SimClock()
        kw = dict(autopilot="px4", time_to_ready=0.3, heartbeat_hz=5.0, offboard_loss_timeout=0.5)
        kw.update(vehicle_kw or {})
        self.vehicle = MavlinkVehicle("udpin:127.0.0.1:0", **kw)
        lkw = dict(autopilot="px4", clock=self.clock, lockstep=True, idle=self.idle, startup_grace=0.3,
                   command_timeout=0.3, mode_timeout=2.0, arm_retry_interval=0.2)
        lkw.update(link_kw or {})
        self.link = MavlinkLink(f"udpout:127.0.0.1:{self.vehicle.port}", **lkw)

    def idle(self, dt: float) -> None:
        self.vehicle.step(dt)
        self.clock.advance(dt)

    def fly_up(self, alt: float = 2.0) -> None:
        self.link.connect(timeout=3.0)
        self.link.arm(timeout=5.0)
        self.link.takeoff(alt)
        assert self.wait(lambda: self.vehicle.mode == "AUTO.LOITER" and self.vehicle.state.altitude > alt - 0.1, 10.0)

    def offboard(self, cmd: VelocityCommand = VelocityCommand(0.0, 0.0, 0.0, 0.0)) -> None:
        """Stream `cmd` until the link has switched the vehicle to OFFBOARD."""
        self.run(1.0, cmd)
        assert self.vehicle.mode == "OFFBOARD"

    def raw_setpoint(self, frame: int, vx: float, vy: float, vz: float) -> None:
        """A velocity setpoint in any frame, sent on the link's own socket (so replies still reach it)."""
        self.link._send("set_position_target_local_ned_send", 0, self.vehicle.system_id, 1, frame,
                        VELOCITY_TYPE_MASK, 0, 0, 0, vx, vy, vz, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self.link.close()
        self.vehicle.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_learns_px4_and_mode_numbers_match_px4():
    r = Rig(link_kw=dict(autopilot="auto"))
    try:
        r.link.connect(timeout=3.0)
        assert r.link.autopilot == "px4" and r.link.mode == "AUTO.LOITER"
        assert r.vehicle.custom_mode == PX4_CUSTOM["AUTO.LOITER"]
        r.run(0.5)  # past the vehicle's time-to-ready (position estimate)
        for name in ("POSCTL", "OFFBOARD", "AUTO.LAND", "AUTO.RTL", "AUTO.LOITER"):
            r.link.set_mode(name)  # MAV_CMD_DO_SET_MODE with PX4 main/sub modes, verified by the heartbeat
            assert r.vehicle.custom_mode == PX4_CUSTOM[name] and r.link.mode == name
        with pytest.raises(CommandRejected):
            r.link.set_mode("AUTO.MISSION")  # not implemented by this vehicle
    finally:
        r.close()


def test_arming_in_offboard_needs_the_setpoint_stream(rig):
    link, veh = rig.link, rig.vehicle
    link.connect(timeout=3.0)
    rig.run(0.5)
    link.set_mode("OFFBOARD")  # accepted without a stream, as PX4 does
    assert veh.mode == "OFFBOARD"
    with pytest.raises(CommandRejected) as exc:
        link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # by hand: no pre-stream
    assert "resolve system health failures" in str(exc.value)
    assert not veh.state.armed
    link.arm(timeout=5.0)  # the link pre-streams setpoints first
    assert veh.state.armed and link.telemetry().armed and veh.mode == "OFFBOARD"
    assert veh.stats.ignored_setpoints > 0  # the pre-stream arrived before OFFBOARD counted


def test_takeoff_velocity_hold_land(rig):
    link, veh = rig.link, rig.vehicle
    rig.fly_up(2.0)
    assert "AUTO.TAKEOFF" in [m for _, m in veh.mode_history]
    assert abs(veh.state.altitude - 2.0) < 0.15  # param7 went out as AMSL and was read as such
    cmd = VelocityCommand(1.0, 0.5, 0.0, 0.0)
    rig.offboard(cmd)
    start, yaw0 = veh.state.position, veh.state.yaw
    rig.run(3.0, cmd)
    end = veh.state.position
    c, s = math.cos(yaw0), math.sin(yaw0)
    dn, de = end[0] - start[0], end[1] - start[1]
    fwd, right = c * dn + s * de, -s * dn + c * de
    assert 3.0 * 1.0 * 0.9 < fwd < 3.0 * 1.0 * 1.05 and 3.0 * 0.5 * 0.85 < right < 3.0 * 0.5 * 1.1
    assert abs(end[2] - start[2]) < 0.2
    assert math.dist(link.telemetry().position, veh.state.position) < 0.4
    # hold(): Hold is entered while the stream still runs, so OFFBOARD never lapses into Position.
    link.hold()
    assert veh.mode == "AUTO.LOITER" and link.telemetry().mode == "AUTO.LOITER"
    alt = veh.state.altitude
    rig.run(3.0)  # far beyond the offboard loss timeout
    assert veh.mode == "AUTO.LOITER" and "POSCTL" not in [m for _, m in veh.mode_history]
    assert math.hypot(*veh.state.velocity[:2]) < 0.05 and abs(veh.state.altitude - alt) < 0.2
    assert not link.telemetry().pilot_override
    link.land()
    assert rig.wait(lambda: not link.telemetry().armed, 15.0)  # auto-disarm after landing
    tel = link.telemetry()
    assert tel.landed and tel.mode == "AUTO.LAND" and veh.state.altitude < 0.05


def test_hung_mission_streams_zero_then_holds_never_position(rig):
    link, veh = rig.link, rig.vehicle
    rig.fly_up(2.0)
    rig.offboard(VelocityCommand(1.0, 0.0, 0.0, 0.0))
    rig.run(3.0)  # the mission loop hangs: no send_velocity refresh
    assert link.stats.expired_commands >= 1
    assert veh.mode == "AUTO.LOITER" and "POSCTL" not in [m for _, m in veh.mode_history]
    assert math.hypot(*veh.state.velocity[:2]) < 0.05 and veh.state.altitude > 1.8
    assert not link.telemetry().pilot_override


def test_pilot_switch_to_position_is_reported_not_fought(rig):
    link, veh = rig.link, rig.vehicle
    rig.fly_up(3.0)
    rig.offboard(VelocityCommand(0.5, 0.0, 0.0, 0.0))
    asked = veh.stats.commands.get("MAV_CMD_DO_SET_MODE", 0)
    veh.set_mode("POSITION")  # the pilot flips the switch
    north, alt = veh.state.position[0], veh.state.altitude
    rig.run(2.0, VelocityCommand(1.0, 0.0, 0.0, 0.0))
    tel = link.telemetry()
    assert tel.pilot_override and tel.mode == "POSCTL" and veh.mode == "POSCTL"
    assert veh.stats.commands.get("MAV_CMD_DO_SET_MODE", 0) == asked
    assert link.stats.dropped_velocity > 0
    # Position mode without sticks: holds horizontally (within the stopping distance) and sinks at ~0.5 m/s.
    assert abs(veh.state.position[0] - north) < 0.6
    sink = alt - veh.state.altitude
    assert 0.5 * 2.0 * 0.7 < sink < 0.5 * 2.0 * 1.1


def test_offboard_loss_fails_safe_to_position_and_lands():
    r = Rig()
    try:
        r.fly_up(1.5)
        r.offboard(VelocityCommand(0.0, 0.0, 0.0, 0.0))
        r.link.close()  # the companion dies in OFFBOARD
        veh = r.vehicle
        for _ in range(int(0.3 / DT)):
            veh.step(DT)
        assert veh.mode == "OFFBOARD"
        for _ in range(int(0.5 / DT)):
            veh.step(DT)
        assert veh.mode == "POSCTL" and "Failsafe activated: no offboard signal" in veh.status_texts
        for _ in range(int(6.0 / DT)):
            veh.step(DT)
        assert not veh.state.armed and veh.state.landed  # descended, landed, auto-disarmed
    finally:
        r.close()


def test_setpoint_frames_local_and_body_offset(rig):
    veh = rig.vehicle
    rig.fly_up(2.0)
    rig.link.set_mode("OFFBOARD")
    n0 = veh.state.position[0]
    for _ in range(20):  # 2 s of LOCAL_NED north at 10 Hz: accepted
        rig.raw_setpoint(mavlink.MAV_FRAME_LOCAL_NED, 1.0, 0.0, 0.0)
        rig.run(0.1)
    assert veh.mode == "OFFBOARD" and veh.state.position[0] - n0 > 1.2
    assert veh.stats.rejected_frame == 0
    for _ in range(10):  # BODY_OFFSET_NED is rejected and does not count as a stream: loss failsafe
        rig.raw_setpoint(mavlink.MAV_FRAME_BODY_OFFSET_NED, 0.0, 0.0, 0.0)
        rig.run(0.1)
    assert veh.stats.rejected_frame == 10
    assert veh.mode == "POSCTL"
