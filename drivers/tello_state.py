"""The Tello SDK 2.0 state packet: lenient parsing, formatting, and the range check that drops absurd values.

A state packet is `key:value;` pairs ending in CRLF (Tello SDK 2.0 User Guide, Ryze, V1.0 2018.11, "Tello State").
`parse_state` reads what the drone (and misprinted documents) send; `state_problems` names every field outside
what a Tello can report, with the ranges below. The link drops (and counts) a packet with any such field.

Where each range comes from:
- bat 0-100 %: the SDK's `battery?` answers "x: 0-100".
- vgx/vgy/vgz (dm/s): the SDK's speed ceiling is `speed x` 10-100 cm/s (1 m/s); with a margin up to the Tello's
  own top speed in its fast mode, 8 m/s (Tello User Manual, "Flight Modes"): |v| <= 80 dm/s.
- h (cm above take-off): up to the Tello's 30 m height limit (Tello User Manual specifications), down to -5 m
  (a take-off point above the floor it flies to): -500..3000.
- tof (cm): the SDK's `tof?` answers "x: 30-1000"; a Tello on the ground reports 10, and firmware reports 6553
  for "no reading": 0..6553 accepted, values above 1000 mean "no reading" (not an error).
- pitch/roll/yaw: attitude in degrees, within +-180.
- time (s of motor time), templ/temph (deg C), baro (m), agx/agy/agz (0.001 g), EDU mission-pad fields: bounds
  far beyond any real reading (a day of motor time, -40..150 deg C, -500..9000 m, +-16 g, +-10 m) so that only
  nonsense fails.
"""
from __future__ import annotations

import math
from typing import Mapping

__all__ = ["parse_state", "format_state", "state_problems", "STATE_INT_KEYS", "STATE_FLOAT_KEYS",
           "STATE_SPEED_UNIT_M_S", "STATE_RANGES", "TOF_NO_READING_CM"]

#: vgx/vgy/vgz are in decimetres per second.
STATE_SPEED_UNIT_M_S = 0.1
#: State fields holding integers (EDU mission-pad fields first), and those holding decimals.
STATE_INT_KEYS = ("mid", "x", "y", "z", "pitch", "roll", "yaw", "vgx", "vgy", "vgz",
                  "templ", "temph", "tof", "h", "bat", "time")
STATE_FLOAT_KEYS = ("baro", "agx", "agy", "agz")
_KNOWN_KEYS = frozenset(STATE_INT_KEYS + STATE_FLOAT_KEYS + ("mpry",))
#: Inclusive (lo, hi) of every field a Tello sends, in the packet's own units (see the module docstring).
STATE_RANGES: dict[str, tuple[float, float]] = {
    "bat": (0, 100),
    "vgx": (-80, 80), "vgy": (-80, 80), "vgz": (-80, 80),
    "h": (-500, 3000),
    "tof": (0, 6553),
    "pitch": (-180, 180), "roll": (-180, 180), "yaw": (-180, 180),
    "time": (0, 86400),
    "templ": (-40, 150), "temph": (-40, 150),
    "baro": (-500, 9000),
    "agx": (-16000, 16000), "agy": (-16000, 16000), "agz": (-16000, 16000),
    "mid": (-2, 8), "x": (-1000, 1000), "y": (-1000, 1000), "z": (-1000, 1000),
}
#: ToF readings above the SDK's 30-1000 cm range mean "nothing in range".
TOF_NO_READING_CM = 1000


def state_problems(fields: Mapping[str, object]) -> list[str]:
    """Every field of a parsed packet outside `STATE_RANGES` (empty when the packet is plausible)."""
    out = []
    for key, (lo, hi) in STATE_RANGES.items():
        v = fields.get(key)
        if isinstance(v, (int, float)) and not lo <= v <= hi:
            out.append(f"{key}:{v} outside {lo:g}..{hi:g}")
    mpry = fields.get("mpry")
    if isinstance(mpry, tuple) and any(not -180 <= a <= 180 for a in mpry):
        out.append(f"mpry:{mpry} outside -180..180")
    return out


def parse_state(text: str | bytes) -> tuple[dict[str, object], int]:
    """Parse one state packet leniently -> (fields, number of unreadable pairs).

    Accepts `key:value;` pairs with or without spaces, a missing colon before a value (`vgy0`),
    `mpry:a,b,c` triples and a trailing CRLF. Unknown keys are kept as strings.
    """
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("ascii")
        except UnicodeDecodeError:
            return {}, 1
    fields: dict[str, object] = {}
    bad = 0
    for raw in text.replace("\r", ";").replace("\n", ";").split(";"):
        pair = raw.strip()
        if not pair:
            continue
        if ":" in pair:
            key, _, value = pair.partition(":")
        else:
            # Documents print "vgy%d" without a colon: split the known key off the number.
            key = pair.rstrip("-+.0123456789")
            value = pair[len(key):]
        key, value = key.strip(), value.strip()
        if not key or not value:
            bad += 1
            continue
        try:
            if key in STATE_INT_KEYS:
                fields[key] = int(round(_finite(value)))
            elif key in STATE_FLOAT_KEYS:
                fields[key] = _finite(value)
            elif key == "mpry":
                parts = [int(round(_finite(p))) for p in value.split(",")]
                if len(parts) != 3:
                    raise ValueError(value)
                fields[key] = tuple(parts)
            elif key.isidentifier() and value.isprintable():
                fields[key] = value
            else:
                raise ValueError(value)
        except ValueError:
            bad += 1
    return fields, bad


def _finite(text: str) -> float:
    """A state value as a finite float; ValueError for text that is not one (nan, inf, garbage)."""
    f = float(text)
    if not math.isfinite(f):
        raise ValueError(text)
    return f


def format_state(fields: Mapping[str, object]) -> str:
    """A state packet as a Tello sends it: `key:value;` pairs, then CRLF."""
    out = []
    for key, value in fields.items():
        if isinstance(value, tuple):
            value = ",".join(str(int(v)) for v in value)
        elif isinstance(value, float):
            value = f"{value:.2f}"
        out.append(f"{key}:{value};")
    return "".join(out) + "\r\n"
