"""A loopback relay between the link and an external autopilot that applies link faults.

`neo-flight sim --vehicle external` cannot make a real autopilot's radio fail, so the scenario's
`link_blackout` and `packet_loss` faults are applied here, between the link and the autopilot: the link
connects to the relay, the relay to the autopilot. TCP autopilots (ArduPilot SITL's `tcp:HOST:PORT`) are
relayed as a byte stream cut into MAVLink frames, so whole messages are dropped, as a lossy radio does;
datagram autopilots (PX4's `udpin:HOST:PORT`) one datagram at a time. Same fault interface as the
simulated vehicle (`inject_fault(kind, duration, rate=, direction=, seed=)`).
"""
from __future__ import annotations

import logging
import random
import select
import socket
import threading
import time

from neo_flight.errors import LinkError

__all__ = ["LinkRelay", "split_frames"]

log = logging.getLogger(__name__)


def split_frames(buf: bytearray) -> list[bytes]:
    """Take the complete MAVLink 1/2 frames off the front of `buf` (garbage before a frame: one chunk)."""
    out = []
    while buf:
        if buf[0] not in (0xFD, 0xFE):
            nxt = min([i for i in (buf.find(b"\xfd"), buf.find(b"\xfe")) if i > 0], default=len(buf))
            out.append(bytes(buf[:nxt]))
            del buf[:nxt]
            continue
        if len(buf) < 3:
            break
        n = buf[1] + (12 + (13 if buf[2] & 0x01 else 0) if buf[0] == 0xFD else 8)
        if len(buf) < n:
            break
        out.append(bytes(buf[:n]))
        del buf[:n]
    return out


class LinkRelay:
    """Relay `upstream` (tcp:HOST:PORT or udpin:HOST:PORT, the autopilot's URL) at `url` (for the link)."""

    def __init__(self, upstream: str, clock=None) -> None:
        scheme, _, rest = upstream.partition(":")
        host, _, port = rest.rpartition(":")
        if scheme not in ("tcp", "udpin") or not port.isdigit():
            raise LinkError(f"the fault relay handles tcp:HOST:PORT and udpin:HOST:PORT autopilots, not {upstream!r}")
        self.scheme, self.upstream = scheme, (host or "127.0.0.1", int(port))
        self._clock = clock
        self._lock = threading.Lock()
        self._blackout_until = -1.0
        self._loss: tuple[float, float, str, random.Random] | None = None
        self.dropped = self.passed = 0
        self._stop = threading.Event()
        if scheme == "tcp":
            self._listen = socket.create_server(("127.0.0.1", 0))
            self.url = f"tcp:127.0.0.1:{self._listen.getsockname()[1]}"
            target = self._run_tcp
        else:  # the autopilot sends to upstream's port: bind it, and talk to the link on a second socket
            self._ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._ap.bind(self.upstream)
            self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._front.bind(("127.0.0.1", 0))
            self.url = f"udpout:127.0.0.1:{self._front.getsockname()[1]}"
            target = self._run_udp
        self._thread = threading.Thread(target=target, name="link-relay", daemon=True)
        self._thread.start()

    def _now(self) -> float:
        return self._clock.now() if self._clock is not None else time.monotonic()

    def inject_fault(self, kind: str, duration: float = 1.0, *, rate: float = 0.0, direction: str = "both",
                     seed: int = 0) -> None:
        """'blackout' (nothing either way) or 'packet_loss' (each message lost with `rate`) for `duration` s."""
        with self._lock:
            if kind == "blackout":
                self._blackout_until = self._now() + duration
            elif kind == "packet_loss":
                self._loss = (self._now() + duration, float(rate), direction, random.Random(seed))
            else:
                raise LinkError(f"unknown link fault {kind!r}: blackout or packet_loss")

    def _lost(self, way: str) -> bool:
        with self._lock:
            now = self._now()
            if now < self._blackout_until:
                return True
            if self._loss is not None and now < self._loss[0] and self._loss[2] in (way, "both"):
                return self._loss[3].random() < self._loss[1]
            return False

    def _forward(self, chunk: bytes, way: str, send) -> None:
        if self._lost(way):
            self.dropped += 1
            return
        self.passed += 1
        try:
            send(chunk)
        except OSError:
            pass

    def _run_tcp(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._listen], [], [], 0.1)
            if not ready:
                continue
            client, _ = self._listen.accept()
            try:
                ap = socket.create_connection(self.upstream, timeout=5.0)
            except OSError as exc:
                log.warning("relay cannot reach the autopilot at %s:%d: %s", *self.upstream, exc)
                client.close()
                continue
            self._pump_tcp(client, ap)

    def _pump_tcp(self, client: socket.socket, ap: socket.socket) -> None:
        bufs = {client: bytearray(), ap: bytearray()}
        other = {client: ap, ap: client}
        way = {client: "uplink", ap: "downlink"}
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([client, ap], [], [], 0.1)
                for s in ready:
                    data = s.recv(65536)
                    if not data:
                        return
                    bufs[s] += data
                    for frame in split_frames(bufs[s]):
                        self._forward(frame, way[s], other[s].sendall)
        except OSError:
            return
        finally:
            client.close()
            ap.close()

    def _run_udp(self) -> None:
        ap_addr = link_addr = None
        while not self._stop.is_set():
            ready, _, _ = select.select([self._ap, self._front], [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self._ap:
                    ap_addr = addr
                    if link_addr is not None:
                        self._forward(data, "downlink", lambda d: self._front.sendto(d, link_addr))
                else:
                    link_addr = addr
                    if ap_addr is not None:
                        self._forward(data, "uplink", lambda d: self._ap.sendto(d, ap_addr))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for name in ("_listen", "_ap", "_front"):
            sock = getattr(self, name, None)
            if sock is not None:
                sock.close()
