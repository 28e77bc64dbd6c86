"""Resize-and-pad preprocessing into a reused NCHW float32 buffer, and the exact inverse mapping.

Ultralytics letterboxes centred with pad 114, YOLOX top-left with pad 114, FastestDet and the
depth networks stretch to the input size. The pad region of the buffer is written only when the
frame size changes, so a steady stream pays for the image pixels alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from neo_flight.errors import InvalidInputError
from neo_flight.perception.resize_cache import shared_resize

__all__ = ["LetterboxMeta", "Letterbox", "as_bgr_image"]


def as_bgr_image(frame: object) -> np.ndarray:
    """The BGR uint8 HxWx3 image of a `Frame` or ndarray; `InvalidInputError` otherwise."""
    image = getattr(frame, "image", frame)
    if image is None:
        raise InvalidInputError("frame has no image: this detector needs pixels")
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise InvalidInputError(f"expected a BGR image of shape HxWx3, got {type(image).__name__} {shape}")
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise InvalidInputError(f"image too small: {image.shape[1]}x{image.shape[0]}")
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


@dataclass(frozen=True)
class LetterboxMeta:
    """How a frame was placed on the network canvas: x_in = x_frame * scale_x + pad_x."""

    frame_width: int
    frame_height: int
    scale_x: float
    scale_y: float
    pad_x: int
    pad_y: int

    def to_frame(self, xyxy: np.ndarray) -> np.ndarray:
        """Nx4 boxes in network-input pixels -> frame pixels, clipped to the frame."""
        out = np.empty_like(xyxy, dtype=np.float64)
        out[:, 0] = (xyxy[:, 0] - self.pad_x) / self.scale_x
        out[:, 2] = (xyxy[:, 2] - self.pad_x) / self.scale_x
        out[:, 1] = (xyxy[:, 1] - self.pad_y) / self.scale_y
        out[:, 3] = (xyxy[:, 3] - self.pad_y) / self.scale_y
        np.clip(out[:, 0::2], 0.0, self.frame_width, out=out[:, 0::2])
        np.clip(out[:, 1::2], 0.0, self.frame_height, out=out[:, 1::2])
        return out


class Letterbox:
    """Frame -> [1, 3, H, W] float32 blob. mode: "centre" | "topleft" (keep aspect, pad) | "stretch".

    Pixel value v becomes (v * scale - mean[c]) / std[c], channels in RGB order when `rgb`.
    The returned blob is a reused buffer, valid until the next call.
    """

    def __init__(self, width: int, height: int, *, mode: str = "centre", pad_value: float = 114.0,
                 rgb: bool = True, scale: float = 1.0 / 255.0,
                 mean: tuple[float, float, float] | None = None,
                 std: tuple[float, float, float] | None = None) -> None:
        if mode not in ("centre", "topleft", "stretch"):
            raise InvalidInputError(f"letterbox mode must be centre, topleft or stretch, got {mode!r}")
        self.width, self.height, self.mode, self.rgb = int(width), int(height), mode, rgb
        mean_a = np.zeros(3) if mean is None else np.asarray(mean, float)
        std_a = np.ones(3) if std is None else np.asarray(std, float)
        # Fold normalisation into one multiply-add per channel.
        self._mul = (scale / std_a).astype(np.float32)
        self._add = (-mean_a / std_a).astype(np.float32)
        self._pad = (pad_value * self._mul + self._add).astype(np.float32)
        self._blob = np.empty((1, 3, self.height, self.width), np.float32)
        self._key: tuple | None = None

    def geometry(self, w: int, h: int) -> tuple[int, int, int, int]:
        """(new_w, new_h, pad_x, pad_y) for a w x h frame."""
        if self.mode == "stretch":
            return self.width, self.height, 0, 0
        r = min(self.width / w, self.height / h)
        nw, nh = max(1, int(round(w * r))), max(1, int(round(h * r)))
        if self.mode == "topleft":
            return nw, nh, 0, 0
        # Ultralytics: round(d - 0.1) on the left/top so odd padding puts the extra pixel right/bottom.
        px = int(round((self.width - nw) / 2 - 0.1))
        py = int(round((self.height - nh) / 2 - 0.1))
        return nw, nh, max(px, 0), max(py, 0)

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, LetterboxMeta]:
        h, w = image.shape[:2]
        nw, nh, px, py = self.geometry(w, h)
        key = (nw, nh, px, py)
        blob = self._blob
        if key != self._key:
            for c in range(3):
                blob[0, c].fill(self._pad[c])
            self._key = key
        if (nw, nh) != (w, h):
            # INTER_LINEAR as Ultralytics and YOLOX resize (INTER_AREA is ~3x slower here).
            resized = shared_resize(image, (nw, nh))
        else:
            resized = image
        order = (2, 1, 0) if self.rgb else (0, 1, 2)
        planes = cv2.split(resized)  # contiguous planes: the float conversion then reads linearly
        for c, src in enumerate(order):
            dst = blob[0, c, py:py + nh, px:px + nw]
            np.multiply(planes[src], self._mul[c], out=dst, casting="unsafe")
            if self._add[c] != 0.0:
                dst += self._add[c]
        meta = LetterboxMeta(w, h, nw / w, nh / h, px, py)
        return blob, meta
