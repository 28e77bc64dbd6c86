"""The Tello's flight commands: take-off (with lost-answer evidence), climb, hold, land, RTL, emergency.

A non-idempotent command (`takeoff`, `up`/`down`) is re-sent only while the state shows the first never took
effect; a lost answer to `land` is replaced by the state's evidence (zero height, motor timer stopped).
"""
from __future__ import annotations

import logging
import math

from drivers.tello_sdk import is_refusal
from neo_flight.errors import CommandRejected, InvalidInputError, LinkError, LinkTimeout

__all__ = ["FlightMixin"]

log = logging.getLogger("drivers.tello")


class FlightMixin:
    """Flight side of `TelloLink` (state lives on the link; see its __init__)."""

    def arm(self, timeout: float = 60.0) -> None:
        """A Tello has no separate arming: check the link and battery; `takeoff` starts the motors."""
        self._require_connected()
        tel = self.telemetry()
        if not tel.link_ok:
            raise LinkTimeout("no Tello state for too long; cannot arm a silent vehicle")
        if math.isfinite(tel.battery) and tel.battery < 10:
            raise CommandRejected(f"Tello battery at {tel.battery:.0f} %: charge it before flying")

    def disarm(self) -> None:
        """On the ground nothing to do (the motors are off); in the air refused: use `land()`."""
        self._require_connected()
        if self._flying:
            raise CommandRejected("refusing to stop the motors in flight: call land() (emergency() cuts them)")

    def emergency(self) -> None:
        """Cut the motors at once (the drone falls). No answer comes."""
        self._require_connected()
        for _ in range(3):  # unanswered: send it more than once against loss
            self._send_raw("emergency")
        with self._lock:
            self._flying = False
            self._cmd = None
            self._mode = "emergency"

    def _evidence_of_motion(self, since_seq: int, motor_time0: int | None) -> bool:
        with self._lock:
            st = self._state
            if st is None or self._state_seq <= since_seq:
                return False
            return st.height > 0.1 or abs(st.velocity[2]) > 0.05 or st.motor_time_s != motor_time0

    def takeoff(self, altitude_m: float) -> None:
        """`takeoff`, then `up`/`down` to `altitude_m` when it differs from where the Tello stopped by > 0.2 m."""
        self._require_connected()
        alt = float(altitude_m)
        if not math.isfinite(alt) or alt <= 0:
            raise InvalidInputError(f"take-off altitude must be a positive number of metres, got {altitude_m!r}")
        self._last_mission_t = self._clock.now()
        with self._lock:
            seq0 = self._state_seq
            mt0 = self._state.motor_time_s if self._state else None
            self._mode = "takeoff"
            self._cmd = None
        tries = 1 + self.retries
        reply: str | None = None
        for attempt in range(tries):
            with self._cmd_lock:
                reply = self._exchange("takeoff", self.evidence_s)
            if reply is not None and not is_refusal("takeoff", reply):
                break
            if self._evidence_of_motion(seq0, mt0):
                reply = self._wait_for_answer_or_height(alt)
                break
            if reply is not None and attempt == tries - 1:
                self._mode = "landed"
                raise CommandRejected(f"the Tello refused 'takeoff': {reply!r}")
            self.stats["retries"] += 1
            log.warning("tello: takeoff not started (%s); sending it again", reply or "no answer")
        else:
            self._mode = "landed"
            raise LinkTimeout("the Tello neither answered 'takeoff' nor started its motors")
        with self._lock:
            self._flying = True
            self._mode = "hold"
            self._motor_time_changed_t = self._clock.now()
        height = self.telemetry().altitude
        delta_cm = int(round((alt - height) * 100))
        if abs(delta_cm) >= 20:
            self._climb(min(500, abs(delta_cm)) * (1 if delta_cm > 0 else -1))

    def _climb(self, delta_cm: int) -> None:
        """`up`/`down` (not idempotent): re-sent only while the state shows the height has not moved."""
        move = f"up {delta_cm}" if delta_cm > 0 else f"down {-delta_cm}"
        h0 = self.telemetry().altitude
        target = h0 + delta_cm / 100.0
        budget = abs(delta_cm) / 100.0 / 0.2 + 5.0  # generous: a Tello climbs at >= 0.2 m/s
        for attempt in range(1 + self.retries):
            with self._cmd_lock:
                reply = self._exchange(move, self.evidence_s)
            if reply is not None and not is_refusal(move, reply):
                return
            if reply is not None and attempt == self.retries:
                raise CommandRejected(f"the Tello refused {move!r}: {reply!r}")
            st = self.state
            sign = 1.0 if delta_cm > 0 else -1.0
            # Evidence counts only in the commanded direction (vgz is + down): a vehicle still settling
            # after its take-off must not pass for one executing the move.
            if st is not None and (sign * (st.height - h0) > 0.05 or -sign * st.velocity[2] > 0.05):
                # It is moving: the answer was lost (or is still to come); wait for the height.
                deadline = self._clock.now() + budget
                while self._clock.now() < deadline:
                    st = self.state
                    if st is not None and abs(st.height - target) < 0.1 and abs(st.velocity[2]) < 0.05:
                        return
                    self._clock.sleep(0.05)
                raise LinkTimeout(f"the Tello did not reach {target:.2f} m after {move!r}")
            self.stats["retries"] += 1
        raise LinkTimeout(f"the Tello neither answered {move!r} nor moved")

    def _wait_for_answer_or_height(self, alt: float) -> str:
        """Takeoff started but its answer was lost: wait until the climb ends."""
        deadline = self._clock.now() + self.takeoff_timeout
        while self._clock.now() < deadline:
            with self._lock:
                st = self._state
            if st is not None and st.height > 0.3 and abs(st.velocity[2]) < 0.05:
                return "ok"
            self._clock.sleep(0.05)
        raise LinkTimeout(f"the Tello's take-off did not end within {self.takeoff_timeout:.0f} s")


    def hold(self) -> None:
        """Stop and hover: `rc 0 0 0 0` now, then `stop` (answered; hovers at any time in SDK 2.0)."""
        self._require_connected()
        with self._lock:
            self._cmd = None
            self._zeros_to_send = 3
            self._last_mission_t = self._clock.now()
            if self._flying:
                self._mode = "hold"
        self._stream_once(self._clock.now())
        if self._flying:
            try:
                self.send_command("stop")
            except LinkError as exc:  # rc 0 already stops it; an old firmware may not know `stop`
                log.warning("tello: 'stop' failed (%s); hovering on rc 0 0 0 0", exc)

    def land(self) -> None:
        """Land where it is (answered when it touches down)."""
        self._require_connected()
        with self._lock:
            self._cmd = None
            self._zeros_to_send = 3
            self._mode = "land"
        self._stream_once(self._clock.now())
        try:
            self.send_command("land", timeout=self.land_timeout / (1 + self.retries))
        except LinkError:
            # The answer may be what was lost: a Tello at zero height with its motor timer stopped has landed.
            if not self._wait_landed(2.0 + self.evidence_s):
                raise
        with self._lock:
            self._flying = False
            self._mode = "landed"

    def _wait_landed(self, seconds: float) -> bool:
        deadline = self._clock.now() + seconds
        while self._clock.now() < deadline:
            with self._lock:
                st, changed = self._state, self._motor_time_changed_t
            now = self._clock.now()
            if st is not None and st.height <= 0.1 and changed is not None and now - changed > min(1.5, self.motor_stop_s):
                return True
            self._clock.sleep(0.05)
        return False

    def rtl(self) -> None:
        """A Tello cannot return home (no GPS): it lands where it is."""
        log.warning("tello: no return-to-launch on a Tello; landing in place")
        self._last_text = "RTL asked: a Tello lands in place"
        self.land()

    def send_text(self, text: str, severity: str = "info") -> None:
        """A Tello has no ground-station text channel: the text is logged."""
        level = {"emergency": logging.CRITICAL, "alert": logging.CRITICAL, "critical": logging.CRITICAL,
                 "error": logging.ERROR, "warning": logging.WARNING}.get(severity, logging.INFO)
        log.log(level, "tello text (%s): %s", severity, text)
