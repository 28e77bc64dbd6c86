"""The flight links' protocol timers: `link.mavlink` and `link.tello` (sections of `LinkConfig`).

These are the one place the links' defaults live: `MavlinkLink(url, **keywords)`, `TelloLink(...)` and their
`from_config` all start from these dataclasses and run the config's validator, so a keyword given in code is
checked by the same ranges as a YAML key.
"""
from __future__ import annotations

from dataclasses import dataclass

from neo_flight.config_fields import F

__all__ = ["MavlinkConfig", "TelloConfig"]


@dataclass(frozen=True)
class MavlinkConfig:
    """MAVLink link timers: command ACKs and retries, mode changes, arming, telemetry, reconnecting."""

    #: Rate asked of the autopilot for each telemetry message (SET_MESSAGE_INTERVAL), Hz.
    telemetry_hz: float = F(10.0, lo=0.0, lo_open=True)
    #: Wait this long for a COMMAND_ACK before sending the command again.
    command_timeout_s: float = F(1.0, lo=0.0, lo_open=True)
    command_retries: int = F(3, lo=0)
    #: A mode change not shown by the heartbeat within this long is re-asked, then reported.
    mode_timeout_s: float = F(3.0, lo=0.0, lo_open=True)
    #: Between arming attempts while the autopilot's pre-arm checks refuse.
    arm_retry_interval_s: float = F(1.0, lo=0.0, lo_open=True)
    #: PX4: zero setpoints streamed this long before asking for OFFBOARD (PX4 refuses it without a stream).
    px4_prestream_s: float = F(1.0, lo=0.0)
    #: After connecting, a mode that falls back by itself (ArduCopter SITL right after boot) is asked again.
    startup_grace_s: float = F(5.0, lo=0.0)
    #: Longest wait between reconnect attempts (the backoff doubles up to this).
    reconnect_backoff_max_s: float = F(5.0, lo=0.0, lo_open=True)


@dataclass(frozen=True)
class TelloConfig:
    """Tello SDK link timers (the link's command expiry, stream rate and state timeout are `link.*`)."""

    #: Local UDP port the commands leave from (0 = any free port).
    local_command_port: int = F(0, lo=0, hi=65535)
    #: Wait this long for the answer to a command.
    response_timeout_s: float = F(1.0, lo=0.0, lo_open=True)
    #: Re-sends of an idempotent command without an answer (others only when the state proves they failed).
    retries: int = F(3, lo=0)
    #: Send `command` after this long without any command (0 = never); below the Tello's 15 s auto-land.
    keepalive_s: float = F(5.0, lo=0.0, hi=15.0, hi_open=True,
                           doc="the Tello lands by itself after 15 s without a command")
    #: Keep-alives only while the mission called the link within this long: a hung mission lets it land.
    keepalive_window_s: float = F(10.0, lo=0.0)
    takeoff_timeout_s: float = F(20.0, lo=0.0, lo_open=True)
    land_timeout_s: float = F(20.0, lo=0.0, lo_open=True)
    #: How long the state may take to show that an unanswered take-off or move has started.
    evidence_s: float = F(2.5, lo=0.0, lo_open=True)
    #: A flying Tello whose motor timer stopped this long at zero height has landed by itself.
    motor_stop_s: float = F(2.5, lo=0.0, lo_open=True)
