"""What the simulated vehicle answers a ground station on connect: parameters, capabilities, missions.

Written from the MAVLink microservice specs (parameter, mission and command protocols, AUTOPILOT_VERSION,
MAV_PROTOCOL_CAPABILITY) and checked against the real ArduCopter SITL build of the test material, whose
answers each flavour mirrors:

- PARAM_REQUEST_LIST: every parameter of the table (vehicle_params), index 0..count-1;
  PARAM_REQUEST_READ by index or name; PARAM_SET answered with PARAM_VALUE carrying the value now in force
  (refused values: the old one, with a STATUSTEXT). Unknown names get no answer, as on ArduPilot.
- MAV_CMD_REQUEST_MESSAGE (AUTOPILOT_VERSION, HOME_POSITION, the streamed telemetry),
  MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and MAV_CMD_GET_HOME_POSITION: COMMAND_ACK first, then the
  message (ArduPilot's order); other ids FAILED. MAV_CMD_REQUEST_PROTOCOL_VERSION: UNSUPPORTED in both
  flavours, as ArduCopter answers (measured); PX4 would send PROTOCOL_VERSION, which pymavlink's
  ardupilotmega dialect (the vehicle's) does not define.
- MISSION_REQUEST_LIST: MISSION_COUNT 0 for every plan type (no mission, fence or rally points; the real
  ArduCopter counts 1 mission item, its home at seq 0). Uploads are refused, clearing is accepted.
"""
from __future__ import annotations

import logging
import math
import struct
from dataclasses import replace
from typing import Any, Callable

from sim_sitl.mavlink_vehicle_telemetry import FULL_PACK_V
from sim_sitl.vehicle_modes import mavlink
from sim_sitl.vehicle_params import FS_GCS_ACTIONS, VehicleParam

__all__ = ["GroundStationAnswers", "capabilities_for", "FULL_PACK_V"]

log = logging.getLogger("sim_sitl.mavlink_vehicle")

_CAP = mavlink
#: MAV_PROTOCOL_CAPABILITY bits each flavour states, only for what it implements.
_COMMON_CAPS = (_CAP.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | _CAP.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | _CAP.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
_CAPS = {
    # ArduPilot sends parameter values C-cast to float (and states PARAM_FLOAT, as the firmware does)
    "ardupilot": (_COMMON_CAPS | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                  | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST),
    # PX4 sends integer parameters bytewise (their bits in the float field)
    "px4": _COMMON_CAPS | _CAP.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
}
#: flight_sw_version of the firmware each flavour imitates: (major << 24) | (minor << 16) | (patch << 8) | type
#: (MAVLink FIRMWARE_VERSION_TYPE): ArduCopter 4.7.0-dev, as the SITL build it was measured against; PX4 1.16.0.
_SW_VERSION = {"ardupilot": (4 << 24) | (7 << 16) | mavlink.FIRMWARE_VERSION_TYPE_DEV,
               "px4": (1 << 24) | (16 << 16) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL}
#: MAVLink FTP (file_transfer_protocol spec): opcodes and the error code the vehicle answers with.
_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS, _FTP_ACK, _FTP_NAK, _FTP_ERR_FILE_NOT_FOUND = 1, 8, 128, 129, 10
#: flight_custom_version (8 bytes, where a firmware puts its git hash): says this is the simulated vehicle.
_CUSTOM_VERSION = list(b"neosim\0\0")


def capabilities_for(autopilot: str) -> int:
    """The AUTOPILOT_VERSION capabilities bit mask of a flavour."""
    return _CAPS[autopilot]


class GroundStationAnswers:
    """Parameter, mission and capability answers of `MavlinkVehicle` (its state lives on the vehicle)."""

    # ------------------------------------------------------------------ parameter views (SI attributes)
    @property
    def land_speed_mps(self) -> float:
        return self.model.params.land_speed

    @land_speed_mps.setter
    def land_speed_mps(self, value: float) -> None:
        self.model.params = replace(self.model.params, land_speed=float(value))

    @property
    def position_speed_mps(self) -> float:
        return self.model.params.position_speed

    @position_speed_mps.setter
    def position_speed_mps(self, value: float) -> None:
        self.model.params = replace(self.model.params, position_speed=float(value))

    @property
    def fs_gcs_code(self) -> int:
        """FS_GCS_ENABLE: 0 off, else the code of the failsafe's mode."""
        if not self.fs_gcs_enable:
            return 0
        return next(code for code, mode in FS_GCS_ACTIONS.items() if mode == self.fs_gcs_action)

    @fs_gcs_code.setter
    def fs_gcs_code(self, value: float) -> None:
        self.fs_gcs_enable = int(value) != 0
        if self.fs_gcs_enable:
            self.fs_gcs_action = FS_GCS_ACTIONS[int(value)]

    @property
    def arming_check(self) -> int:
        """ARMING_CHECK: 1, all checks; this vehicle's few arming checks cannot be switched off."""
        return 1

    # ------------------------------------------------------------------ parameter protocol
    def _param_value(self, p: VehicleParam) -> float:
        value = float(getattr(self, p.attr)) * p.scale
        return float(round(value)) if p.is_integer else value

    def _encode(self, p: VehicleParam, value: float) -> float:
        if p.is_integer and self.autopilot == "px4":  # bytewise: the int32's bits in the float field
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    def _decode(self, p: VehicleParam, raw: float) -> float:
        if p.is_integer and self.autopilot == "px4":
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return float(round(raw)) if p.is_integer and math.isfinite(raw) else float(raw)

    def _send_param(self, index: int) -> None:
        p = self._params[index]
        pid = p.name.encode()
        self._send("param_value_send", pid, self._encode(p, self._param_value(p)), p.param_type,
                   len(self._params), index)

    def _param_index(self, name: Any) -> int | None:
        text = name.decode("ascii", "replace") if isinstance(name, (bytes, bytearray)) else str(name)
        text = text.rstrip("\0")
        return next((i for i, p in enumerate(self._params) if p.name == text), None)

    def _on_PARAM_REQUEST_LIST(self, msg: Any) -> None:
        if self._for_us(msg):
            for i in range(len(self._params)):
                self._send_param(i)

    def _on_PARAM_REQUEST_READ(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        index = msg.param_index if 0 <= msg.param_index < len(self._params) else None
        if msg.param_index < 0:  # -1: by name (the spec's rule)
            index = self._param_index(msg.param_id)
        if index is None:
            self.stats.unknown_params += 1
            return
        self._send_param(index)

    def _on_PARAM_SET(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        index = self._param_index(msg.param_id)
        if index is None:
            self.stats.unknown_params += 1  # ArduPilot answers nothing to a name it does not have
            return
        p = self._params[index]
        problem = self._param_problem(p, self._decode(p, msg.param_value))
        if problem is None:
            setattr(self, p.attr, self._decode(p, msg.param_value) / p.scale)
            log.info("vehicle parameter %s = %s", p.name, self._param_value(p))
        else:
            self.stats.params_refused += 1
            self._text(problem)
        self._send_param(index)  # the value now in force, set or not (parameter protocol)

    @staticmethod
    def _param_problem(p: VehicleParam, value: float) -> str | None:
        if p.read_only:
            return f"Param write denied ({p.name})"
        if not math.isfinite(value) or not p.lo <= value <= p.hi:
            return f"{p.name}: {value:g} outside {p.lo:g}..{p.hi:g} {p.units}".rstrip()
        if p.choices is not None and int(value) not in p.choices:
            return f"{p.name}: {value:g} not implemented (only {', '.join(map(str, p.choices))})"
        return None

    # ------------------------------------------------------------------ mission protocol (no plan)
    def _on_MISSION_REQUEST_LIST(self, msg: Any) -> None:
        if self._for_us(msg):
            self._send("mission_count_send", msg.get_srcSystem(), msg.get_srcComponent(), 0,
                       getattr(msg, "mission_type", 0))

    def _on_MISSION_COUNT(self, msg: Any) -> None:
        """An upload: an empty one clears (accepted); the vehicle flies no missions, so others are refused."""
        if not self._for_us(msg):
            return
        ok = msg.count == 0
        if not ok:
            self._text("Mission upload refused: this vehicle flies no missions")
        self._send("mission_ack_send", msg.get_srcSystem(), msg.get_srcComponent(),
                   mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_UNSUPPORTED,
                   getattr(msg, "mission_type", 0))

    def _on_MISSION_CLEAR_ALL(self, msg: Any) -> None:
        if self._for_us(msg):
            self._send("mission_ack_send", msg.get_srcSystem(), msg.get_srcComponent(),
                       mavlink.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", 0))

    # ------------------------------------------------------------------ file transfer (no files)
    def _on_FILE_TRANSFER_PROTOCOL(self, msg: Any) -> None:
        """MAVLink FTP: the vehicle has no files, so every request gets a NAK (FileNotFound), which makes a
        ground station fall back at once (MAVProxy fetches parameters over FTP first, then the protocol)."""
        if msg.target_system not in (0, self.system_id):
            self.stats.not_for_us += 1
            return
        data = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", data)
        if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
            reply, size, err = _FTP_ACK, 0, b""
        else:
            reply, size, err = _FTP_NAK, 1, bytes([_FTP_ERR_FILE_NOT_FOUND])
        payload = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, size, opcode, 0, 0, 0) + err
        self._send("file_transfer_protocol_send", 0, msg.get_srcSystem(), msg.get_srcComponent(),
                   list(payload.ljust(251, b"\0")))

    # ------------------------------------------------------------------ capabilities and one-off messages
    def _request_message(self, msg: Any) -> None:
        """MAV_CMD_REQUEST_MESSAGE (param1 = message id), REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION,
        REQUEST_PROTOCOL_VERSION."""
        cmd = msg.command
        if cmd == mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)  # as ArduCopter (measured)
            return
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            msg_id = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:  # deprecated by REQUEST_MESSAGE; MAVProxy still asks
            msg_id = mavlink.MAVLINK_MSG_ID_HOME_POSITION
        else:
            msg_id = int(msg.param1) if math.isfinite(msg.param1) else -1
        sender = self._one_off_sender(msg_id)
        if sender is None:
            self._ack(msg, mavlink.MAV_RESULT_FAILED)  # ArduCopter's answer to an id it does not send
            return
        self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        sender()

    def _one_off_sender(self, msg_id: int) -> Callable[[], None] | None:
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._send_autopilot_version
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self._position_known():
            return self._send_home_position
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        if name not in self._rates or (name == "LOCAL_POSITION_NED" and not self.ready) \
                or (name == "GLOBAL_POSITION_INT" and not self._position_known()):
            return None  # not a message this vehicle sends, or no position yet (as in the stream)
        return getattr(self, "_send_" + name.lower())

    def _send_autopilot_version(self) -> None:
        uid2 = list(f"neo-flight-sim-{self.system_id:03d}".encode()[:18].ljust(18, b"\0"))
        self._send("autopilot_version_send", capabilities_for(self.autopilot), _SW_VERSION[self.autopilot], 0, 0, 0,
                   _CUSTOM_VERSION, [0] * 8, [0] * 8, 0, 0, 0, uid2)

    def _send_home_position(self) -> None:
        # LOCAL_POSITION_NED is relative to home, so home is the local origin
        self._send("home_position_send", int(self.home_lat * 1e7), int(self.home_lon * 1e7),
                   int(self.home_alt_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
