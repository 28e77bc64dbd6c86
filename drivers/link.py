"""The `FlightLink` protocol every flight link implements (MAVLink, Tello)."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

from neo_flight.errors import CommandRejected, LinkError, LinkTimeout, NotConnected
from neo_flight.types import Telemetry, VelocityCommand

__all__ = ["FlightLink", "LinkError", "LinkTimeout", "CommandRejected", "NotConnected", "SEVERITIES"]

#: MAVLink STATUSTEXT severities by name (MAV_SEVERITY).
SEVERITIES = {
    "emergency": 0,
    "alert": 1,
    "critical": 2,
    "error": 3,
    "warning": 4,
    "notice": 5,
    "info": 6,
    "debug": 7,
}


@runtime_checkable
class FlightLink(Protocol):
    """A vehicle we can fly. Velocity commands are body FRD, m/s and rad/s, and expire."""

    def connect(self, timeout: float = 30.0) -> None: ...

    def arm(self, timeout: float = 60.0) -> None: ...

    def disarm(self) -> None: ...

    def takeoff(self, altitude_m: float) -> None: ...

    def send_velocity(self, cmd: VelocityCommand) -> None: ...

    def hold(self) -> None: ...

    def land(self) -> None: ...

    def rtl(self) -> None: ...

    def send_text(self, text: str, severity: str = "info") -> None: ...

    def telemetry(self) -> Telemetry: ...

    def close(self) -> None: ...

    def __enter__(self) -> "FlightLink": ...

    def __exit__(self, *exc: object) -> None: ...
