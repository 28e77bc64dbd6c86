"""The Tello's velocity stream: `rc a b c d` at stream_hz while a command is fresh, zeros after, keep-alive.

Every velocity command expires (`command_expiry`): the streamer re-sends only a fresh one and, once it is
stale, sends `rc 0 0 0 0` a few times (a Tello keeps flying its last `rc`, which gets no answer). A keep-alive
(`command`) goes out whenever no command did for `keepalive_s`, while the mission called the link within
`keepalive_window_s`; a hung mission therefore lets the Tello's own 15 s no-command auto-land fire.
"""
from __future__ import annotations

import logging

from drivers.tello_rc import velocity_to_rc
from neo_flight.errors import InvalidInputError, LinkError
from neo_flight.types import VelocityCommand

__all__ = ["StreamMixin"]

log = logging.getLogger("drivers.tello")


class StreamMixin:
    """Streaming side of `TelloLink` (state lives on the link; see its __init__)."""

    def send_velocity(self, cmd: VelocityCommand) -> None:
        """Fly this body-FRD velocity until it expires (`command_expiry` after `cmd.t`, or after now)."""
        self._require_connected()
        if not isinstance(cmd, VelocityCommand):
            raise InvalidInputError(f"send_velocity takes a VelocityCommand, got {type(cmd).__name__}")
        now = self._clock.now()
        with self._lock:
            self._cmd = cmd
            self._cmd_received_t = cmd.t if cmd.t is not None else now
            self._last_mission_t = now
            if self._flying:
                self._mode = "velocity"
        self._stream_once(now, immediate=True)


    def _stream_loop(self) -> None:
        while not self._stop.wait(self.stream_period):
            if not self._connected:
                continue
            now = self._clock.now()
            try:
                self._stream_once(now)
                self._keepalive(now)
            except LinkError as exc:  # a send failing (network down) must not kill the streamer
                log.warning("tello streamer: %s", exc)

    def _stream_once(self, now: float, *, immediate: bool = False) -> None:
        with self._lock:
            cmd, t0 = self._cmd, self._cmd_received_t
            if cmd is not None and not self._flying:
                self._cmd = None  # on the ground sticks do nothing; never replay them after takeoff
                cmd = None
            if cmd is not None and now - t0 <= self.command_expiry:
                if immediate and now - self._last_rc_t < 0.5 * self.stream_period:
                    return  # the mission calls faster than we stream: the streamer sends the newest
                sticks = velocity_to_rc(cmd, self.rc_scale)
                self._streaming = True
            else:
                if cmd is not None:
                    log.info("tello: velocity command expired (%.2f s old): rc 0 0 0 0", now - t0)
                    self._cmd = None
                    self._zeros_to_send = max(self._zeros_to_send, 3)
                    if self._flying:
                        self._mode = "hold"
                if self._streaming:
                    self._zeros_to_send = max(self._zeros_to_send, 3)
                self._streaming = False
                if self._zeros_to_send <= 0:
                    return
                # A few zeros, not one: rc gets no answer, so a lost zero would leave the Tello moving.
                self._zeros_to_send -= 1
                sticks = (0, 0, 0, 0)
                self.stats["zero_rc_sent"] += 1
            self._last_rc_t = now
        self._send_raw("rc {} {} {} {}".format(*sticks))
        self.stats["rc_sent"] += 1

    def _keepalive(self, now: float) -> None:
        if self.keepalive_s <= 0 or now - self._last_sent_t < self.keepalive_s:
            return
        if now - self._last_mission_t > self.keepalive_window_s:
            return  # the mission stopped talking to us: let the Tello's own timeout decide
        if not self._cmd_lock.acquire(blocking=False):
            return  # a command is in flight: that resets the Tello's timer too
        try:
            reply = self._exchange("command", self.response_timeout)
            self.stats["keepalives"] += 1
            if reply is None:
                log.warning("tello: keep-alive unanswered")
        finally:
            self._cmd_lock.release()
