"""Drivers: the flight links (MAVLink autopilots, the Tello SDK) behind `drivers.link.FlightLink`, and the
camera sources.

The links load on first use (PEP 562 `__getattr__`): `from drivers import TelloLink` never imports pymavlink,
and `import drivers.camera` imports neither link.
"""
from __future__ import annotations

from neo_flight.lazy_face import lazy_face

__all__ = ["MavlinkLink", "TelloLink", "FlightLink"]

#: Public name -> the module defining it.
_FACE = {
    "MavlinkLink": "drivers.mavlink",
    "TelloLink": "drivers.tello",
    "FlightLink": "drivers.link",
}


__getattr__, __dir__ = lazy_face(__name__, _FACE, globals())
