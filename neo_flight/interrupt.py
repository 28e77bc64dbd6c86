"""The Ctrl-C rule, one for `sim` and `fly`, and the LAND every airborne exit sends.

- The first interrupt lands the way the mission lands: the supervisor's landing (cue, stop, wait for the VIP to
  be clear for at most `land_wait_max_s`, LAND).
- A second interrupt lands **now**: zero velocity (no horizontal motion at all), LAND sent at once, the cue
  "landing now", and a bounded wait (`LAND_CONFIRM_WAIT_S`) for telemetry showing LAND or the ground. This skips
  the wait for the VIP to be clear on purpose: it is safe because the drone moves towards no one.
- Any exit path taken while airborne (an exception, an interrupt, the end of a run) sends LAND before the process
  ends, except when a pilot override is in force or the autopilot's own failsafe has taken the vehicle: then it
  sends nothing and says so. Never RTL: its route ignores where the VIP is.
- What is reported (`ExitReport.describe`) is the vehicle's last known state, not what we hoped.

The functions take the mission duck-typed (link, clock, cue_sinks, dry_run, state, supervisor) so this module
imports only the standard library and `neo_flight.types`.
"""
from __future__ import annotations

import logging
import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator

from neo_flight.types import Cue, Telemetry, VelocityCommand

__all__ = ["ExitReport", "LAND_CONFIRM_WAIT_S", "LAND_NOW_CUE", "land_before_exit", "describe_vehicle", "airborne"]

log = logging.getLogger(__name__)

#: How long an exit waits for telemetry showing LAND (or the ground) after sending LAND, s. Long enough for a
#: mode change's acknowledgement and the next heartbeats (1 Hz on ArduPilot), short enough that a user who
#: pressed Ctrl-C twice gets their terminal back promptly.
LAND_CONFIRM_WAIT_S = 5.0
#: The mode names that mean "landing": ArduPilot LAND, PX4 AUTO.LAND, the Tello link's "land".
LAND_MODES = ("LAND", "AUTO.LAND")
LAND_NOW_CUE = "landing now"


@dataclass(frozen=True)
class ExitReport:
    """What the exit path did and the vehicle's last known state."""

    reason: str
    land_sent: bool
    #: True when telemetry after LAND showed a landing mode or the ground.
    confirmed: bool
    #: Why nothing was sent (pilot override, autopilot failsafe, on the ground, dry run), or a send failure.
    note: str
    telemetry: Telemetry | None

    def describe(self) -> str:
        state = describe_vehicle(self.telemetry)
        if self.land_sent:
            seen = "telemetry shows it landing" if self.confirmed else \
                f"no LAND mode seen within {LAND_CONFIRM_WAIT_S:g} s"
            return f"LAND sent ({self.reason}); {seen}; vehicle {state} when we exited"
        return f"{self.note}; vehicle {state} when we exited"


def airborne(tel: Telemetry | None) -> bool:
    """True unless telemetry says the vehicle is disarmed or on the ground (unknown counts as airborne)."""
    return tel is None or (bool(tel.armed) and not bool(tel.landed))


def describe_vehicle(tel: Telemetry | None) -> str:
    """'still airborne at 1.4 m in GUIDED', 'on the ground, disarmed', or 'state unknown (no telemetry)'."""
    if tel is None:
        return "state unknown (no telemetry)"
    link = "" if tel.link_ok else f", link silent {tel.heartbeat_age:.1f} s"
    if not tel.armed:
        return f"on the ground, disarmed{link}"
    if tel.landed:
        return f"on the ground, still armed (mode {tel.mode or '?'}){link}"
    alt = f"{tel.altitude:.1f} m" if tel.altitude == tel.altitude else "unknown height"
    return f"still airborne at {alt} in {tel.mode or 'unknown mode'}{link}"


def _telemetry(link: Any) -> Telemetry | None:
    try:
        return link.telemetry()
    except Exception as exc:  # noqa: BLE001 - the exit path reports what it can
        log.error("exit: no telemetry (%s)", exc)
        return None


def _not_ours(mission: Any, tel: Telemetry | None) -> str | None:
    """Why the vehicle is not ours to command (pilot override / autopilot failsafe), or None."""
    if tel is not None and tel.pilot_override:
        return (f"pilot override in force (mode {tel.mode or '?'}): a pilot or the autopilot's own failsafe has "
                f"the vehicle, so we sent nothing")
    if getattr(mission, "state", None) == "emergency":
        return "the mission had released the vehicle to a pilot or the autopilot's failsafe, so we sent nothing"
    return None


def _confirmed(tel: Telemetry | None) -> bool:
    return tel is not None and ((tel.mode or "").upper() in LAND_MODES or not tel.armed or bool(tel.landed))


@contextmanager
def _sigint_deferred(pressed: list[int]) -> Iterator[None]:
    """While LAND is being sent, a further Ctrl-C only cuts the confirmation wait short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)

    def _count(signum: int, frame: Any) -> None:
        pressed.append(signum)
        log.warning("Ctrl-C again: LAND is already sent; no longer waiting for confirmation")

    signal.signal(signal.SIGINT, _count)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _cue(mission: Any, text: str) -> None:
    cue = Cue(mission.clock.now(), text, "state", "warning")
    for sink in getattr(mission, "cue_sinks", ()):
        try:
            sink(cue)
        except Exception as exc:  # noqa: BLE001 - a cue must not stop the landing
            log.error("cue sink failed on %r: %s", text, exc)


def land_before_exit(mission: Any, reason: str, *, wait_s: float = LAND_CONFIRM_WAIT_S,
                     pump: Callable[[float], None] | None = None) -> ExitReport:
    """Land now if airborne and ours (see the module docstring); never raises, never moves horizontally.

    `pump(dt)` advances time while waiting for confirmation (the simulator's lockstep); default: clock.sleep.
    """
    link, clock = mission.link, mission.clock
    tel = _telemetry(link)
    if getattr(mission, "dry_run", False):
        return ExitReport(reason, False, False, "dry run: never armed, sent nothing", tel)
    if tel is not None and not airborne(tel):
        return ExitReport(reason, False, True, "no LAND needed", tel)
    other = _not_ours(mission, tel)
    if other:
        log.warning("exit (%s): %s", reason, other)
        return ExitReport(reason, False, False, other, tel)
    pressed: list[int] = []
    with _sigint_deferred(pressed):
        try:
            link.send_velocity(VelocityCommand.zero(clock.now(), f"land now: {reason}"))
        except Exception as exc:  # noqa: BLE001 - LAND matters more than the zero setpoint
            log.error("exit: zero velocity not sent (%s)", exc)
        try:
            link.land()
        except Exception as exc:  # noqa: BLE001
            log.error("exit: LAND failed (%s): the autopilot's own failsafe is the last line", exc)
            return ExitReport(reason, False, False, f"LAND could not be sent ({exc})", _telemetry(link) or tel)
        log.warning("exit (%s): LAND sent", reason)
        _cue(mission, LAND_NOW_CUE)
        step = pump or clock.sleep
        deadline = clock.now() + wait_s
        tel = _telemetry(link) or tel
        while not _confirmed(tel) and clock.now() < deadline and not pressed:
            step(0.1)
            tel = _telemetry(link) or tel
    return ExitReport(reason, True, _confirmed(tel), "", tel)
