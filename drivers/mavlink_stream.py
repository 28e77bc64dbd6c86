"""The link's setpoint streamer: body-FRD velocity setpoints at stream_hz, expiry, PX4 OFFBOARD entry."""
from __future__ import annotations


from drivers.mavlink_modes import VELOCITY_TYPE_MASK, mavlink
from neo_flight.errors import InvalidInputError
from neo_flight.types import VelocityCommand


class StreamMixin:
    """Setpoint side of `MavlinkLink` (state lives on the link; see its __init__)."""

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
            if self.autopilot == "px4" and self._mode != "OFFBOARD" and self._px4_offboard_wanted_at is None:
                self._px4_offboard_wanted_at = now + 0.3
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
                if self.autopilot == "px4" and self._mode == "OFFBOARD":
                    # PX4 must not lose its OFFBOARD stream by accident: stream zero until Hold shows.
                    self._stream_cmd = zero
                    self._stream_expires = now + 2.0
                    self._px4_offboard_wanted_at = None
                    self._request_mode_nowait("AUTO.LOITER")
                else:
                    self._stream_cmd = None
                self._send_setpoint(zero)
                return
            if self.autopilot == "px4" and self._mode == "AUTO.LOITER" and self._stream_cmd is not None \
                    and self._stream_cmd.reason == "expired":
                self._stream_cmd = None  # Hold reached: the zero stream may end now
                return
            self._send_setpoint(cmd)
            self._maybe_enter_offboard(now)

    def _maybe_enter_offboard(self, now: float) -> None:
        """PX4: once setpoints flow, switch from a hold we own to OFFBOARD (asked at most once a second)."""
        if self.autopilot != "px4" or self._mode == "OFFBOARD" or self._override:
            return
        if self._px4_offboard_wanted_at is None or now < self._px4_offboard_wanted_at:
            return
        if now - self._px4_offboard_last_ask >= 1.0:
            self._px4_offboard_last_ask = now
            self._request_mode_nowait("OFFBOARD")

    def _send_setpoint(self, cmd: VelocityCommand) -> None:
        self._send(
            "set_position_target_local_ned_send", self._time_boot_ms(), self.target_system or 0,
            self.target_component, mavlink.MAV_FRAME_BODY_NED, VELOCITY_TYPE_MASK,
            0.0, 0.0, 0.0, cmd.vx, cmd.vy, cmd.vz, 0.0, 0.0, 0.0, 0.0, cmd.yaw_rate,
        )
        self.stats.setpoints_sent += 1

    def _time_boot_ms(self) -> int:
        return int(self._clock.now() * 1000) & 0xFFFFFFFF
