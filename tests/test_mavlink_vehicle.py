"""MavlinkVehicle driven by a plain pymavlink client over loopback UDP/TCP (lockstep)."""
from __future__ import annotations

import math

import pytest

from drivers.mavlink import POSITION_TYPE_MASK, mavlink, mavutil
from sim_sitl.dynamics import VehicleParams
from sim_sitl.mavlink_vehicle import MavlinkVehicle

DT = 0.02


class Client:
    def __init__(self, vehicle: MavlinkVehicle, sysid: int = 255, url: str | None = None) -> None:
        self.v = vehicle
        self.conn = mavutil.mavlink_connection(url or f"udpout:127.0.0.1:{vehicle.port}",
                                               source_system=sysid, source_component=190)
        self.msgs: list = []
        self.alive = True
        self.next_hb = 0.0
        self.hb()

    def hb(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            if self.alive and self.v.t >= self.next_hb:  # a live ground station beats at 1 Hz
                self.next_hb = self.v.t + 1.0
                self.hb()
            self.v.step(DT)
            while (m := self.conn.recv_msg()) is not None:
                self.msgs.append(m)

    def cmd(self, command: int, *p: float) -> int:
        p = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        self.run(0.1)
        acks = [m for m in self.msgs if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no ack for {command}"
        return acks[-1].result

    def mode(self, num: int) -> int:
        return self.cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, num)

    def texts(self) -> list[str]:
        return [m.text for m in self.msgs if m.get_type() == "STATUSTEXT"]

    def count(self, mtype: str) -> int:
        return sum(1 for m in self.msgs if m.get_type() == mtype)


@pytest.fixture
def pair():
    # The quick generic airframe: these tests check the protocol, not the firmware-tuned response.
    v = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.5, gcs_timeout=1.0, params=VehicleParams(),
                       land_disarm_s=0.5)
    c = Client(v)
    yield v, c
    c.conn.close()
    v.close()


def test_prearm_refusals_then_arm_and_takeoff(pair):
    v, c = pair
    c.run(0.1)
    assert c.cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_FAILED
    assert any(t.startswith("PreArm") for t in c.texts())
    assert c.count("LOCAL_POSITION_NED") == 0  # no EKF origin yet
    c.run(0.5)
    assert c.cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_FAILED  # STABILIZE
    assert "Arm: Mode not armable" in c.texts()
    assert c.cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mavlink.MAV_RESULT_FAILED
    assert c.mode(4) == mavlink.MAV_RESULT_ACCEPTED and v.mode == "GUIDED"
    assert c.cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert c.cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0) == mavlink.MAV_RESULT_ACCEPTED
    c.run(3.0)
    assert v.state.altitude == pytest.approx(2.0, abs=0.1)
    hb = [m for m in c.msgs if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == 4 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mavlink.MAV_TYPE_QUADROTOR
    gpi = [m for m in c.msgs if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert gpi.relative_alt == pytest.approx(2000, abs=150)
    # NAV_LAND -> lands and disarms by itself.
    assert c.cmd(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
    c.run(5.0)
    assert v.mode == "LAND" and not v.state.armed and v.state.landed


def _airborne(v: MavlinkVehicle, c: Client) -> None:
    c.run(0.6)
    c.mode(4)
    c.cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.cmd(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0)
    c.run(3.0)
    c.hb()


def test_position_targets_in_each_frame(pair):
    v, c = pair
    _airborne(v, c)
    c.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, POSITION_TYPE_MASK,
                                                  3.0, -2.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)
    c.run(8.0)
    assert math.dist(v.state.position, (3.0, -2.0, -4.0)) < 0.1
    c.hb()
    c.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_BODY_OFFSET_NED, POSITION_TYPE_MASK,
                                                  1.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
    c.run(6.0)
    yaw = v.state.yaw
    assert math.dist(v.state.position, (3.0 + math.cos(yaw), -2.0 + math.sin(yaw), -4.0)) < 0.1


def test_guided_timeout_and_unsupported_frame(pair):
    v, c = pair
    v.guided_timeout = 0.5
    v.gcs_timeout = 100.0
    _airborne(v, c)
    c.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_GLOBAL, 0x05C7,
                                                  0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    c.run(0.2)
    assert v.stats.ignored_setpoints == 1
    c.conn.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0x05C7,
                                                  0, 0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0)
    c.run(0.4)
    assert math.hypot(*v.state.velocity[:2]) > 0.7
    c.run(1.5)
    assert math.hypot(*v.state.velocity[:2]) < 0.05 and v.mode == "GUIDED"


def test_gcs_failsafe_only_after_gcs_heard():
    v = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.2, gcs_timeout=1.0)
    other = Client(v, sysid=7)  # not the GCS id: never arms the failsafe
    try:
        _airborne(v, other)
        other.run(3.0)
        assert v.mode == "GUIDED"
        gcs = Client(v, sysid=255)
        gcs.run(1.5)
        assert v.mode == "GUIDED"
        gcs.alive = False
        gcs.run(2.5)
        assert v.mode == "LAND" and "GCS Failsafe" in v.status_texts
        gcs.conn.close()
    finally:
        other.conn.close()
        v.close()


def test_message_interval_data_stream_and_set_mode(pair):
    v, c = pair
    c.run(0.6)
    assert c.cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 50_000) == 0
    c.msgs.clear()
    c.run(1.0)
    assert 18 <= c.count("ATTITUDE") <= 22
    c.conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_ALL, 0, 0)
    c.run(0.2)
    c.msgs.clear()
    c.run(1.0)
    assert c.count("ATTITUDE") == 0 and c.count("HEARTBEAT") >= 1
    c.conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
    c.run(0.1)
    assert v.mode == "LOITER" and c.count("COMMAND_ACK") == 0  # SET_MODE: no ack
    assert c.mode(3) == mavlink.MAV_RESULT_FAILED  # AUTO is not implemented
    assert c.cmd(31000) == mavlink.MAV_RESULT_UNSUPPORTED


def test_blackout_and_several_vehicles_over_tcp():
    a = MavlinkVehicle("tcpin:127.0.0.1:0", time_to_ready=0.2)
    b = MavlinkVehicle("tcpin:127.0.0.1:0", time_to_ready=0.2, system_id=2)
    try:
        assert a.port != b.port
        ca, cb = Client(a, url=f"tcp:127.0.0.1:{a.port}"), Client(b, url=f"tcp:127.0.0.1:{b.port}")
        ca.hb()
        ca.run(1.2)
        cb.run(1.2)
        assert ca.count("HEARTBEAT") >= 1 and {m.get_srcSystem() for m in cb.msgs} == {2}
        a.inject_fault("blackout", 1.5)
        ca.msgs.clear()
        ca.run(1.4)
        assert ca.msgs == []
        ca.run(1.0)
        assert ca.count("HEARTBEAT") >= 1
        ca.conn.close()
        cb.conn.close()
    finally:
        a.close()
        b.close()
