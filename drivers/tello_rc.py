"""The Tello's `rc a b c d` sticks <-> body velocity (see drivers/tello.py's docstring for the mapping).

`RcScale` holds the speed a full stick gives; the defaults are the SDK's speed ceiling (`speed x`: 10-100 cm/s,
Tello SDK 2.0 User Guide) and 100 deg/s of yaw.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from neo_flight.errors import InvalidInputError
from neo_flight.types import VelocityCommand

__all__ = ["RcScale", "velocity_to_rc", "rc_to_velocity"]


@dataclass(frozen=True)
class RcScale:
    """What a full stick (rc +-100) means, in SI units."""

    horizontal_m_s: float = 1.0
    vertical_m_s: float = 1.0
    yaw_rate_rad_s: float = math.radians(100.0)

    def __post_init__(self) -> None:
        for name in ("horizontal_m_s", "vertical_m_s", "yaw_rate_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"RcScale.{name} must be a positive number, got {v!r}")


def _stick(value: float, full_scale: float) -> int:
    return int(max(-100, min(100, round(100.0 * value / full_scale))))


def velocity_to_rc(cmd: VelocityCommand, scale: RcScale | None = None) -> tuple[int, int, int, int]:
    """Body FRD velocity and yaw rate -> the `rc a b c d` sticks, clamped to -100..100."""
    s = scale or RcScale()
    return (
        _stick(cmd.vy, s.horizontal_m_s),
        _stick(cmd.vx, s.horizontal_m_s),
        _stick(-cmd.vz, s.vertical_m_s),
        _stick(cmd.yaw_rate, s.yaw_rate_rad_s),
    )


def rc_to_velocity(a: int, b: int, c: int, d: int, scale: RcScale | None = None) -> tuple[float, float, float, float]:
    """The `rc` sticks -> body FRD (vx, vy, vz) m/s and yaw rate rad/s (the inverse of `velocity_to_rc`)."""
    s = scale or RcScale()
    clamp = lambda v: max(-100, min(100, int(v)))  # noqa: E731
    return (
        clamp(b) / 100.0 * s.horizontal_m_s,
        clamp(a) / 100.0 * s.horizontal_m_s,
        -clamp(c) / 100.0 * s.vertical_m_s,
        clamp(d) / 100.0 * s.yaw_rate_rad_s,
    )
