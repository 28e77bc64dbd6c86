"""Parse a flight-link URL the way pymavlink's `mavutil.mavlink_connection` reads it, but fail clearly.

mavutil takes `udpin:HOST:PORT` (listen), `udpout:HOST:PORT` (send to), `udp:HOST:PORT` (legacy: listen),
`udpbcast:HOST:PORT` (broadcast), `tcp:HOST:PORT` (connect), `tcpin:HOST:PORT` (listen), a bare `HOST:PORT`
(udp, listen) and a serial device (`/dev/ttyACM0`, `/dev/ttyUSB0,57600`, `COM3`, `COM3,115200`). It raises
raw ValueErrors or socket errors for anything else, or tries to open `nonsense` as a serial port. This module
checks the string before any socket is opened and raises `ConfigError` naming what is wrong and what to write.

A leaf module: imports only the standard library and `neo_flight.errors` (re-exported by `neo_flight.config`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from neo_flight.errors import ConfigError

__all__ = ["LinkUrl", "parse_link_url", "NETWORK_SCHEMES", "LISTEN_SCHEMES"]

#: Schemes followed by HOST:PORT (mavutil.mavlink_connection's prefixes for UDP and TCP).
NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
#: Schemes that bind a local socket: port 0 (any free port) and an empty host (all interfaces) are fine.
LISTEN_SCHEMES = ("udpin", "udp", "tcpin")
#: Shown in every error message.
_EXAMPLES = "udpin:0.0.0.0:14550, udpout:127.0.0.1:14550, tcp:127.0.0.1:5760, /dev/ttyACM0 or /dev/ttyUSB0,57600"
_HOST_LABEL = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?$")
_COM_PORT = re.compile(r"^COM[1-9][0-9]{0,2}$", re.IGNORECASE)


@dataclass(frozen=True)
class LinkUrl:
    """A parsed link URL. Network links have host and port; serial links have device (and baud when given)."""

    scheme: str  # one of NETWORK_SCHEMES, or "serial"
    host: str | None
    port: int | None
    raw: str
    device: str | None = None
    baud: int | None = None

    @property
    def is_serial(self) -> bool:
        return self.scheme == "serial"

    @property
    def listens(self) -> bool:
        """True when the link binds a local socket and waits for the vehicle (udpin, udp, tcpin)."""
        return self.scheme in LISTEN_SCHEMES


def _fail(raw: str, why: str) -> ConfigError:
    return ConfigError(f"link URL {raw!r}: {why}; write it as mavutil takes it, e.g. {_EXAMPLES}")


def _check_host(raw: str, host: str, scheme: str) -> str:
    if host == "":
        if scheme in LISTEN_SCHEMES:
            return host  # bind all interfaces
        raise _fail(raw, f"{scheme}: needs a host to send to")
    if re.fullmatch(r"[0-9.]+", host):
        parts = host.split(".")
        if len(parts) != 4 or any(p == "" or int(p) > 255 or (len(p) > 1 and p[0] == "0") for p in parts):
            raise _fail(raw, f"host {host!r} is not an IPv4 address (four numbers 0-255, e.g. 192.168.1.10)")
        return host
    if len(host) > 253 or not all(_HOST_LABEL.match(label) for label in host.split(".")):
        raise _fail(raw, f"host {host!r} is not an IPv4 address or host name (IPv6 is not supported by mavutil)")
    return host


def _check_port(raw: str, text: str, scheme: str) -> int:
    if not re.fullmatch(r"[0-9]{1,5}", text):
        raise _fail(raw, f"port {text!r} is not a number" if text else "the port is missing (HOST:PORT)")
    port = int(text)
    low = 0 if scheme in LISTEN_SCHEMES else 1
    if not low <= port <= 65535:
        raise _fail(raw, f"port {port} is out of range {low}-65535")
    return port


def _parse_network(raw: str, scheme: str, rest: str) -> LinkUrl:
    if rest.startswith("//"):
        raise _fail(raw, f"no '//' after '{scheme}:' (mavutil strings are {scheme}:HOST:PORT)")
    parts = rest.split(":")
    if len(parts) != 2:
        raise _fail(raw, f"{scheme}: expects HOST:PORT, got {rest!r}")
    host = _check_host(raw, parts[0], scheme)
    return LinkUrl(scheme=scheme, host=host, port=_check_port(raw, parts[1], scheme), raw=raw)


def _parse_serial(raw: str, text: str) -> LinkUrl:
    device, sep, baud_text = text.partition(",")
    if not (device.startswith("/") and len(device) > 1) and not _COM_PORT.match(device):
        raise _fail(raw, "not a known scheme (udpin:, udpout:, udp:, udpbcast:, tcp:, tcpin:) "
                         "nor a serial device (/dev/ttyACM0, COM3)")
    baud = None
    if sep:
        if not re.fullmatch(r"[0-9]{1,8}", baud_text) or int(baud_text) <= 0:
            raise _fail(raw, f"serial baud {baud_text!r} is not a positive integer (e.g. 57600, 115200)")
        baud = int(baud_text)
    return LinkUrl(scheme="serial", host=None, port=None, raw=raw, device=device, baud=baud)


def parse_link_url(url: str) -> LinkUrl:
    """Parse `url` (see the module docstring); raises `ConfigError` saying what is wrong and what to write."""
    if not isinstance(url, str):
        raise ConfigError(f"link URL: got {url!r}, expected a string such as {_EXAMPLES}")
    text = url
    if not text.strip():
        raise _fail(url, "it is empty")
    if any(ch.isspace() or not ch.isprintable() for ch in text):
        raise _fail(url, "it contains spaces or control characters")
    head, colon, rest = text.partition(":")
    if colon and head.lower() in NETWORK_SCHEMES:
        return _parse_network(url, head.lower(), rest)
    if colon and re.fullmatch(r"[A-Za-z][A-Za-z0-9+.-]*", head) and not _looks_like_host(head, rest):
        if head.lower() in ("serial", "com") or text.startswith("/"):
            raise _fail(url, "a serial device is written without a scheme, baud after a comma (/dev/ttyUSB0,57600)")
        raise _fail(url, f"unknown scheme {head + ':'!r}")
    if colon and text.startswith("/"):
        raise _fail(url, "a serial device takes its baud after a comma, not a colon (/dev/ttyUSB0,57600)")
    if colon:  # bare HOST:PORT: mavutil opens it as udp (listening)
        return _parse_network(url, "udp", text)
    return _parse_serial(url, text)


def _looks_like_host(head: str, rest: str) -> bool:
    """`localhost:14550` or `gcs.local:14550` is a bare HOST:PORT (mavutil: udp), not a scheme."""
    return re.fullmatch(r"[0-9]{1,5}", rest) is not None
