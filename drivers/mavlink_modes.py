"""MAVLink mode tables, type masks and small encoders shared by the link (ArduCopter and PX4).

ArduCopter numbers: ArduPilot's `Copter::Mode::Number` (pymavlink `mavutil.mode_mapping_acm`); PX4:
`px4_custom_mode.h` (main << 16 | sub << 24).
"""
from __future__ import annotations

import hashlib
import os

os.environ.setdefault("MAVLINK20", "1")  # must be set before pymavlink picks its dialect
from pymavlink import mavutil  # noqa: E402

from neo_flight.errors import InvalidInputError  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

__all__ = ["mavlink", "mavutil", "ARDUCOPTER_MODES", "PX4_MODES", "VELOCITY_TYPE_MASK", "POSITION_TYPE_MASK",
           "ROLES", "FOLLOW_UPS", "RESULT_NAMES", "STREAMED", "encode_mode", "decode_mode", "signing_key_bytes",
           "command_name"]

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity + yaw rate, ignore position, accel, yaw.
VELOCITY_TYPE_MASK = 0x05C7
#: type_mask: use position only (ignore velocity, accel, yaw, yaw rate).
POSITION_TYPE_MASK = 0x0DF8

#: ArduCopter custom modes (HEARTBEAT custom_mode).
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16,
    "BRAKE": 17, "THROW": 18, "SMART_RTL": 21,
}
#: PX4 modes as (main_mode, sub_mode); custom_mode = main << 16 | sub << 24.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "AUTO.FOLLOW_TARGET": (4, 8), "AUTO.PRECLAND": (4, 9), "ACRO": (5, 0),
    "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
_PX4_ALIASES = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
                "POSITION": "POSCTL", "TAKEOFF": "AUTO.TAKEOFF", "MISSION": "AUTO.MISSION"}
#: What each role maps to per autopilot: the velocity mode, hold, land, return.
ROLES = {
    "ardupilot": {"velocity": "GUIDED", "hold": "GUIDED", "land": "LAND", "rtl": "RTL", "takeoff": "GUIDED"},
    "px4": {"velocity": "OFFBOARD", "hold": "AUTO.LOITER", "land": "AUTO.LAND", "rtl": "AUTO.RTL",
            "takeoff": "AUTO.TAKEOFF"},
}
#: Modes the autopilot moves to by itself after one we asked for (not a pilot override).
FOLLOW_UPS = {
    "AUTO.TAKEOFF": {"AUTO.LOITER"},
    "AUTO.RTL": {"AUTO.LAND", "AUTO.LOITER"},
    "AUTO.LAND": {"AUTO.LOITER"},
}
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                 5: "IN_PROGRESS", 6: "CANCELLED"}
#: Telemetry messages requested by SET_MESSAGE_INTERVAL.
STREAMED = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS",
             "EXTENDED_SYS_STATE")


def encode_mode(autopilot: str, name: str) -> tuple[str, int, int, int]:
    """(canonical name, DO_SET_MODE param2, param3, HEARTBEAT custom_mode) for a mode name."""
    key = str(name).strip().upper()
    if autopilot == "px4":
        key = _PX4_ALIASES.get(key, key)
        if key not in PX4_MODES:
            raise InvalidInputError(f"unknown PX4 mode {name!r}; known: {', '.join(sorted(PX4_MODES))}")
        main, sub = PX4_MODES[key]
        return key, main, sub, (main << 16) | (sub << 24)
    if key not in ARDUCOPTER_MODES:
        raise InvalidInputError(f"unknown ArduCopter mode {name!r}; known: {', '.join(ARDUCOPTER_MODES)}")
    num = ARDUCOPTER_MODES[key]
    return key, num, 0, num


def decode_mode(autopilot: str, custom_mode: int) -> str:
    """Mode name of a HEARTBEAT custom_mode."""
    if autopilot == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (m != 4 and s == 0)):
                return name
        return f"PX4_{main}_{sub}"
    for name, num in ARDUCOPTER_MODES.items():
        if num == custom_mode:
            return name
    return f"MODE_{custom_mode}"


def signing_key_bytes(key: str | bytes) -> bytes:
    """A 32-byte signing key: bytes as is, 64 hex digits decoded, else SHA-256 of a passphrase (as MAVProxy)."""
    if isinstance(key, (bytes, bytearray)):
        if len(key) != 32:
            raise InvalidInputError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        return bytes(key)
    text = str(key)
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise InvalidInputError("empty MAVLink signing key: give 64 hex digits or a passphrase")
    return hashlib.sha256(text.encode()).digest()



def command_name(command: int) -> str:
    entry = mavlink.enums.get("MAV_CMD", {}).get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"
