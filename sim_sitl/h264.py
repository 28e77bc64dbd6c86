"""H.264 for simulated cameras: libx264 through PyAV, sent as a Tello sends it (raw Annex-B over UDP).

OpenCV's wheel only writes mp4v/MJPG, so the emulator encodes with PyAV (libx264, zerolatency,
ultrafast, a keyframe every `gop` frames, SPS/PPS in band) and splits the byte stream into
datagrams of at most 1460 bytes. A reader (`cv2.VideoCapture("udp://...")`) decodes from the
first keyframe on.
"""
from __future__ import annotations

import socket
from fractions import Fraction
from typing import Iterator

import numpy as np

from neo_flight.errors import InvalidInputError

__all__ = ["H264Encoder", "packetize", "H264UdpSender", "MAX_DATAGRAM"]

#: The largest video datagram (fits an Ethernet/Wi-Fi MTU with IP and UDP headers).
MAX_DATAGRAM = 1460


class H264Encoder:
    """BGR frames -> Annex-B H.264 bytes (libx264, low latency)."""

    def __init__(self, width: int = 960, height: int = 720, fps: float = 30.0, gop: int = 30) -> None:
        import av  # optional dependency: only simulated video needs it

        if width <= 0 or height <= 0 or width % 2 or height % 2:
            raise InvalidInputError(f"H.264 frame size must be positive and even, got {width}x{height}")
        self.width, self.height = int(width), int(height)
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = self.width, self.height
        ctx.pix_fmt = "yuv420p"
        rate = Fraction(fps).limit_denominator(1000)
        ctx.time_base = 1 / rate
        ctx.framerate = rate
        ctx.gop_size = int(gop)
        ctx.options = {"preset": "ultrafast", "tune": "zerolatency", "g": str(int(gop)),
                       "keyint_min": str(int(gop)), "bf": "0"}
        ctx.open()
        self._av = av
        self._ctx = ctx
        self._pts = 0

    def encode(self, image: np.ndarray) -> bytes:
        """One BGR frame (resized if needed) -> the bytes of its packet(s)."""
        if image.ndim != 3 or image.shape[2] != 3:
            raise InvalidInputError(f"expected an HxWx3 BGR image, got shape {image.shape}")
        if image.shape[:2] != (self.height, self.width):
            import cv2

            image = cv2.resize(image, (self.width, self.height))
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(image, dtype=np.uint8), format="bgr24")
        frame.pts = self._pts
        self._pts += 1
        return b"".join(bytes(p) for p in self._ctx.encode(frame))

    def flush(self) -> bytes:
        return b"".join(bytes(p) for p in self._ctx.encode(None))


def packetize(data: bytes, size: int = MAX_DATAGRAM) -> Iterator[bytes]:
    """Split a byte stream into datagrams of at most `size` bytes."""
    for i in range(0, len(data), size):
        yield data[i:i + size]


class H264UdpSender:
    """Encode frames and send them to a UDP address as raw H.264 (the Tello's video format)."""

    def __init__(self, address: tuple[str, int], width: int = 960, height: int = 720, fps: float = 30.0,
                 gop: int = 30, sock: socket.socket | None = None) -> None:
        self.address = address
        self.encoder = H264Encoder(width, height, fps, gop)
        self._own_sock = sock is None
        self._sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frames = 0
        self.datagrams = 0

    def send(self, image: np.ndarray) -> int:
        """Encode and send one frame; returns the bytes sent."""
        data = self.encoder.encode(image)
        for chunk in packetize(data):
            try:
                self._sock.sendto(chunk, self.address)
                self.datagrams += 1
            except OSError:
                pass  # nobody listening (or a full buffer): video over UDP is best-effort
        self.frames += 1
        return len(data)

    def close(self) -> None:
        if self._own_sock:
            self._sock.close()
