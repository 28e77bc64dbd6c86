"""Monocular depth networks on onnxruntime: Monodepth2 and MiDaS-style conventions.

`infer(frame)` returns a `DepthMap` at the network's resolution with the frame size it maps to
(the frame is stretched to the input size, no letterbox, so `DepthMap.to_map` is exact).
`raw` keeps the network's output; `scores` is the depth-like score the paper calibrates
(larger = farther):

- monodepth2: RGB in [0, 1]; the sigmoid disparity goes through Monodepth2's own
  `disp_to_depth` (min/max depth, 0.1 and 100 m by default): depth = 1 / (1/max + (1/min - 1/max) * disp).
- midas: ImageNet-normalised RGB; the output is relative inverse depth with an unknown scale and
  shift, and scores are its reciprocal. Because of that unknown shift, the paper's linear
  calibration d = m * score + s is only an approximation for MiDaS-style models.
- pydnet (any NHWC disparity network, see `depth_kinds`): channels-last RGB / 255 at a size whose
  sides are multiples of 64 and whose aspect is the frame's; `raw` is channel 0 of the disparity
  (a fraction of the width), `scores` = 1 / disp; `metric_depth()` gives the network's own
  stereo scale, stereo_constant * fx / (W_orig * disp).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from neo_flight.errors import ModelError
from neo_flight.perception import depth_kinds as nhwc
from neo_flight.perception.letterbox import Letterbox, as_bgr_image
from neo_flight.perception.onnx_session import create_session, model_info, run_timed, static_dim
from neo_flight.types import DepthMap

__all__ = ["OnnxDepthModel", "disp_to_depth", "DEPTH_KINDS"]

DEPTH_KINDS = ("monodepth2", "midas") + nhwc.NHWC_KINDS
#: Input (w, h) used when the model's input is dynamic and no size is given (paper: 1024x320);
#: for NHWC kinds only the width counts (the height follows the frame's aspect).
_DEFAULT_SIZE = {"monodepth2": (1024, 320), "midas": (384, 384), "pydnet": (640, 192)}
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def disp_to_depth(disp: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    """Monodepth2's sigmoid disparity -> depth (its `layers.disp_to_depth`), float32."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp.astype(np.float32, copy=False)
    return np.reciprocal(scaled, dtype=np.float32)


class OnnxDepthModel:
    """A depth network; `infer(frame) -> DepthMap`.

    input_size (w, h) only for dynamic inputs. For the NHWC kinds (pydnet) `input_size` fixes the
    size (stretching every frame to it); without it the width is `input_width` and the height
    follows each frame's aspect, both multiples of 64; no `input_width` keeps PyDNet's KITTI pixel
    count (640x192) at the frame's aspect (1280x720 -> 448x256). `stereo_constant` is the
    baseline (m) of the stereo pairs the network learnt from: 0.54 for KITTI-trained weights.
    """

    def __init__(self, model_path: str | Path, *, kind: str = "monodepth2",
                 input_size: tuple[int, int] | None = None, min_depth: float = 0.1, max_depth: float = 100.0,
                 providers: Sequence[str] | None = None, threads: int | None = None,
                 inverse_eps: float = 1e-6, input_width: int | None = None,
                 stereo_constant: float = nhwc.KITTI_STEREO_BASELINE_M) -> None:
        if kind not in DEPTH_KINDS:
            raise ModelError(f"depth kind must be one of {DEPTH_KINDS}, got {kind!r}")
        if not 0 < min_depth < max_depth:
            raise ModelError(f"depth range needs 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
        if not stereo_constant > 0:
            raise ModelError(f"stereo_constant must be > 0 m, got {stereo_constant}")
        self.path, self.kind = Path(model_path), kind
        self.nhwc = kind in nhwc.NHWC_KINDS
        self.min_depth, self.max_depth, self.inverse_eps = float(min_depth), float(max_depth), float(inverse_eps)
        self.stereo_constant = float(stereo_constant)
        self.session = create_session(self.path, providers=providers, threads=threads)
        self.info = model_info(self.session, self.path)
        inp = self.info.inputs[0] if self.info.inputs else None
        ch_axis, layout = (3, "NHWC [1, H, W, 3]") if self.nhwc else (1, "NCHW [1, 3, H, W]")
        if inp is None or len(self.info.inputs) != 1 or len(inp.shape) != 4 or static_dim(inp.shape[ch_axis]) not in (3, None):
            got = [i.describe() for i in self.info.inputs]
            raise ModelError(f"{self.path}: expected one {layout} image input for a {kind} depth model, got {got}")
        if not self.nhwc and static_dim(inp.shape[3]) == 3 and static_dim(inp.shape[1]) is None:
            raise ModelError(f"{self.path}: input {inp.describe()} looks channels-last (NHWC), but a {kind} depth model "
                             f"takes NCHW [1, 3, H, W]; for an NHWC disparity network use kind "
                             f"{' or '.join(nhwc.NHWC_KINDS)}")
        self.input_name = inp.name
        # Monodepth2 exports of the depth decoder may expose several scales: ("disp", 0) is the first output.
        self.output_name = self.info.outputs[0].name
        h_axis, w_axis = (1, 2) if self.nhwc else (2, 3)
        dw, dh = input_size or _DEFAULT_SIZE[kind]
        if self.nhwc and input_width is not None and input_size is None:
            dw = int(input_width)
        self.input_w = static_dim(inp.shape[w_axis]) or int(dw)
        self.input_h = static_dim(inp.shape[h_axis]) or int(dh)
        if input_size is not None and (self.input_w, self.input_h) != tuple(input_size):
            raise ModelError(f"{self.path}: input_size {tuple(input_size)} does not match the model's static input "
                             f"{self.input_w}x{self.input_h}")
        if self.nhwc:
            static = static_dim(inp.shape[w_axis]) is not None and static_dim(inp.shape[h_axis]) is not None
            fixed = (self.input_w, self.input_h) if (input_size is not None or static) else None
            if fixed is None:  # probed (and reported) at a KITTI-like 10:3 aspect; frames get their own
                self.input_w, self.input_h = nhwc.nhwc_input_size(self.input_w, max(1, self.input_w * 3 // 10),
                                                                  self.input_w)
            self._pre = nhwc.NhwcPreprocess(input_width, fixed)
        elif kind == "monodepth2":
            self._pre = Letterbox(self.input_w, self.input_h, mode="stretch", rgb=True, scale=1 / 255.0)
        else:
            self._pre = Letterbox(self.input_w, self.input_h, mode="stretch", rgb=True, scale=1 / 255.0,
                                  mean=_IMAGENET_MEAN, std=_IMAGENET_STD)
        self._probe_in = (self.input_w, self.input_h)
        self._check_output(self._probe(), self._probe_in)
        self.last_timings: dict[str, float] = {}

    def input_size_for(self, frame_w: int, frame_h: int) -> tuple[int, int]:
        """The network input (w, h) a frame of that size is resized to."""
        if self.nhwc:
            return self._pre.size_for(frame_w, frame_h)
        return self.input_w, self.input_h

    def _probe(self) -> np.ndarray:
        shape = (1, self.input_h, self.input_w, 3) if self.nhwc else (1, 3, self.input_h, self.input_w)
        try:
            return self.session.run([self.output_name], {self.input_name: np.zeros(shape, np.float32)})[0]
        except Exception as exc:
            raise ModelError(f"{self.path}: a test run at input {self.input_w}x{self.input_h} failed: {exc}") from exc

    def _check_output(self, out: np.ndarray, in_wh: tuple[int, int]) -> np.ndarray:
        """The 2-D map of an output of shape [1, 1, H, W], [1, H, W] or [H, W] ([1, H, W, C] for NHWC kinds)."""
        if self.nhwc:
            return nhwc.disparity_plane(out, self.path, *in_wh)
        shape = out.shape
        if out.ndim == 4 and shape[0] == 1 and shape[1] == 1:
            m = out[0, 0]
        elif out.ndim == 3 and shape[0] == 1:
            m = out[0]
        elif out.ndim == 2:
            m = out
        else:
            raise ModelError(f"{self.path}: a {self.kind} depth output must be [1, 1, H, W] or [1, H, W], got {list(shape)}")
        # A depth map covers the input at (nearly) its resolution and aspect; a detector head does not.
        in_w, in_h = in_wh
        ratio = (m.shape[1] / m.shape[0]) / (in_w / in_h)
        if m.shape[0] * m.shape[1] * 64 < in_w * in_h or not 0.5 <= ratio <= 2.0:
            raise ModelError(f"{self.path}: depth output {list(shape)} is not a map of the "
                             f"{in_w}x{in_h} input: expected [1, 1, H, W] or [1, H, W] at about "
                             f"the input's size and aspect")
        return m

    def preprocess(self, frame: Any) -> tuple[np.ndarray, tuple[int, int]]:
        image = as_bgr_image(frame)
        if self.nhwc:
            return self._pre(image), (image.shape[1], image.shape[0])
        blob, meta = self._pre(image)
        return blob, (meta.frame_width, meta.frame_height)

    def infer_blob(self, blob: np.ndarray) -> np.ndarray:
        return self.session.run([self.output_name], {self.input_name: blob})[0]

    def postprocess(self, out: np.ndarray, frame_size: tuple[int, int]) -> DepthMap:
        in_wh = self.input_size_for(*frame_size)
        raw = np.array(self._check_output(out, in_wh), dtype=np.float32, copy=True)  # own it: ort may reuse buffers
        if self.kind == "monodepth2":
            scores = disp_to_depth(raw, self.min_depth, self.max_depth)
        else:
            scores = np.reciprocal(np.maximum(raw, self.inverse_eps), dtype=np.float32)
        return DepthMap(scores=scores, raw=raw, frame_width=frame_size[0], frame_height=frame_size[1])

    def infer(self, frame: Any) -> DepthMap:
        """The depth map of a `Frame` or BGR ndarray."""
        dm, self.last_timings = run_timed(self.preprocess, self.infer_blob, self.postprocess, frame)
        return dm

    def metric_depth(self, depth: DepthMap, fx_px: float) -> np.ndarray:
        """The network's own metric depth (m) at map resolution: stereo_constant * fx / (W_orig * disp).

        Only disparity kinds have it (their disparity is a fraction of the frame width W_orig);
        `fx_px` is the focal length of the frame the map was computed from.
        """
        if not self.nhwc:
            raise ModelError(f"{self.path}: a {self.kind} model has no stereo metric scale; metric_depth() needs a "
                             f"disparity kind ({', '.join(nhwc.NHWC_KINDS)})")
        return nhwc.stereo_metric_depth(depth.raw, fx_px, depth.frame_width, self.stereo_constant, self.inverse_eps)
