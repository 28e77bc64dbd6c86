"""The Tello SDK 2.0 command channel: one answered command in flight at a time, retries for idempotent ones.

Commands go to UDP 8889 and are answered from it (`ok`, `error ...`, or a value; `rc` and `emergency` get no
answer). Idempotent commands (`command`, `land`, `stop`, `streamon`, `speed x`, read commands, ...) are re-sent
on silence; a non-idempotent one (`takeoff`, moves) only when the state proves the first never took effect
(drivers/tello_flight.py). A late answer to a command that timed out is dropped, never handed to the next one.
"""
from __future__ import annotations

import logging

from neo_flight.errors import CommandRejected, LinkError, LinkTimeout, NotConnected

__all__ = ["SdkChannelMixin", "is_idempotent", "is_refusal", "TELLO_COMMAND_PORT", "TELLO_STATE_PORT",
           "TELLO_VIDEO_PORT", "CONNECT_BACKOFF_S"]

log = logging.getLogger("drivers.tello")

TELLO_COMMAND_PORT = 8889
TELLO_STATE_PORT = 8890
TELLO_VIDEO_PORT = 11111
#: connect(): after an `error` answer to `command`, wait this long before asking again, doubling up to the
#: second value (a Tello still booting answers `error`; asking in a hot loop only burns CPU and Wi-Fi).
CONNECT_BACKOFF_S = (0.1, 1.0)
#: Commands whose repetition does no harm (first word, or the whole read command).
_IDEMPOTENT = frozenset({
    "command", "land", "stop", "streamon", "streamoff", "speed", "wifi", "port", "setfps",
    "setbitrate", "setresolution", "mon", "moff", "mdirection", "downvision", "keepalive",
})


def is_idempotent(command: str) -> bool:
    """True when sending `command` twice does what sending it once does."""
    words = command.strip().split()
    if not words:
        return False
    return words[0].endswith("?") or words[0].lower() in _IDEMPOTENT


def is_refusal(command: str, reply: str) -> bool:
    """An answer that says no: `error ...`, `unknown command`, or anything but `ok` to a control command."""
    low = reply.strip().lower()
    if low.startswith(("error", "unknown", "false")):
        return True
    return not command.strip().split()[0].endswith("?") and low != "ok"




class SdkChannelMixin:
    """Command side of `TelloLink` (sockets and state live on the link; see its __init__)."""

    def _on_reply(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr[1] != self.command_port or addr[0] != self._host_addr:
            self.stats["foreign_packets"] += 1
            return
        try:
            text = data.decode("utf-8").strip()
        except UnicodeDecodeError:
            self.stats["malformed_replies"] += 1
            return
        if not text or not text.isprintable():
            self.stats["malformed_replies"] += 1
            return
        with self._reply_cond:
            if not self._awaiting:
                # A late answer to a command that already timed out: never hand it to the next one.
                self.stats["stray_replies"] += 1
                log.debug("tello: stray reply %r dropped", text)
                return
            self._replies.append(text)
            self._reply_cond.notify_all()


    # ------------------------------------------------------------------ commands
    def _send_raw(self, text: str) -> None:
        try:
            self._cmd_sock.sendto(text.encode("ascii"), (self.host, self.command_port))
        except OSError as exc:
            raise LinkError(f"cannot send {text!r} to the Tello at {self.host}:{self.command_port}: {exc}") from exc
        self._last_sent_t = self._clock.now()

    def _exchange(self, text: str, timeout: float) -> str | None:
        """Send once and wait for one answer; None on timeout. Caller holds `_cmd_lock`."""
        with self._reply_cond:
            self._replies.clear()
            self._awaiting = True
        try:
            self._send_raw(text)
            self.stats["commands"] += 1
            with self._reply_cond:
                self._reply_cond.wait_for(lambda: bool(self._replies) or self._stop.is_set(), timeout=timeout)
                return self._replies.pop(0) if self._replies else None
        finally:
            with self._reply_cond:
                self._awaiting = False

    def send_command(self, text: str, *, timeout: float | None = None, retries: int | None = None) -> str:
        """Send one SDK command and return its answer (`ok` or a value).

        Idempotent commands are re-sent on a timeout or an error answer up to `retries` times;
        others are sent once. Raises `LinkTimeout` (no answer) or `CommandRejected` (an `error` answer).
        """
        self._require_open()
        timeout = self.response_timeout if timeout is None else float(timeout)
        tries = 1 + (self.retries if retries is None else int(retries)) if is_idempotent(text) else 1
        last: str | None = None
        with self._cmd_lock:
            for attempt in range(tries):
                if attempt:
                    self.stats["retries"] += 1
                reply = self._exchange(text, timeout)
                if reply is None:
                    self.stats["timeouts"] += 1
                    continue
                last = reply
                if not is_refusal(text, reply):
                    return reply
        if last is None:
            raise LinkTimeout(
                f"the Tello at {self.host}:{self.command_port} did not answer {text!r} "
                f"({tries} tries, {timeout:.1f} s each); is this computer on the Tello's Wi-Fi?"
            )
        raise CommandRejected(f"the Tello refused {text!r}: {last!r}", result=None)

    def _require_open(self) -> None:
        if self._closed:
            raise NotConnected("the Tello link is closed; make a new TelloLink")

    def _require_connected(self) -> None:
        self._require_open()
        if not self._connected:
            raise NotConnected("the Tello link is not connected: call connect() first")

    # ------------------------------------------------------------------ FlightLink
    def connect(self, timeout: float = 30.0) -> None:
        """Enter SDK mode (`command`) and wait for the first state packet."""
        self._require_open()
        deadline = self._clock.now() + float(timeout)
        last_exc: LinkError | None = None
        answered = False
        backoff = CONNECT_BACKOFF_S[0]
        while not answered and self._clock.now() < deadline:
            try:
                self.send_command("command", timeout=min(self.response_timeout, max(0.05, deadline - self._clock.now())))
                answered = True
            except LinkError as exc:
                last_exc = exc
                self.stats["connect_retries"] += 1
                if isinstance(exc, CommandRejected):  # an answer, but `error`: wait before asking again
                    self._clock.sleep(max(0.0, min(backoff, deadline - self._clock.now())))
                    backoff = min(2 * backoff, CONNECT_BACKOFF_S[1])
        if not answered:
            raise LinkTimeout(
                f"no Tello answered 'command' at {self.host}:{self.command_port} within {timeout:.0f} s "
                f"({last_exc}); join the Tello's Wi-Fi and check it is switched on"
            ) from last_exc
        while self._clock.now() < deadline:
            with self._lock:
                if self._state is not None:
                    break
            self._clock.sleep(0.02)
        with self._lock:
            if self._state is None:
                raise LinkTimeout(
                    f"the Tello answered but sent no state to port {self.state_port} within {timeout:.0f} s; "
                    "check the firewall lets UDP in on that port"
                )
            self._connected = True
            self._mode = "landed" if not self._flying else "hold"
        self._last_mission_t = self._clock.now()
        log.info("tello: connected to %s:%d", self.host, self.command_port)

