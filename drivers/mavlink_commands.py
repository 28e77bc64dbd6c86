"""The link's command side: COMMAND_LONG with acks, modes, arming, take-off, hold, land, RTL, text."""
from __future__ import annotations

import logging
import math

from drivers.link import SEVERITIES
from drivers.mavlink_modes import (FOLLOW_UPS, RESULT_NAMES, STREAMED, command_name, encode_mode,
                                   mavlink)
from neo_flight.errors import CommandRejected, InvalidInputError, LinkTimeout
from neo_flight.types import VelocityCommand

log = logging.getLogger("drivers.mavlink")


class CommandsMixin:
    """Command side of `MavlinkLink` (state lives on the link; see its __init__)."""

    def _init_modes(self) -> None:
        """Mode bookkeeping: what we asked for, pilot override, start-up re-asks (called by the link's __init__)."""
        self._requested: set[str] = set()
        self._override = False
        self._override_mode = ""
        self._desired_mode: str | None = None
        self._startup_until = math.inf
        self._reask_at: float | None = None

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float, timeout: float | None = None,
                retries: int | None = None, accept_in_progress: bool = False) -> int:
        """COMMAND_LONG with COMMAND_ACK checked; retries on silence; raises on refusal or timeout."""
        self._require()
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        timeout = self.command_timeout if timeout is None else timeout
        retries = self.command_retries if retries is None else retries
        for attempt in range(retries + 1):
            with self._lock:
                gen0 = self._ack_gen
            if attempt:
                self.stats.command_retries += 1
            self._send("command_long_send", self.target_system, self.target_component, command, attempt, *p)

            def acked() -> bool:
                a = self._acks.get(command)
                return a is not None and a[1] > gen0 and (a[0] != mavlink.MAV_RESULT_IN_PROGRESS
                                                           or accept_in_progress)

            if self._wait_until(acked, timeout):
                result = self._acks[command][0]
                if result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
                    return result
                raise CommandRejected(
                    f"{command_name(command)} refused by the autopilot: {RESULT_NAMES.get(result, result)}"
                    + (f" ({self._status_text})" if self._status_text else ""), result)
        raise LinkTimeout(
            f"no COMMAND_ACK for {command_name(command)} after {retries + 1} tries of {timeout:.1f} s: "
            "check the link quality and that the autopilot is the one we talk to")

    def _request_mode_nowait(self, name: str) -> None:
        canon, p2, p3, _ = encode_mode(self.autopilot, name)
        with self._lock:
            self._requested = {canon} | FOLLOW_UPS.get(canon, set())
            self._desired_mode = canon
        self._send("command_long_send", self.target_system, self.target_component,
                   mavlink.MAV_CMD_DO_SET_MODE, 0, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                   float(p2), float(p3), 0.0, 0.0, 0.0, 0.0)

    def set_mode(self, name: str, timeout: float | None = None) -> None:
        """Switch to a mode by name, verified by the heartbeat; re-asked within `timeout`."""
        self._require()
        canon, p2, p3, custom = encode_mode(self.autopilot, name)
        timeout = self.mode_timeout if timeout is None else timeout
        with self._lock:
            self._requested = {canon} | FOLLOW_UPS.get(canon, set())
            self._desired_mode = canon
        deadline = self._clock.now() + timeout
        use_set_mode = False
        while True:
            if use_set_mode:
                # Deprecated SET_MODE: no COMMAND_ACK, only the heartbeat tells.
                self._send("set_mode_send", self.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)
            else:
                try:
                    self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, p3,
                                 timeout=min(self.command_timeout, max(0.05, deadline - self._clock.now())),
                                 retries=1)
                except CommandRejected as exc:
                    if exc.result == mavlink.MAV_RESULT_UNSUPPORTED:
                        use_set_mode = True
                        self.stats.mode_fallbacks += 1
                        continue
                    raise CommandRejected(f"mode {canon} refused: {exc}", exc.result) from exc
                except LinkTimeout:
                    use_set_mode = True  # old firmware without DO_SET_MODE acks
                    self.stats.mode_fallbacks += 1
            left = deadline - self._clock.now()
            # ArduCopter SITL may reset to its initial mode right after boot: wait, then ask again.
            if self._wait_until(lambda: self._mode == canon, min(1.0, max(left, 0.0))):
                return
            if self._clock.now() >= deadline:
                raise LinkTimeout(f"the autopilot did not enter {canon} within {timeout:.1f} s "
                                  f"(still {self._mode}){self._reason_suffix()}")

    def _reason_suffix(self) -> str:
        return f": {self._status_text}" if self._status_text else ""

    def _request_rates(self) -> None:
        interval_us = int(1e6 / self.telemetry_hz)
        try:
            for name in STREAMED:
                msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
                self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, retries=2)
            return
        except (CommandRejected, LinkTimeout) as exc:
            log.info("SET_MESSAGE_INTERVAL not usable (%s): falling back to REQUEST_DATA_STREAM", exc)
        self._send("request_data_stream_send", self.target_system, self.target_component,
                   mavlink.MAV_DATA_STREAM_ALL, max(1, int(round(self.telemetry_hz))), 1)

    def arm(self, timeout: float = 60.0) -> None:
        """Put the vehicle in its velocity mode and arm, retrying through pre-arm refusals until timeout."""
        self._require()
        self._hold_check_before_arming()  # drivers/mavlink_params.py: the firmware's blackout hold
        deadline = self._clock.now() + timeout
        velocity_mode = self._ap.roles["velocity"]
        self._ap.prepare_arm(self, first=True)
        last: Exception | None = None
        while True:
            try:
                if self._mode != velocity_mode:
                    self.set_mode(velocity_mode, timeout=max(0.1, min(self.mode_timeout,
                                                                      deadline - self._clock.now())))
                self._ap.prepare_arm(self, first=False)
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if self._wait_until(lambda: self._armed, max(0.1, min(2.0, deadline - self._clock.now()))):
                    return
                last = LinkTimeout("arming accepted but the heartbeat does not show armed")
            except (CommandRejected, LinkTimeout) as exc:
                last = exc
            left = deadline - self._clock.now()
            if left <= 0:
                raise CommandRejected(
                    f"arming failed within {timeout:.1f} s: {self._status_text or last}; "
                    "wait for the autopilot's pre-arm checks (EKF, GPS) or fix the reason shown",
                    getattr(last, "result", None))
            self._wait_until(lambda: False, min(self.arm_retry_interval, left))

    def _prestream(self, seconds: float) -> None:
        """PX4: keep zero setpoints flowing (for `seconds` now, and as a keep-alive after)."""
        now = self._clock.now()
        with self._lock:
            if self._stream_cmd is None:
                self._stream_cmd = VelocityCommand.zero(t=now, reason="prestream")
                self._stream_next = now
            self._stream_expires = max(self._stream_expires, now + seconds + 3.0)
        if seconds > 0:
            self._wait_until(lambda: False, seconds)

    def disarm(self) -> None:
        self._require()
        with self._lock:
            self._stream_cmd = None
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def takeoff(self, altitude_m: float) -> None:
        """Climb to altitude_m above home (ArduPilot: NAV_TAKEOFF in GUIDED; PX4: AUTO.TAKEOFF)."""
        self._require()
        alt = float(altitude_m)
        if not math.isfinite(alt) or alt <= 0:
            raise InvalidInputError(f"take-off altitude must be a positive number of metres, got {altitude_m!r}")
        self._ap.takeoff(self, alt)

    def _leaving_ground(self) -> bool:
        if self._landed_state is not None:
            return self._landed_state in (mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_IN_AIR)
        return self._rel_alt is not None and self._rel_alt > 0.1

    def hold(self) -> None:
        """Stop and hold position (ArduPilot: zero velocity in GUIDED; PX4: Hold before the stream ends)."""
        self._require()
        self._ap.hold(self, self._clock.now())

    def land(self) -> None:
        self._require()
        self._end_stream_for(self._ap.roles["land"])

    def rtl(self) -> None:
        self._require()
        self._end_stream_for(self._ap.roles["rtl"])

    def _end_stream_for(self, mode: str) -> None:
        """Switch to a land/return mode, ending our setpoint stream the autopilot's way first."""
        self._ap.release_stream(self, self._clock.now())
        self.set_mode(mode)
        with self._lock:
            self._stream_cmd = None

    def acknowledge_override(self) -> None:
        """The mission has seen the pilot override and takes control back deliberately."""
        with self._lock:
            self._override = False
            self._requested = {self._mode}

    def send_text(self, text: str, severity: str = "info") -> None:
        """STATUSTEXT to the ground station (50 characters per message; longer text is chunked)."""
        if severity not in SEVERITIES:
            raise InvalidInputError(f"severity must be one of {', '.join(SEVERITIES)}, got {severity!r}")
        data = str(text).encode("utf-8", "replace")
        chunks = [data[i:i + 50] for i in range(0, max(len(data), 1), 50)]
        msg_id = (self._status_seq_out() if len(chunks) > 1 else 0)
        for i, chunk in enumerate(chunks):
            self._send("statustext_send", SEVERITIES[severity], chunk, msg_id, i)

    def _status_seq_out(self) -> int:
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        return self._text_id

