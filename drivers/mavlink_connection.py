"""Opening and keeping the MAVLink connection: URL check, signing, telemetry log, TCP reconnect, udpin peer.

pymavlink's TCP client prints "EOF on TCP socket" and retries on every read once the peer has gone; a
`ConnectionKeeper` replaces those hooks so a drop is one log line, the link reports it (`down`), and the
socket is re-opened with bounded exponential backoff. On `udpin:` pymavlink answers every address it ever
heard from; the keeper sends only to the bound vehicle's address (nothing before the vehicle is heard).
"""
from __future__ import annotations

import logging
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from drivers.mavlink_modes import mavutil, signing_key_bytes
from neo_flight.errors import LinkError

__all__ = ["LinkStats", "Tlog", "ConnectionKeeper", "check_url"]

log = logging.getLogger("drivers.mavlink")

_URL_HINT = ("use a mavutil string such as udpin:0.0.0.0:14540, udpout:127.0.0.1:14550, "
             "tcp:127.0.0.1:5760 or /dev/ttyACM0,57600")


def check_url(url: str) -> None:
    """Raise ConfigError, saying what to write, for a URL the link cannot use (before any socket opens)."""
    from neo_flight.config import parse_link_url  # the one URL parser, shared with `config check`

    parse_link_url(url)


@dataclass
class LinkStats:
    """Counters of what the link survived and did."""

    received: int = 0
    sent: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    unknown_messages: int = 0
    foreign_packets: int = 0
    seq_gaps: int = 0
    lost_packets: int = 0
    command_retries: int = 0
    setpoints_sent: int = 0
    expired_commands: int = 0
    dropped_velocity: int = 0
    heartbeats_sent: int = 0
    mode_fallbacks: int = 0
    mode_reasks: int = 0
    link_drops: int = 0
    reconnects: int = 0
    reconnect_failures: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


class Tlog:
    """Telemetry log: every message as an 8-byte big-endian usec timestamp + its raw bytes, flushed."""

    def __init__(self, path: str) -> None:
        try:
            self._f = open(path, "ab")
        except OSError as exc:
            raise LinkError(f"cannot open the telemetry log {path!r}: {exc}; check the folder exists") from exc
        self._lock = threading.Lock()

    def write(self, buf: bytes) -> None:
        usec = int(time.time() * 1e6)
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", usec) + bytes(buf))
            self._f.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()



class ConnectionKeeper:
    """One pymavlink connection, re-opened after a TCP drop, answering only the bound peer on udpin."""

    def __init__(self, url: str, *, source_system: int, source_component: int,
                 signing_key: str | bytes | None, on_sent: Callable[[Any], None], stats: LinkStats,
                 backoff_min_s: float = 0.2, backoff_max_s: float = 5.0) -> None:
        check_url(url)
        self.url = url
        self._source = (int(source_system), int(source_component))
        self._key = None if signing_key is None else signing_key_bytes(signing_key)
        self._on_sent = on_sent
        self._stats = stats
        self.backoff_min_s, self.backoff_max_s = float(backoff_min_s), float(backoff_max_s)
        self._backoff = self.backoff_min_s
        self._next_try = -float("inf")
        #: Why the connection is down (None while up).
        self.down_reason: str | None = None
        #: udpin: the only address we send to (the bound vehicle's), and where the last datagram came from.
        self.peer: tuple[str, int] | None = None
        self.last_addr: tuple[str, int] | None = None
        self.conn = self._open()

    def _open(self) -> Any:
        try:
            conn = mavutil.mavlink_connection(self.url, source_system=self._source[0],
                                              source_component=self._source[1])
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/SerialException
            raise LinkError(f"cannot open MAVLink connection {self.url!r}: {exc}; {_URL_HINT}") from exc
        conn.robust_parsing = True
        conn.mav.robust_parsing = True
        if self._key is not None:
            conn.setup_signing(self._key, sign_outgoing=True, allow_unsigned_callback=None)
        conn.mav.set_send_callback(self._on_sent)
        if isinstance(conn, mavutil.mavtcp):
            # Replace pymavlink's print-and-retry-on-every-read with one report and our own backoff.
            conn.handle_eof = lambda: self._drop("the autopilot closed the TCP connection")
            conn.handle_disconnect = lambda: self._drop("the TCP connection was reset")
        elif isinstance(conn, mavutil.mavudp) and conn.udp_server:
            conn.recv = self._udp_recv
            conn.write = self._udp_write
        return conn

    @property
    def is_tcp(self) -> bool:
        return isinstance(self.conn, mavutil.mavtcp)

    @property
    def down(self) -> bool:
        return self.down_reason is not None

    def _drop(self, reason: str) -> None:
        if self.down_reason is not None:
            return
        self.down_reason = reason
        self._stats.link_drops += 1
        self._backoff = self.backoff_min_s
        self._next_try = -float("inf")
        log.warning("MAVLink link lost: %s; reconnecting to %s", reason, self.url)
        port = getattr(self.conn, "port", None)
        self.conn.port = None
        if port is not None:
            try:
                port.close()
            except OSError:
                pass

    def reconnect(self, now: float) -> bool:
        """TCP: try to re-open a dropped connection (bounded exponential backoff); True when re-opened."""
        if self.down_reason is None or not self.is_tcp or now < self._next_try:
            return False
        try:
            sock = socket.create_connection(self.conn.destination_addr, timeout=1.0)
        except OSError as exc:
            self._next_try = now + self._backoff
            self._stats.reconnect_failures += 1
            log.debug("MAVLink reconnect to %s failed (%s); next try in %.1f s", self.url, exc, self._backoff)
            self._backoff = min(self._backoff * 2.0, self.backoff_max_s)
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn.port = sock
        self.conn.fd = sock.fileno()
        self.conn.mav.buf = bytearray()
        self.conn.mav.buf_index = 0
        self.down_reason = None
        self._stats.reconnects += 1
        log.info("MAVLink link re-opened to %s", self.url)
        return True

    # ------------------------------------------------------------------ udpin
    def _udp_recv(self, n: int | None = None) -> bytes:
        try:
            data, addr = self.conn.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b""
        self.last_addr = addr
        return data

    def _udp_write(self, buf: bytes) -> None:
        if self.peer is None:
            return  # nobody bound yet: never answer unknown senders
        try:
            self.conn.port.sendto(buf, self.peer)
        except OSError:
            pass

    def bind_peer(self, may_move: bool) -> None:
        """udpin: the bound vehicle's heartbeat just arrived from `last_addr`: send there only."""
        if not (isinstance(self.conn, mavutil.mavudp) and self.conn.udp_server) or self.last_addr is None:
            return
        if self.peer is None or (may_move and self.last_addr != self.peer):
            self.peer = self.last_addr
            log.info("MAVLink udpin: replying to %s:%d only", self.peer[0], self.peer[1])

    def close(self) -> None:
        port = getattr(self.conn, "port", None)
        if port is None:
            return
        try:
            self.conn.close()
        except (OSError, AttributeError):
            pass
