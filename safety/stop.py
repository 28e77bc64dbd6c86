"""The stop input: a UDP datagram on loopback (a phone, a button) and a keypress in the CLI.

Protocol (one UDP datagram, ASCII, case-insensitive, surrounding whitespace ignored,
at most 64 bytes), sent to the configured endpoint (default "udp:127.0.0.1:14650"):

- ``STOP`` or ``LAND``: land the drone and end the mission (both mean the same; a stop
  always lands). Answer: ``OK STOP`` / ``OK LAND``.
- ``PING``: liveness check. Answer: ``PONG STOPPED`` or ``PONG RUNNING``.
- anything else: answer ``ERR unknown command; send STOP or LAND``.

A stop is latched: there is deliberately no "resume" datagram, so a stray packet can
only make the flight safer. `StopFlag.reset()` (a new mission) is the only way back.
The listener binds to loopback unless the endpoint names another host.
"""
from __future__ import annotations

import logging
import os
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, TextIO

from neo_flight.config import SupervisorConfig
from neo_flight.errors import InvalidInputError

__all__ = [
    "StopRequest",
    "StopFlag",
    "UdpStopListener",
    "KeyStopWatcher",
    "StopInput",
    "parse_endpoint",
    "send_stop",
    "STOP_COMMANDS",
    "STOP_KEYS",
]

log = logging.getLogger(__name__)

#: Datagram words that stop (and land) the drone.
STOP_COMMANDS = ("STOP", "LAND")
#: Keys that stop in the CLI (s, q, space, Enter).
STOP_KEYS = ("s", "S", "q", "Q", " ", "\n", "\r")
_MAX_DATAGRAM = 64


@dataclass(frozen=True)
class StopRequest:
    """Who asked to stop, how, and when."""

    t: float
    source: str  # "udp 127.0.0.1:53211", "key", "app"
    command: str  # "stop" | "land"


class StopFlag:
    """Thread-safe latched stop flag shared by every stop input."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._request: StopRequest | None = None
        self._unseen = False
        self.count = 0

    def request(self, source: str, command: str = "stop") -> StopRequest:
        """Latch a stop (the first request is kept; later ones are counted)."""
        with self._lock:
            self.count += 1
            if self._request is None:
                self._request = StopRequest(self._clock(), source, command)
                self._unseen = True
                log.warning("stop requested by %s (%s): landing", source, command)
            self._event.set()
            return self._request

    @property
    def stopped(self) -> bool:
        return self._event.is_set()

    def poll(self) -> StopRequest | None:
        """The latched request (truthy) once any stop arrived, else None."""
        with self._lock:
            self._unseen = False
            return self._request

    def take_new(self) -> StopRequest | None:
        """The request if it arrived since the last `poll`/`take_new` (for a one-time cue), else None."""
        with self._lock:
            if not self._unseen:
                return None
            self._unseen = False
            return self._request

    def wait(self, timeout: float | None = None) -> bool:
        return self._event.wait(timeout)

    def reset(self) -> None:
        """Clear the latch (only for a new mission)."""
        with self._lock:
            self._request = None
            self._unseen = False
            self._event.clear()


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """"udp:HOST:PORT" -> (host, port); port 0 picks a free one (tests)."""
    parts = str(endpoint).split(":")
    if len(parts) != 3 or parts[0].lower() != "udp" or not parts[1]:
        raise InvalidInputError(
            f"stop endpoint {endpoint!r} is not of the form udp:HOST:PORT (e.g. udp:127.0.0.1:14650)"
        )
    try:
        port = int(parts[2])
    except ValueError as exc:
        raise InvalidInputError(f"stop endpoint {endpoint!r}: port {parts[2]!r} is not a number") from exc
    if not 0 <= port <= 65535:
        raise InvalidInputError(f"stop endpoint {endpoint!r}: port must be 0..65535")
    return parts[1], port


class UdpStopListener:
    """Listens for STOP/LAND datagrams in a daemon thread and latches the flag."""

    def __init__(self, flag: StopFlag, endpoint: str = "udp:127.0.0.1:14650") -> None:
        self.flag = flag
        self.host, port = parse_endpoint(endpoint)
        if self.host not in ("127.0.0.1", "localhost", "::1"):
            log.warning("stop endpoint binds to %s: any host that can reach it can land the drone", self.host)
        self._sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((self.host, port))
        except OSError as exc:
            self._sock.close()
            raise InvalidInputError(
                f"cannot listen for stop datagrams on {endpoint}: {exc.strerror}; "
                "pick another port in safety.supervisor.stop_endpoint"
            ) from exc
        self._sock.settimeout(0.2)  # lets close() end the thread promptly without a busy loop
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        #: Datagrams that were not a known command.
        self.rejected = 0

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) actually bound (useful with port 0)."""
        return self._sock.getsockname()[:2]

    def start(self) -> "UdpStopListener":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="neoflight-stop-udp", daemon=True)
            self._thread.start()
            log.info("stop input listening on udp:%s:%d (send STOP)", *self.address)
        return self

    def _run(self) -> None:
        while not self._closed.is_set():
            try:
                data, peer = self._sock.recvfrom(1024)
            except socket.timeout:
                continue
            except OSError:
                break  # socket closed
            reply = self.handle(data, f"udp {peer[0]}:{peer[1]}")
            try:
                self._sock.sendto(reply, peer)
            except OSError as exc:
                log.debug("stop reply to %s failed: %s", peer, exc)

    def handle(self, data: bytes, source: str) -> bytes:
        """Act on one datagram; returns the reply."""
        word = data[:_MAX_DATAGRAM].decode("ascii", errors="replace").strip().upper() if len(data) <= _MAX_DATAGRAM else ""
        if word in STOP_COMMANDS:
            self.flag.request(source, word.lower())
            return f"OK {word}\n".encode()
        if word == "PING":
            return b"PONG STOPPED\n" if self.flag.stopped else b"PONG RUNNING\n"
        self.rejected += 1
        log.info("stop input: ignored datagram %r from %s", data[:32], source)
        return b"ERR unknown command; send STOP or LAND\n"

    def close(self) -> None:
        self._closed.set()
        try:
            self._sock.close()
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def __enter__(self) -> "UdpStopListener":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class KeyStopWatcher:
    """Stops on a keypress (s, q, space, Enter) when the stream is a TTY; inert otherwise.

    On a real terminal it switches to cbreak mode (keys arrive without Enter, Ctrl-C
    still interrupts) and restores the terminal on close.
    """

    def __init__(self, flag: StopFlag, stream: TextIO | None = None) -> None:
        self.flag = flag
        self.stream = stream if stream is not None else sys.stdin
        try:
            self._fd = self.stream.fileno()
            self.active = os.isatty(self._fd)
        except (AttributeError, OSError, ValueError):
            self._fd, self.active = -1, False
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved = None

    def start(self) -> "KeyStopWatcher":
        if not self.active:
            log.info("stdin is not a terminal: keypress stop disabled (the UDP stop input still works)")
            return self
        if self._thread is None:
            try:
                import termios
                import tty

                self._saved = termios.tcgetattr(self._fd)
                tty.setcbreak(self._fd)
            except Exception as exc:  # not fatal: keys then arrive line by line
                log.debug("cbreak mode unavailable: %s", exc)
                self._saved = None
            self._thread = threading.Thread(target=self._run, name="neoflight-stop-key", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._closed.is_set():
            try:
                ready, _, _ = select.select([self._fd], [], [], 0.2)
            except (OSError, ValueError):
                break
            if not ready:
                continue
            try:
                data = os.read(self._fd, 64)
            except OSError:
                break
            if not data:
                break  # EOF
            text = data.decode("utf-8", errors="replace")
            if any(ch in STOP_KEYS for ch in text):
                self.flag.request("key", "stop")

    def close(self) -> None:
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            try:
                import termios

                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            except Exception as exc:
                log.debug("restoring the terminal failed: %s", exc)
            self._saved = None


class StopInput:
    """Every stop input of a flight in one object: `poll()` / `stopped` for the mission loop.

    Built from `SupervisorConfig.stop_endpoint` (None disables UDP) and `stop_key`.
    """

    def __init__(self, config: SupervisorConfig | None = None, *, stdin: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, endpoint: str | None = "config") -> None:
        self.config = config or SupervisorConfig()
        self.flag = StopFlag(clock)
        ep = self.config.stop_endpoint if endpoint == "config" else endpoint
        self.udp = UdpStopListener(self.flag, ep) if ep else None
        self.keys = KeyStopWatcher(self.flag, stdin) if self.config.stop_key else None

    def start(self) -> "StopInput":
        if self.udp is not None:
            self.udp.start()
        if self.keys is not None:
            self.keys.start()
        return self

    @property
    def stopped(self) -> bool:
        return self.flag.stopped

    def poll(self) -> StopRequest | None:
        return self.flag.poll()

    def request(self, source: str = "app", command: str = "stop") -> StopRequest:
        return self.flag.request(source, command)

    @property
    def udp_address(self) -> tuple[str, int] | None:
        return self.udp.address if self.udp is not None else None

    def close(self) -> None:
        if self.keys is not None:
            self.keys.close()
        if self.udp is not None:
            self.udp.close()

    def __enter__(self) -> "StopInput":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def send_stop(address: tuple[str, int] | str, command: str = "STOP", timeout: float = 1.0) -> str:
    """Send one stop datagram and return the listener's reply (a phone or button client does this)."""
    if isinstance(address, str):
        address = parse_endpoint(address)
    host, port = address
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout)
        s.sendto(command.encode("ascii"), (host, port))
        data, _ = s.recvfrom(256)
    return data.decode("ascii", errors="replace").strip()
