"""NHWC disparity networks (PyDNet and the like): input size, preprocessing, disparity and metric depth.

Convention of the `pydnet` kind (checked on PyDNet's KITTI weights, `im0` [N, H, W, 3] ->
[N, H, W, 2]): RGB / 255 with no mean/std, channels last; H and W free but multiples of 64;
the output's channel 0 is the disparity as a fraction of the image width (0.3 * sigmoid).
Any network with that convention works under the same kind: a disparity in fractions of the
width does not depend on the input size, so the frame is resized to a size whose sides are
multiples of 64 and whose aspect is the frame's (squashing a 3.3:1 KITTI frame into a square
hurts such networks).

Metric depth from a stereo-trained disparity: depth = B * fx / (W_orig * disp), with B the
stereo baseline the network was trained on (0.54 m for KITTI) and W_orig the width of the
frame the disparity refers to. That is the network's own scale: the uncalibrated baseline that
Neo's calibrated (m, s) must beat.
"""
from __future__ import annotations

import cv2
import numpy as np

from neo_flight.errors import ModelError
from neo_flight.perception.resize_cache import shared_resize

__all__ = ["NHWC_KINDS", "SIDE_MULTIPLE", "KITTI_STEREO_BASELINE_M", "DEFAULT_PIXELS", "nhwc_input_size",
           "NhwcPreprocess",
           "disparity_plane", "stereo_metric_depth"]

#: Depth kinds whose network takes channels-last RGB/255 and gives a disparity (fraction of the width).
NHWC_KINDS = ("pydnet",)
#: Both input sides must be multiples of this (PyDNet's six 2x pyramid levels).
SIDE_MULTIPLE = 64
#: KITTI's stereo baseline (m): the scale of disparities learnt from KITTI stereo pairs.
KITTI_STEREO_BASELINE_M = 0.54
#: Default input pixel count: PyDNet's KITTI size 640x192 (about 104 ms on a 2-core x86 CPU),
#: at each frame's own aspect: KITTI 1242x375 -> 640x192, 1280x720 -> 448x256, 960x720 -> 384x320.
DEFAULT_PIXELS = 640 * 192


def nhwc_input_size(frame_w: int, frame_h: int, width: int | None = None) -> tuple[int, int]:
    """(w, h): `width` (default: the width that gives `DEFAULT_PIXELS` at the frame's aspect) rounded
    to a multiple of 64, and the height the frame's aspect gives, rounded to 64."""
    if frame_w <= 0 or frame_h <= 0:
        raise ModelError(f"frame size must be positive, got {frame_w}x{frame_h}")
    if width is None:
        width = int(np.sqrt(DEFAULT_PIXELS * frame_w / frame_h))
    w = max(SIDE_MULTIPLE, int(np.floor(width / SIDE_MULTIPLE + 0.5)) * SIDE_MULTIPLE)
    h = max(SIDE_MULTIPLE, int(np.floor(w * frame_h / frame_w / SIDE_MULTIPLE + 0.5)) * SIDE_MULTIPLE)
    return w, h


class NhwcPreprocess:
    """BGR uint8 frame -> [1, H, W, 3] float32 RGB / 255, in a reused buffer (valid until the next call).

    `fixed` (w, h) stretches every frame to that size; otherwise the size follows each frame's
    aspect at `width`, or at `DEFAULT_PIXELS` when width is None (see `nhwc_input_size`).
    """

    def __init__(self, width: int | None = None, fixed: tuple[int, int] | None = None) -> None:
        if fixed is not None and (fixed[0] % SIDE_MULTIPLE or fixed[1] % SIDE_MULTIPLE or min(fixed) <= 0):
            raise ModelError(f"an NHWC disparity network needs input sides that are multiples of {SIDE_MULTIPLE}, "
                             f"got {fixed[0]}x{fixed[1]}")
        self.width, self.fixed = (None if width is None else int(width)), fixed
        self._sizes: dict[tuple[int, int], tuple[int, int]] = {}
        self._blob: np.ndarray | None = None

    def size_for(self, frame_w: int, frame_h: int) -> tuple[int, int]:
        if self.fixed is not None:
            return self.fixed
        key = (frame_w, frame_h)
        if key not in self._sizes:
            self._sizes[key] = nhwc_input_size(frame_w, frame_h, self.width)
        return self._sizes[key]

    def __call__(self, image: np.ndarray) -> np.ndarray:
        h0, w0 = image.shape[:2]
        w, h = self.size_for(w0, h0)
        if self._blob is None or self._blob.shape[1:3] != (h, w):
            self._blob = np.empty((1, h, w, 3), np.float32)
        resized = image if (w0, h0) == (w, h) else shared_resize(image, (w, h))
        # BGR -> RGB in uint8 first: the float conversion then reads contiguously (0.06 ms against 0.26 ms
        # through a reversed channel view at 448x256, the same values)
        rgb = cv2.cvtColor(np.ascontiguousarray(resized), cv2.COLOR_BGR2RGB)
        np.multiply(rgb, np.float32(1.0 / 255.0), out=self._blob[0], casting="unsafe")
        return self._blob


def disparity_plane(out: np.ndarray, path: object, in_w: int, in_h: int) -> np.ndarray:
    """Channel 0 of an [1, H, W, C] disparity output (H, W at about the input's size)."""
    if out.ndim != 4 or out.shape[0] != 1 or out.shape[3] < 1 or out.shape[3] > 4:
        raise ModelError(f"{path}: an NHWC disparity output must be [1, H, W, C] with C <= 4, got {list(out.shape)}")
    h, w = out.shape[1:3]
    ratio = (w / h) / (in_w / in_h)
    if h * w * 64 < in_w * in_h or not 0.5 <= ratio <= 2.0:
        raise ModelError(f"{path}: disparity output {list(out.shape)} is not a map of the {in_w}x{in_h} input")
    return out[0, :, :, 0]


def stereo_metric_depth(disp: np.ndarray, fx_px: float, frame_w: int, stereo_constant: float,
                        eps: float = 1e-6) -> np.ndarray:
    """The network's own metric depth (m): stereo_constant * fx / (W_orig * disp), float32."""
    if not (fx_px > 0 and frame_w > 0 and stereo_constant > 0):
        raise ModelError(f"metric depth needs fx > 0, a frame width > 0 and a stereo constant > 0, got "
                         f"fx={fx_px}, width={frame_w}, constant={stereo_constant}")
    scale = np.float32(stereo_constant * fx_px / float(frame_w))
    return scale / np.maximum(disp.astype(np.float32, copy=False), np.float32(eps))
