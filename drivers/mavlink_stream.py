"""The link's setpoint streamer: body-FRD velocity setpoints at stream_hz, expiry, PX4 OFFBOARD entry."""
from __future__ import annotations

import math

from drivers.mavlink_modes import VELOCITY_TYPE_MASK, mavlink
from neo_flight.errors import InvalidInputError
from neo_flight.types import VelocityCommand


class StreamMixin:
    """Setpoint side of `MavlinkLink` (state lives on the link; see its __init__)."""

    def _init_stream(self) -> None:
        """The streamed setpoint, its expiry and PX4's OFFBOARD entry (called by the link's __init__)."""
        self._stream_cmd: VelocityCommand | None = None
        self._stream_expires = -math.inf
        self._stream_next = 0.0
        self._expired_pending = False
        self._px4_offboard_wanted_at: float | None = None
        self._px4_offboard_last_ask = -math.inf

    def send_setpoint_once(self, cmd: VelocityCommand) -> None:
        """One body-FRD velocity setpoint now, not streamed and never expired by the link (measurements:
        the autopilot's own timeout then decides). Refused like send_velocity under a pilot override."""
        self._require()
        with self._lock:
            if self._override:
                self.stats.dropped_velocity += 1
                return
            self._stream_cmd = None
        self._send_setpoint(cmd)

    def send_velocity(self, cmd: VelocityCommand) -> None:
        """Stream a body-FRD velocity; it expires `command_expiry` s after cmd.t (or now when unstamped)."""
        if not isinstance(cmd, VelocityCommand):
            raise InvalidInputError(f"send_velocity needs a VelocityCommand, got {type(cmd).__name__}")
        self._require()
        now = self._clock.now()
        stamp = now if cmd.t is None else cmd.t
        with self._lock:
            if self._override:
                self.stats.dropped_velocity += 1  # the pilot has it: never fight
                return
            if now - stamp > self.command_expiry:
                self.stats.dropped_velocity += 1
                return
            self._stream_cmd = cmd
            self._stream_expires = stamp + self.command_expiry
            self._stream_next = now + self.stream_period
            self._ap.on_setpoint(self, now)
            self._send_setpoint(cmd)
            self._maybe_enter_offboard(now)

    def _stream(self, now: float) -> None:
        with self._lock:
            cmd = self._stream_cmd
            if cmd is None or now < self._stream_next:
                return
            self._stream_next = now + self.stream_period
            if now > self._stream_expires:
                # The mission stopped refreshing: one zero setpoint, then hold. Not re-sending the
                # stale command keeps the autopilot's own timeout meaningful.
                self.stats.expired_commands += 1
                zero = VelocityCommand.zero(t=now, reason="expired")
                self._ap.on_expired(self, now)  # PX4 in OFFBOARD: keeps streaming zero until Hold shows
                self._send_setpoint(zero)
                return
            if self._ap.stream_done(self):
                self._stream_cmd = None  # PX4's Hold reached: the zero stream may end now
                return
            self._send_setpoint(cmd)
            self._maybe_enter_offboard(now)

    def _maybe_enter_offboard(self, now: float) -> None:
        """Once setpoints flow, the autopilot's velocity mode where it must be entered (PX4 OFFBOARD)."""
        self._ap.enter_velocity_mode(self, now)

    def _send_setpoint(self, cmd: VelocityCommand) -> None:
        self._send(
            "set_position_target_local_ned_send", self._time_boot_ms(), self.target_system or 0,
            self.target_component, mavlink.MAV_FRAME_BODY_NED, VELOCITY_TYPE_MASK,
            0.0, 0.0, 0.0, cmd.vx, cmd.vy, cmd.vz, 0.0, 0.0, 0.0, 0.0, cmd.yaw_rate,
        )
        self.stats.setpoints_sent += 1

    def _time_boot_ms(self) -> int:
        return int(self._clock.now() * 1000) & 0xFFFFFFFF
