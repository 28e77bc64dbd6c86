"""What `MavlinkVehicle` answers a ground station on connect, with plain pymavlink as the ground station over
real loopback UDP (lockstep): the parameter protocol (list, read, set changing behaviour, refusals),
AUTOPILOT_VERSION and its capability bits, HOME_POSITION, an empty mission, and FTP refused at once."""
from __future__ import annotations

import math
import os
import struct

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim_sitl.dynamics import VehicleParams  # noqa: E402
from sim_sitl.mavlink_vehicle import MavlinkVehicle  # noqa: E402
from sim_sitl.vehicle_params import params_for  # noqa: E402

mavutil.set_dialect("ardupilotmega")
M = mavutil.mavlink
DT = 0.02
REAL32 = M.MAV_PARAM_TYPE_REAL32


class Gcs:
    """A pymavlink ground station stepping the vehicle in lockstep and keeping every message it gets."""

    def __init__(self, vehicle: MavlinkVehicle) -> None:
        self.v = vehicle
        self.sysid = vehicle.system_id
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.port}", source_system=255,
                                               source_component=190)
        self.msgs: list = []
        self.beating = True
        self._next_hb = 0.0

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            if self.beating and self.v.t >= self._next_hb:
                self._next_hb = self.v.t + 1.0
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.v.step(DT)
            while (m := self.conn.recv_msg()) is not None:
                self.msgs.append(m)

    def of(self, mtype: str) -> list:
        return [m for m in self.msgs if m.get_type() == mtype]

    def param_set(self, name: str, value: float, ptype: int = REAL32):
        self.msgs.clear()
        self.conn.mav.param_set_send(self.sysid, 1, name.encode(), float(value), ptype)
        self.run(0.1)
        echoes = [m for m in self.of("PARAM_VALUE") if m.param_id == name]
        assert len(echoes) == 1, f"PARAM_SET {name}: {len(echoes)} PARAM_VALUE echoes"
        return echoes[0]

    def cmd(self, command: int, *p: float) -> list:
        """COMMAND_LONG; returns the messages that came back, in order."""
        self.msgs.clear()
        self.conn.mav.command_long_send(self.sysid, 1, command, 0, *(list(p) + [0.0] * (7 - len(p))))
        self.run(0.1)
        return list(self.msgs)

    def ack(self, got: list, command: int) -> int:
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert len(acks) == 1, f"{len(acks)} COMMAND_ACKs for {command}"
        return acks[0].result

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def gcs():
    # Quick generic airframe, a non-default system id and guided timeout (so no answer is a default by chance).
    v = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.3, system_id=7, guided_timeout=2.5,
                       params=VehicleParams())
    g = Gcs(v)
    g.run(0.1)
    yield g
    g.close()
    v.close()


def _airborne(g: Gcs) -> None:
    g.run(0.4)
    assert g.ack(g.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4), M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert g.ack(g.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), M.MAV_CMD_COMPONENT_ARM_DISARM) == 0
    assert g.ack(g.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0), M.MAV_CMD_NAV_TAKEOFF) == 0
    g.run(3.0)
    assert g.v.state.altitude > 1.8


def test_param_list_has_every_parameter_once_with_count_and_index(gcs):
    table = params_for("ardupilot")
    gcs.msgs.clear()
    gcs.conn.mav.param_request_list_send(7, 1)
    gcs.run(0.1)
    got = gcs.of("PARAM_VALUE")
    assert sorted(m.param_index for m in got) == list(range(len(table)))
    assert {m.param_count for m in got} == {len(table)}
    by_name = {m.param_id: m for m in got}
    assert set(by_name) == {p.name for p in table}
    assert by_name["MAV_SYSID"].param_value == 7 and by_name["MAV_SYSID"].param_type == M.MAV_PARAM_TYPE_INT16
    assert by_name["GUID_TIMEOUT"].param_value == pytest.approx(2.5) and by_name["GUID_TIMEOUT"].param_type == REAL32
    assert by_name["LAND_SPEED"].param_value == round(VehicleParams().land_speed * 100)  # cm/s, as ArduCopter
    assert by_name["FS_GCS_ENABLE"].param_value == 5  # the vehicle's GCS failsafe lands


def test_param_read_by_name_and_by_index_and_unknown_gets_no_answer(gcs):
    gcs.conn.mav.param_request_read_send(7, 1, b"FS_GCS_TIMEOUT", -1)
    gcs.run(0.1)
    (m,) = gcs.of("PARAM_VALUE")
    assert m.param_value == pytest.approx(gcs.v.gcs_timeout)
    assert params_for("ardupilot")[m.param_index].name == "FS_GCS_TIMEOUT"
    gcs.msgs.clear()
    gcs.conn.mav.param_request_read_send(7, 1, b"", 0)
    gcs.run(0.1)
    assert [(p.param_id, p.param_index) for p in gcs.of("PARAM_VALUE")] == [(params_for("ardupilot")[0].name, 0)]
    gcs.msgs.clear()
    gcs.conn.mav.param_request_read_send(7, 1, b"NO_SUCH_PARAM", -1)
    gcs.conn.mav.param_set_send(7, 1, b"NO_SUCH_PARAM", 1.0, REAL32)
    gcs.conn.mav.param_request_list_send(8, 1)  # another system's list: not ours to answer
    gcs.run(0.1)
    assert gcs.of("PARAM_VALUE") == [] and gcs.v.stats.unknown_params == 2


def test_guid_timeout_set_changes_when_guided_stops_the_vehicle(gcs):
    _airborne(gcs)
    echo = gcs.param_set("GUID_TIMEOUT", 0.5)
    assert echo.param_value == pytest.approx(0.5) and gcs.v.guided_timeout == pytest.approx(0.5)
    gcs.conn.mav.set_position_target_local_ned_send(0, 7, 1, M.MAV_FRAME_BODY_NED, 0x05C7,
                                                    0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0)
    gcs.run(0.45)
    assert math.hypot(*gcs.v.state.velocity[:2]) > 0.5  # the one setpoint is flown until it times out
    gcs.run(1.5)
    # with the constructor's 2.5 s it would still be flying at 1 m/s here
    assert math.hypot(*gcs.v.state.velocity[:2]) < 0.05 and gcs.v.mode == "GUIDED"


def test_sim_batt_voltage_set_changes_the_reported_battery_voltage(gcs):
    gcs.run(1.1)
    before = gcs.of("SYS_STATUS")[-1]
    # the 3S pack of sim_sitl/firmware_battery.py: V(p) = 10.5 V + 2.1 V * p / 100, 12.6 V full (SITL's default)
    assert before.voltage_battery == pytest.approx((10.5 + 2.1 * before.battery_remaining / 100) * 1000, abs=25)
    assert 12_000 < before.voltage_battery <= 12_600
    assert gcs.param_set("SIM_BATT_VOLTAGE", 16.8).param_value == pytest.approx(16.8)
    gcs.run(1.1)
    after, cells = gcs.of("SYS_STATUS")[-1], gcs.of("BATTERY_STATUS")[-1]
    assert after.voltage_battery == pytest.approx(before.voltage_battery * 16.8 / 12.6, rel=0.01)
    sent = [c for c in cells.voltages if c != 65535]
    assert len(sent) == 3 and len(set(sent)) == 1  # one reading a cell, the others "no cell"
    assert sum(cells.voltages[:3]) == pytest.approx(after.voltage_battery, abs=3)
    assert after.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # armable: prearm healthy


def test_integer_and_scaled_params_change_the_model(gcs):
    echo = gcs.param_set("LAND_SPEED", 75.4, REAL32)  # an integer parameter sent as a float
    assert echo.param_value == 75 and echo.param_type == M.MAV_PARAM_TYPE_INT16  # rounded, as ArduCopter does
    assert gcs.v.model.params.land_speed == pytest.approx(0.75)
    assert gcs.param_set("RTL_ALT", 1500, M.MAV_PARAM_TYPE_INT32).param_value == 1500
    assert gcs.v.rtl_alt_m == pytest.approx(15.0)
    assert gcs.param_set("MAV_GCS_SYSID", 200, M.MAV_PARAM_TYPE_INT16).param_value == 200
    assert gcs.v.gcs_sysid == 200


def test_refused_param_sets_echo_the_unchanged_value_and_say_why(gcs):
    assert gcs.param_set("GUID_TIMEOUT", 99.0).param_value == pytest.approx(2.5)
    assert gcs.v.guided_timeout == pytest.approx(2.5)
    assert any("GUID_TIMEOUT" in t.text for t in gcs.of("STATUSTEXT"))
    assert gcs.param_set("GUID_TIMEOUT", float("nan")).param_value == pytest.approx(2.5)
    assert gcs.param_set("MAV_SYSID", 3, M.MAV_PARAM_TYPE_INT16).param_value == 7
    assert "Param write denied (MAV_SYSID)" in [t.text for t in gcs.of("STATUSTEXT")]
    assert gcs.param_set("FS_GCS_ENABLE", 3, M.MAV_PARAM_TYPE_INT8).param_value == 5  # SmartRTL: not simulated
    assert gcs.v.fs_gcs_enable and gcs.v.stats.params_refused == 4


def test_fs_gcs_enable_switches_the_failsafe_off_and_to_rtl(gcs):
    assert gcs.param_set("FS_GCS_ENABLE", 0, M.MAV_PARAM_TYPE_INT8).param_value == 0
    assert not gcs.v.fs_gcs_enable
    assert gcs.param_set("FS_GCS_ENABLE", 1, M.MAV_PARAM_TYPE_INT8).param_value == 1
    assert gcs.param_set("FS_GCS_TIMEOUT", 2.0).param_value == pytest.approx(2.0)
    _airborne(gcs)
    gcs.beating = False
    gcs.run(1.5)
    assert gcs.v.mode == "GUIDED"
    gcs.run(1.5)
    assert gcs.v.mode == "RTL" and "GCS Failsafe" in gcs.v.status_texts


def test_autopilot_version_follows_its_ack_and_states_mavlink2(gcs):
    for command, p1 in ((M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                        (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)):
        got = [m for m in gcs.cmd(command, p1) if m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION")]
        assert [m.get_type() for m in got] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]  # ArduPilot's order
        assert got[0].result == M.MAV_RESULT_ACCEPTED
        caps = got[1].capabilities
        for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
                    M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT):
            assert caps & bit, M.enums["MAV_PROTOCOL_CAPABILITY"][bit].name
        for bit in (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_FTP,
                    M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT):
            assert not caps & bit, M.enums["MAV_PROTOCOL_CAPABILITY"][bit].name  # not implemented
        assert got[1].flight_sw_version >> 24 == 4 and bytes(got[1].flight_custom_version).startswith(b"neosim")
    # ArduCopter answers the protocol-version request UNSUPPORTED (measured on its SITL), unknown ids FAILED
    got = gcs.cmd(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)
    assert gcs.ack(got, M.MAV_CMD_REQUEST_PROTOCOL_VERSION) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.ack(gcs.cmd(M.MAV_CMD_REQUEST_MESSAGE, 4444), M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_FAILED


def test_home_position_and_one_off_telemetry_on_request(gcs):
    got = gcs.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert gcs.ack(got, M.MAV_CMD_REQUEST_MESSAGE) == M.MAV_RESULT_ACCEPTED
    (home,) = [m for m in got if m.get_type() == "HOME_POSITION"]
    assert home.latitude == int(gcs.v.home_lat * 1e7) and home.longitude == int(gcs.v.home_lon * 1e7)
    got = gcs.cmd(M.MAV_CMD_GET_HOME_POSITION)  # the deprecated command MAVProxy sends every few seconds
    assert gcs.ack(got, M.MAV_CMD_GET_HOME_POSITION) == 0 and [m.get_type() for m in got].count("HOME_POSITION") == 1
    gcs.conn.mav.request_data_stream_send(7, 1, M.MAV_DATA_STREAM_ALL, 0, 0)  # streams off
    gcs.run(0.1)
    got = gcs.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE)
    assert gcs.ack(got, M.MAV_CMD_REQUEST_MESSAGE) == 0 and [m.get_type() for m in got].count("ATTITUDE") == 1


def test_no_mission_fence_or_rally_and_uploads_refused(gcs):
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        gcs.msgs.clear()
        gcs.conn.mav.mission_request_list_send(7, 1, mission_type)
        gcs.run(0.1)
        (count,) = gcs.of("MISSION_COUNT")
        assert (count.count, count.mission_type, count.target_system, count.target_component) == \
            (0, mission_type, 255, 190)
    gcs.msgs.clear()
    gcs.conn.mav.mission_count_send(7, 1, 3, 0)
    gcs.conn.mav.mission_clear_all_send(7, 1, 0)
    gcs.run(0.1)
    assert [a.type for a in gcs.of("MISSION_ACK")] == [M.MAV_MISSION_UNSUPPORTED, M.MAV_MISSION_ACCEPTED]


def test_ftp_is_refused_at_once(gcs):
    # MAVFTP OpenFileRO("@PARAM/param.pck"), as MAVProxy sends first: a NAK, FileNotFound, for the next seq
    name = b"@PARAM/param.pck"
    payload = struct.pack("<HBBBBBBI", 41, 0, 4, len(name), 0, 0, 0, 0) + name
    gcs.conn.mav.file_transfer_protocol_send(0, 7, 1, list(payload.ljust(251, b"\0")))
    gcs.run(0.1)
    (reply,) = gcs.of("FILE_TRANSFER_PROTOCOL")
    seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req_opcode, reply.payload[12]) == (42, 129, 1, 4, 10)


def test_px4_flavour_answers_with_its_own_names_and_bytewise_integers():
    v = MavlinkVehicle("udpin:127.0.0.1:0", autopilot="px4", time_to_ready=0.3, system_id=3)
    g = Gcs(v)
    try:
        g.run(0.1)
        g.conn.mav.param_request_read_send(3, 1, b"MAV_SYS_ID", -1)
        g.run(0.1)
        (sysid,) = g.of("PARAM_VALUE")
        assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 3  # bytewise, as PX4
        assert g.param_set("COM_OF_LOSS_T", 0.6).param_value == pytest.approx(0.6)
        assert v.offboard_loss_timeout == pytest.approx(0.6)
        got = g.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        (ver,) = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        assert not ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    finally:
        g.close()
        v.close()
