"""Ground-view settings: where the page is served (`--view [[HOST:]PORT]`) and how the camera streams."""
from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from neo_flight.errors import NeoFlightError

__all__ = ["ViewError", "ViewOptions", "DEFAULT_HOST", "DEFAULT_PORT", "parse_view_address", "page_urls",
           "is_loopback"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class ViewError(NeoFlightError):
    """The ground view cannot be served (bad address, port taken, aiohttp missing)."""


@dataclass(frozen=True)
class ViewOptions:
    """How the server streams the camera; a browser may ask for less with ?fps=&width=&quality=."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    #: Default MJPEG rate, frames per second (a field Wi-Fi link carries 10 fps at 640 px easily).
    stream_fps: float = 10.0
    #: Ceiling on what a browser may ask for, frames per second.
    max_fps: float = 30.0
    #: Default JPEG width, px (height keeps the camera's aspect).
    stream_width: int = 640
    jpeg_quality: int = 70
    #: A browser that takes longer than this to accept one frame is disconnected, s.
    write_timeout_s: float = 10.0
    #: Distance history and recent track shown on the page, s.
    history_s: float = 30.0
    #: Cues kept for the cue log.
    cue_log: int = 50


def parse_view_address(value: str | None) -> tuple[str, int]:
    """`--view` value -> (host, port): "" or None -> 127.0.0.1:8765, "8000", "0.0.0.0:8000", "[::]:8000"."""
    text = (value or "").strip()
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, port_text = DEFAULT_HOST, text
    if text.startswith("["):  # [IPv6]:PORT
        end = text.find("]")
        if end < 0:
            raise ViewError(f"--view {value!r}: an IPv6 host needs brackets, e.g. [::1]:8765")
        host, port_text = text[1:end], text[end + 1:].lstrip(":") or str(DEFAULT_PORT)
    elif ":" in text:
        host, port_text = text.rsplit(":", 1)
        port_text = port_text or str(DEFAULT_PORT)
    elif not text.isdigit():
        host, port_text = text, str(DEFAULT_PORT)  # a bare host name
    if not host:
        raise ViewError(f"--view {value!r}: empty host; use [[HOST:]PORT], e.g. 0.0.0.0:8765")
    try:
        port = int(port_text)
    except ValueError:
        raise ViewError(f"--view {value!r}: port {port_text!r} is not a number; use [[HOST:]PORT], "
                        "e.g. 8765 or 0.0.0.0:8765") from None
    if not 0 <= port <= 65535:
        raise ViewError(f"--view {value!r}: port must be 0..65535")
    return host, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _local_addresses() -> list[str]:
    """This machine's IPv4 addresses other than loopback, as far as its name resolves (no traffic sent)."""
    out: list[str] = []
    try:
        infos = socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)
    except OSError:
        return out
    for info in infos:
        addr = str(info[4][0])
        if addr not in out and not is_loopback(addr):
            out.append(addr)
    return out


def page_urls(host: str, port: int, token: str) -> list[str]:
    """The page's URLs (with the stop token) to print: one per address a browser can use."""
    def url(h: str) -> str:
        h = f"[{h}]" if ":" in h else h
        return f"http://{h}:{port}/?token={token}"

    if host in ("0.0.0.0", "", "::"):
        return [url("127.0.0.1")] + [url(a) for a in _local_addresses()]
    return [url(host)]
