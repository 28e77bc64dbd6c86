"""Realistic depth-network errors: PyDNet's error structure on real KITTI frames, applied to the truth.

`RealisticDepthModel` wraps the simulated network (`SimDepthModel`, the same disparity conversion,
scene scale, drift, flicker, glints and edge blur, re-parameterised below) and first distorts the
renderer's true depth in log space:

    log d' = log d0 + b (log d - log d0) + sigma_smooth S(t) + sigma_iid M(t) + low_bias L(y)

- b: compressive non-linearity; S: a smooth scale field over the image (coarse cells) that drifts;
  M: finer structured error that changes from frame to frame; L: the lowest quarter of the image
  (near, low surfaces) reads nearer. The disparity blur (`blur_px`) bleeds foreground depth into
  the background at edges and background into thin objects (it is a blur in disparity).
Measured (`PYDNET_FIT`, `python -m sim_sitl.realistic.fit_pydnet`): PyDNet (192x640) against
projected Velodyne on KITTI 000000, 000001, 000002, 000004, 000005, 000006, 000008 (3-80 m),
mean of the per-frame `DepthErrorStats`. Three still frames give no time series: the drift period,
the frame-to-frame change of M and the flicker are ASSUMPTIONS, named `ASSUMED_*`.
"""
from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from neo_flight.types import DepthMap, Frame
from sim_sitl.realistic.depth_stats import CELLS
from sim_sitl.sim_perception import DepthParams, SimDepthModel, truth_of

__all__ = ["PYDNET_FIT", "RealisticDepthModel", "realistic_depth_params"]

#: PyDNet vs LiDAR on the 7 shared KITTI frames with LiDAR (fit_pydnet, pooled over frames;
#: onnxruntime 1.32, 640x192 input). Spearman per frame 0.73-0.94.
PYDNET_FIT = {
    "spearman": 0.874, "compress_b": 0.908, "abs_rel": 0.269, "sigma_smooth": 0.199,
    "sigma_iid": 0.234, "low_bias": -0.063, "edge_ratio": 1.65,
}
#: ASSUMED: the smooth scale field turns over in this long (clouds, exposure, a new view), s.
ASSUMED_DRIFT_PERIOD_S = 20.0
#: ASSUMED: frame-to-frame random walk of the fine error's phase (rad per frame; ~0.5 s memory at 30 fps).
ASSUMED_FINE_STEP_RAD = 0.25
#: ASSUMED: per-frame flicker of the whole map's scale (fraction); drift of the scene scale (fraction).
ASSUMED_FLICKER_FRAC = 0.02
ASSUMED_DRIFT_FRAC = 0.03
#: Disparity box blur at 640 px width: chosen so the simulated edge_ratio matches PyDNet's (the test).
BLEED_PX_AT_640 = 5
#: The applied low-row step is this many times the measured low_bias: in the sim the lowest rows are
#: near ground, whose error the log-log slope partly absorbs; 4x makes the measured value match (the test).
LOW_GAIN = 4.0
#: Pivot of the compressive curve, m: the middle of the 2-4 m follow band (Neo's calibration range).
PIVOT_M = 3.0


def realistic_depth_params(p: DepthParams) -> DepthParams:
    """The ideal model's parameters re-fitted: the per-pixel noise is carried by the fields here."""
    scenes = {k: dataclasses.replace(v, noise=0.0) for k, v in p.scenes.items()}
    blur = max(1, int(round(BLEED_PX_AT_640 * p.size[0] / 640)))
    return dataclasses.replace(p, scenes=scenes, flicker_frac=ASSUMED_FLICKER_FRAC, drift_frac=ASSUMED_DRIFT_FRAC,
                               blur_px=blur)


def _field(rng: np.random.Generator, cells: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    coarse = rng.standard_normal(cells).astype(np.float32)
    f = cv2.resize(coarse, size, interpolation=cv2.INTER_CUBIC)
    f -= f.mean()
    f /= max(1e-6, float(f.std()))
    return f


class RealisticDepthModel:
    """`SimDepthModel` fed a depth distorted the way PyDNet's is (module doc)."""

    def __init__(self, params: DepthParams | None = None, seed: int = 0, fit: dict | None = None) -> None:
        base = params if params is not None else DepthParams()
        self.inner = SimDepthModel(realistic_depth_params(base), seed=seed)
        self.size = self.inner.size
        self.fit = dict(PYDNET_FIT if fit is None else fit)
        #: The pipeline reads a network's own inference time from here (none: a simulated network).
        self.last_timings: dict[str, float] = {}
        w, h = self.size
        rng = np.random.default_rng([int(seed), 303])
        self._rng = rng
        self._smooth = [_field(rng, CELLS, (w, h)) for _ in range(2)]
        fine_cells = (max(2, h // 8), max(2, w // 8))
        self._fine = [_field(rng, fine_cells, (w, h)) for _ in range(2)]
        self._psi = float(rng.uniform(0, 2 * math.pi))
        self._phase = float(rng.uniform(0, 2 * math.pi))
        rows = (np.arange(h, dtype=np.float32) + 0.5) / h
        low = 1.0 / (1.0 + np.exp(-(rows - 0.75) / 0.02))
        low_col = (low[:, None] * np.float32(LOW_GAIN * self.fit["low_bias"])).astype(np.float32)
        # stored at full size: adding a (h, w) array is twice as fast as broadcasting a (h, 1) column
        self._low = np.ascontiguousarray(np.broadcast_to(low_col, (h, w)))
        self._floor = np.full((h, w), 1e-3, dtype=np.float32)  # np.maximum against an array: faster than a scalar
        # Work buffers reused every frame: a fresh 0.5 MB array per operation costs more than the arithmetic
        # (allocation and first touch). Only `infer` uses them; what it returns is always a new array.
        self._buf_err = np.empty((h, w), dtype=np.float32)
        self._buf_tmp = np.empty((h, w), dtype=np.float32)
        self._buf_log = np.empty((h, w), dtype=np.float32)

    def log_error(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """The additive log-depth error field at time t (advances the frame-to-frame part); into `out` when
        given (float32, the model's size), else a new array."""
        f = self.fit
        ph = 2 * math.pi * t / ASSUMED_DRIFT_PERIOD_S + self._phase
        self._psi += ASSUMED_FINE_STEP_RAD * float(self._rng.standard_normal())
        a, b = np.float32(f["sigma_smooth"] * math.cos(ph)), np.float32(f["sigma_smooth"] * math.sin(ph))
        c, d = np.float32(f["sigma_iid"] * math.cos(self._psi)), np.float32(f["sigma_iid"] * math.sin(self._psi))
        # the same float32 products and sums, in the same order, as s0*a + s1*b + f0*c + f1*d + low
        err = np.multiply(self._smooth[0], a, out=out)
        tmp = self._buf_tmp
        for field, k in ((self._smooth[1], b), (self._fine[0], c), (self._fine[1], d)):
            np.multiply(field, k, out=tmp)
            err += tmp
        err += self._low
        return err

    def distort(self, depth: np.ndarray, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """True depth (m) -> the depth the network 'sees' before the disparity conversion; into `out` when
        given (float32, depth's shape), else a new array."""
        b = np.float32(self.fit["compress_b"])
        same = self._floor.shape == depth.shape
        floor = self._floor if same else np.float32(1e-3)
        logd = np.maximum(depth, floor, out=out)
        logd /= np.float32(PIVOT_M)
        np.log(logd, out=logd)
        logd *= b
        logd += self.log_error(t, out=self._buf_err if same else None)
        np.exp(logd, out=logd)
        logd *= np.float32(PIVOT_M)
        return logd

    def infer(self, frame: Frame) -> DepthMap:
        truth = truth_of(frame)
        depth = truth.depth
        if depth.shape[::-1] != self.size:
            depth = cv2.resize(depth, self.size, interpolation=cv2.INTER_NEAREST)
            truth = dataclasses.replace(truth, ids=cv2.resize(truth.ids, self.size, interpolation=cv2.INTER_NEAREST),
                                        vest_mask=cv2.resize(truth.vest_mask.astype(np.uint8), self.size,
                                                             interpolation=cv2.INTER_NEAREST).astype(bool))
        # the distorted depth lives in a work buffer: the inner model only reads it (its outputs are new arrays)
        buf = self._buf_log if depth.shape == self._buf_log.shape else None
        seen = dataclasses.replace(truth, depth=self.distort(depth, truth.t, out=buf))
        return self.inner.infer(dataclasses.replace(frame, meta={**frame.meta, "truth": seen}))
