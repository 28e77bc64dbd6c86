"""The simulated vehicle's own mode tables and signing key rule.

Built from pymavlink's mode maps (`mavutil.mode_mapping_acm`: ArduCopter's `Mode::Number`;
`mavutil.px4_map`: PX4's main/sub modes) and the MAVLink / PX4 definitions (HEARTBEAT custom_mode of PX4 is
main << 16 | sub << 24, `px4_custom_mode.h`), never from drivers/mavlink*.py, the code this vehicle tests.
"""
from __future__ import annotations

import hashlib
import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

__all__ = ["mavlink", "mavutil", "ARDUCOPTER_MODES", "PX4_MODES", "mode_name", "px4_canon", "signing_key"]

#: ArduCopter custom modes, name -> number (pymavlink's number -> name map, inverted).
ARDUCOPTER_MODES: dict[str, int] = {name: num for num, name in mavutil.mode_mapping_acm.items()}

#: PX4 names as QGroundControl / MAVSDK write them -> pymavlink's px4_map key.
_PX4_KEYS = {
    "MANUAL": "MANUAL", "STABILIZED": "STABILIZED", "ACRO": "ACRO", "ALTCTL": "ALTCTL", "POSCTL": "POSCTL",
    "AUTO.LOITER": "LOITER", "AUTO.MISSION": "MISSION", "AUTO.RTL": "RTL", "AUTO.LAND": "LAND",
    "AUTO.TAKEOFF": "TAKEOFF", "AUTO.FOLLOW_TARGET": "FOLLOWME", "OFFBOARD": "OFFBOARD",
}
#: PX4 custom modes, name -> HEARTBEAT custom_mode.
PX4_MODES: dict[str, int] = {
    name: (mavutil.px4_map[key][1] << 16) | (mavutil.px4_map[key][2] << 24) for name, key in _PX4_KEYS.items()
}
_PX4_ALIASES = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
                "POSITION": "POSCTL", "TAKEOFF": "AUTO.TAKEOFF", "MISSION": "AUTO.MISSION"}


def px4_canon(name: str) -> str:
    """PX4 mode name with the usual aliases resolved (HOLD -> AUTO.LOITER, POSITION -> POSCTL)."""
    key = str(name).strip().upper()
    return _PX4_ALIASES.get(key, key)


def mode_name(autopilot: str, custom_mode: int) -> str:
    """The name of a HEARTBEAT custom_mode for this flavour (unknown numbers spelled out)."""
    table = PX4_MODES if autopilot == "px4" else ARDUCOPTER_MODES
    for name, num in table.items():
        if num == custom_mode:
            return name
    if autopilot == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, num in table.items():  # non-AUTO main modes ignore the sub mode
            if main != 4 and (num >> 16) & 0xFF == main:
                return name
        return f"PX4_{main}_{sub}"
    return f"MODE_{custom_mode}"


def signing_key(key: str | bytes) -> bytes:
    """32-byte MAVLink 2 secret: bytes as given, 64 hex digits decoded, else SHA-256 of a passphrase (MAVProxy)."""
    if isinstance(key, (bytes, bytearray)):
        if len(key) != 32:
            raise ValueError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        return bytes(key)
    text = str(key)
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("empty MAVLink signing key: give 64 hex digits or a passphrase")
    return hashlib.sha256(text.encode()).digest()
