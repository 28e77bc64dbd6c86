"""What differs between ArduPilot and PX4, behind one small interface the link's command and stream sides call.

Modelled on MAVSDK's split: *action* (arm, take-off, hold, land/return: `prepare_arm`, `takeoff`, `hold`,
`release_stream`) and *offboard* (the velocity setpoint stream: `on_setpoint`, `on_expired`, `stream_done`,
`enter_velocity_mode`); telemetry is the same for both (drivers/mavlink_telemetry.py).

- ArduPilot (ArduCopter GUIDED): velocity setpoints work in GUIDED whenever they arrive; a stale stream just
  stops (one zero setpoint), and the firmware's GUID_TIMEOUT stops the vehicle if we fall silent. Take-off is
  NAV_TAKEOFF in GUIDED, altitude above home.
- PX4 (OFFBOARD): OFFBOARD is refused unless setpoints already flow, and PX4 leaves it (failsafe) when they
  stop, so the link streams zero setpoints before asking for it, after the mission's last command until Hold
  (AUTO.LOITER) shows, and before a land/return mode switch. Take-off is AUTO.TAKEOFF via NAV_TAKEOFF, whose
  altitude PX4 reads as AMSL.

The behaviours hold no state: the link's fields (see MavlinkLink.__init__) are the state, under its lock.
"""
from __future__ import annotations

import logging
import math
from typing import Any

from drivers.mavlink_modes import ROLES, mavlink
from neo_flight.errors import CommandRejected, LinkTimeout
from neo_flight.types import VelocityCommand

__all__ = ["Autopilot", "ArduPilot", "Px4", "AUTOPILOTS", "ZERO_STREAM_S"]

log = logging.getLogger("drivers.mavlink")

#: PX4: zero setpoints keep flowing this long after a hold/land/return request, until the new mode shows.
ZERO_STREAM_S = 2.0
#: PX4: ask for OFFBOARD this long after setpoints started flowing (it needs a stream to accept it).
OFFBOARD_AFTER_S = 0.3


class Autopilot:
    """The per-autopilot part of `MavlinkLink`; `link` is the link whose state the methods read and set."""

    name = ""

    @property
    def roles(self) -> dict[str, str]:
        """Mode names by role: velocity, hold, land, rtl, takeoff (drivers/mavlink_modes.ROLES)."""
        return ROLES[self.name]

    # ------------------------------------------------------------------ action
    def prepare_arm(self, link: Any, first: bool) -> None:
        """Before asking for the velocity mode and arming (`first`: the first try of this arm() call)."""

    def takeoff(self, link: Any, altitude_m: float) -> None:
        raise NotImplementedError

    def hold(self, link: Any, now: float) -> None:
        raise NotImplementedError

    def release_stream(self, link: Any, now: float) -> None:
        """Before a land/return mode switch: end our setpoint stream the way this autopilot needs."""
        raise NotImplementedError

    # ------------------------------------------------------------------ offboard
    def on_setpoint(self, link: Any, now: float) -> None:
        """A fresh mission setpoint was just accepted for streaming (lock held)."""

    def on_expired(self, link: Any, now: float) -> None:
        """The mission stopped refreshing: the zero setpoint is about to be sent (lock held)."""
        link._stream_cmd = None

    def stream_done(self, link: Any) -> bool:
        """True when the streamed command may stop now (lock held)."""
        return False

    def enter_velocity_mode(self, link: Any, now: float) -> None:
        """Once setpoints flow: switch to the velocity mode where this autopilot needs us to (lock held)."""


class ArduPilot(Autopilot):
    """ArduCopter: GUIDED velocity, NAV_TAKEOFF above home, hold by a zero setpoint (or BRAKE)."""

    name = "ardupilot"

    def takeoff(self, link: Any, altitude_m: float) -> None:
        if link._mode != "GUIDED":
            link.set_mode("GUIDED")
        retries0 = link.stats.command_retries
        try:
            link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)
        except CommandRejected:
            # A retry after a lost ACK is refused because the first one worked: trust the telemetry.
            if link.stats.command_retries == retries0 or not link._wait_until(link._leaving_ground, 1.0):
                raise

    def hold(self, link: Any, now: float) -> None:
        with link._lock:
            link._stream_cmd = None
        if link._mode == "GUIDED":
            link._send_setpoint(VelocityCommand.zero(t=now))
        else:
            link.set_mode("BRAKE" if not link._landed() else "GUIDED")

    def release_stream(self, link: Any, now: float) -> None:
        with link._lock:
            link._px4_offboard_wanted_at = None
            link._stream_cmd = None
        if link._mode == "GUIDED":
            link._send_setpoint(VelocityCommand.zero(t=now))  # stop before the mode switch


class Px4(Autopilot):
    """PX4: OFFBOARD velocity with a zero stream around it, AUTO.TAKEOFF at AMSL, Hold = AUTO.LOITER."""

    name = "px4"

    def prepare_arm(self, link: Any, first: bool) -> None:
        link._prestream(link.px4_prestream_s if first else 0.0)

    def takeoff(self, link: Any, altitude_m: float) -> None:
        # PX4 reads a COMMAND_LONG take-off altitude (param7) as AMSL, not above home.
        if link._home_amsl is None and not link._wait_until(lambda: link._home_amsl is not None, 1.0):
            raise LinkTimeout("PX4 take-off needs the home altitude (AMSL) from GLOBAL_POSITION_INT, "
                              "none received: wait for the position estimate and try again")
        with link._lock:
            link._requested = {"AUTO.TAKEOFF", "AUTO.LOITER", link._mode}
        link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                     link._home_amsl + altitude_m)
        with link._lock:
            link._stream_cmd = None  # only now: a refused take-off must not leave OFFBOARD without setpoints

    def hold(self, link: Any, now: float) -> None:
        with link._lock:
            link._px4_offboard_wanted_at = None
            link._stream_cmd = VelocityCommand.zero(t=now, reason="expired")
            link._stream_expires = now + ZERO_STREAM_S
        link.set_mode("AUTO.LOITER")
        with link._lock:
            link._stream_cmd = None

    def release_stream(self, link: Any, now: float) -> None:
        with link._lock:
            link._px4_offboard_wanted_at = None
            if link._stream_cmd is not None:
                link._stream_cmd = VelocityCommand.zero(t=now, reason="expired")
                link._stream_expires = now + ZERO_STREAM_S
            else:
                link._stream_cmd = None

    def on_setpoint(self, link: Any, now: float) -> None:
        if link._mode != "OFFBOARD" and link._px4_offboard_wanted_at is None:
            link._px4_offboard_wanted_at = now + OFFBOARD_AFTER_S

    def on_expired(self, link: Any, now: float) -> None:
        if link._mode != "OFFBOARD":
            link._stream_cmd = None
            return
        # PX4 must not lose its OFFBOARD stream by accident: stream zero until Hold shows.
        link._stream_cmd = VelocityCommand.zero(t=now, reason="expired")
        link._stream_expires = now + ZERO_STREAM_S
        link._px4_offboard_wanted_at = None
        link._request_mode_nowait("AUTO.LOITER")

    def stream_done(self, link: Any) -> bool:
        cmd = link._stream_cmd
        return link._mode == "AUTO.LOITER" and cmd is not None and cmd.reason == "expired"

    def enter_velocity_mode(self, link: Any, now: float) -> None:
        """Switch from a hold we own to OFFBOARD (asked at most once a second)."""
        if link._mode == "OFFBOARD" or link._override:
            return
        if link._px4_offboard_wanted_at is None or now < link._px4_offboard_wanted_at:
            return
        if now - link._px4_offboard_last_ask >= 1.0:
            link._px4_offboard_last_ask = now
            link._request_mode_nowait("OFFBOARD")


#: The behaviour of each autopilot the link speaks to, by `MavlinkLink.autopilot`.
AUTOPILOTS: dict[str, Autopilot] = {"ardupilot": ArduPilot(), "px4": Px4()}
