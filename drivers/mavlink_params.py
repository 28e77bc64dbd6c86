"""The link's parameter side: PARAM_SET / PARAM_REQUEST_READ verified by PARAM_VALUE, and the firmware's
own hold on our last setpoint, set short at connect.

Why: during an uplink blackout nothing we send arrives, and the autopilot keeps flying our last velocity
setpoint until its own timeout runs out. The stopping envelope (controllers/envelope.py) counts that time,
so the link makes the firmware's timeout the one the envelope counts (`link.guided_timeout_s`):

* ArduPilot: GUID_TIMEOUT, "Guided mode timeout after which vehicle will stop or return to level if no
  updates are received from caller" (velocity, acceleration, angle and rate targets), seconds, range
  0.1-5, default 3 (ArduCopter's parameter docs; 3.0 read from the shared SITL build).
* PX4: COM_OF_LOSS_T, "time-out for detecting offboard signal loss", seconds (default 1.0). Until it runs
  out PX4 keeps the last offboard setpoint; then it leaves OFFBOARD for the failsafe action
  (COM_OBL_RC_ACT, Position mode by default, which without RC descends and lands). Because that expiry
  is a failsafe and not a stop, the link asks for at least PX4_MIN_HOLD_S, and the envelope counts the
  value PX4 confirmed.

PARAM_SET is sent at connect (and again after a reconnect: SITL started with -w forgets it) from the I/O
loop, re-sent up to SET_TRIES times; the PARAM_VALUE echo confirms it. `arm()` refuses when the firmware
answered with another value, and warns when it never answered (a vehicle without the parameter protocol).
"""
from __future__ import annotations

import logging
import math
from typing import Any

from drivers.mavlink_modes import mavlink
from neo_flight.errors import CommandRejected, InvalidInputError

log = logging.getLogger("drivers.mavlink")

__all__ = ["ParamsMixin", "HOLD_PARAM", "HOLD_RANGE_S", "HOLD_SETPOINTS", "SET_TRIES", "SET_RETRY_S", "check_guided_timeout"]

#: The parameter holding the firmware's timeout on our last setpoint, per autopilot.
HOLD_PARAM = {"ardupilot": "GUID_TIMEOUT", "px4": "COM_OF_LOSS_T"}
#: PX4's offboard-loss timeout is kept at least this long: its expiry is a failsafe (mode change, then a
#: landing without RC), not a stop, so a short stall of the companion must not trigger it, s.
PX4_MIN_HOLD_S = 0.5
#: ArduPilot's documented range for GUID_TIMEOUT (the firmware constrains it to this when used), s.
HOLD_RANGE_S = (0.1, 5.0)
#: The link streams at least this many setpoints per firmware hold (its stream rate is raised to match).
HOLD_SETPOINTS = 3
#: PARAM_SET tries, and the wait for each PARAM_VALUE echo (autopilot seconds on the link's clock).
SET_TRIES = 3
SET_RETRY_S = 0.5
_SAME = 1e-3  # float32 round trip


class ParamsMixin:
    """Parameter side of `MavlinkLink` (state lives on the link; see its __init__)."""

    # ------------------------------------------------------------------ protocol
    def _on_PARAM_VALUE(self, msg: Any, now: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode("ascii", "replace")
        name = name.rstrip("\x00")
        self._param_gen += 1
        self._params[name] = (float(msg.param_value), self._param_gen)
        if name == self._hold_param and self._hold_state in ("pending", "silent"):
            self._hold_answer(float(msg.param_value))

    def _param_set_nowait(self, name: str, value: float) -> None:
        self._send("param_set_send", self.target_system, self.target_component, name.encode("ascii"),
                   float(value), mavlink.MAV_PARAM_TYPE_REAL32)

    def send_param(self, name: str, value: float) -> None:
        """PARAM_SET without waiting (the echo lands in `param`); for values that change often."""
        self._require()
        self._param_set_nowait(name, value)

    def param(self, name: str) -> float | None:
        """The latest PARAM_VALUE the autopilot sent for `name` (None: none yet)."""
        with self._lock:
            got = self._params.get(name)
        return None if got is None else got[0]

    def read_param(self, name: str, timeout: float = 2.0) -> float | None:
        """PARAM_REQUEST_READ of `name`: its value, or None when the autopilot did not answer in time."""
        self._require()
        with self._lock:
            gen0 = self._param_gen
        for _ in range(SET_TRIES):
            self._send("param_request_read_send", self.target_system, self.target_component,
                       name.encode("ascii"), -1)
            if self._wait_until(lambda: self._params.get(name, (0.0, -1))[1] > gen0, timeout / SET_TRIES):
                return self._params[name][0]
        return None

    def set_param(self, name: str, value: float, timeout: float = 2.0) -> float | None:
        """PARAM_SET of `name`; the value the autopilot echoed (PARAM_VALUE), or None when it never did."""
        self._require()
        with self._lock:
            gen0 = self._param_gen
        for _ in range(SET_TRIES):
            self._param_set_nowait(name, value)
            if self._wait_until(lambda: self._params.get(name, (0.0, -1))[1] > gen0, timeout / SET_TRIES):
                return self._params[name][0]
        return None

    # ------------------------------------------------------------------ the firmware's setpoint hold
    @property
    def setpoint_hold_s(self) -> float | None:
        """How long the autopilot flies our last setpoint when nothing more arrives, as it confirmed
        (GUID_TIMEOUT / COM_OF_LOSS_T); None until confirmed, or when the link does not manage it."""
        return self._hold_confirmed

    def _hold_begin(self, now: float) -> None:
        """Ask the firmware for our timeout (connect, and after a reconnect). Non-blocking."""
        want = self.guided_timeout_s
        name = HOLD_PARAM.get(self.autopilot)
        with self._lock:
            if want is None or name is None:
                self._hold_state = "off"
                return
            if self.autopilot == "px4":
                want = max(want, PX4_MIN_HOLD_S)
            self._hold_want = want
            self._hold_param = name
            self._hold_state = "pending"
            self._hold_confirmed = None
            self._hold_tries = 1
            self._hold_next = now + SET_RETRY_S
        self._param_set_nowait(name, want)

    def _hold_service(self, now: float) -> None:
        """From service(): re-send the PARAM_SET until it is echoed; after SET_TRIES give up and warn."""
        if self._hold_state != "pending" or now < self._hold_next:
            return
        if self._hold_tries < SET_TRIES:
            self._hold_tries += 1
            self._hold_next = now + SET_RETRY_S
            self._param_set_nowait(self._hold_param, self._hold_want)
            return
        self._hold_state = "silent"
        log.warning("the autopilot did not confirm %s = %.2f s (no PARAM_VALUE after %d tries): during an uplink "
                    "blackout it may fly the last setpoint for its own timeout, longer than the stopping "
                    "envelope counts. Set %s on the autopilot by hand, or check that it speaks the MAVLink "
                    "parameter protocol", self._hold_param, self._hold_want, SET_TRIES, self._hold_param)

    def _hold_answer(self, value: float) -> None:
        want = self._hold_want
        if math.isfinite(value) and abs(value - want) <= _SAME:
            self._hold_state = "confirmed"
            self._hold_confirmed = value
            log.info("autopilot %s = %.2f s confirmed: a blackout holds our last setpoint at most that long",
                     self._hold_param, value)
        else:
            self._hold_state = "mismatch"
            self._hold_confirmed = value if math.isfinite(value) else None
            log.error("the autopilot answered %s = %s, not the %.2f s asked for", self._hold_param, value, want)

    def _hold_check_before_arming(self) -> None:
        """Arming refuses a firmware that kept another timeout; waits for a pending answer first."""
        if self._hold_state == "pending":
            self._wait_until(lambda: self._hold_state != "pending", SET_RETRY_S * (SET_TRIES + 1))
        if self._hold_state == "mismatch":
            raise CommandRejected(
                f"arming refused by NeoFlight: the autopilot keeps {self._hold_param} = {self._hold_confirmed} s, "
                f"not the {self._hold_want:.2f} s asked for (link.guided_timeout_s), so an uplink blackout would fly the "
                "last setpoint longer than the stopping envelope counts. Set the parameter on the autopilot "
                "(or link.guided_timeout_s to a value it accepts) and connect again", None)


def check_guided_timeout(value: float | None) -> float | None:
    """`guided_timeout_s` validated: None (leave the firmware's own) or seconds in HOLD_RANGE_S."""
    if value is None:
        return None
    lo, hi = HOLD_RANGE_S
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise InvalidInputError(f"guided_timeout_s must be {lo}..{hi} s (ArduPilot's GUID_TIMEOUT range) or None, "
                                f"got {value!r}")
    return float(value)
