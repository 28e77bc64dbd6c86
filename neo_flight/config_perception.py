"""Config sections for perception: the camera, the networks, the hazard vest's colours and the estimators.

Part of `neo_flight.config` (which re-exports every name and registers the validators below).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from neo_flight.config_fields import F

__all__ = ["CameraConfig", "ModelsConfig", "VestConfig", "RecalibrationConfig", "EstimationConfig",
           "validate_models", "validate_vest"]


@dataclass(frozen=True)
class CameraConfig:
    """The drone's camera: source, size, field of view, mounting pitch."""

    source: str = "0"  # device index, file, URL, image folder or "tello"
    width: int = F(960, lo=1)
    height: int = F(720, lo=1)
    fov_deg: float = F(82.6, lo=1.0, hi=179.0, doc="Tello: 82.6 deg diagonal")
    fov_axis: str = F("diagonal", choices=("diagonal", "horizontal", "vertical"))
    #: Explicit intrinsics override the FoV when fx is given.
    fx: float | None = F(None, lo=0.0, lo_open=True)
    fy: float | None = F(None, lo=0.0, lo_open=True)
    cx: float | None = None
    cy: float | None = None
    #: Camera pitch below the horizon, rad (positive down). The Tello's camera is level.
    pitch_rad: float = F(0.0, lo=-math.pi / 2, hi=math.pi / 2)
    fps: float = F(30.0, lo=0.0, lo_open=True)
    read_timeout_s: float = F(1.0, lo=0.0, lo_open=True)


@dataclass(frozen=True)
class ModelsConfig:
    """Perception networks (never downloaded: paths to files the user brings)."""

    detector: str | None = None
    detector_layout: str = F("auto", choices=("auto", "yolov8", "yolox", "fastestdet"))
    detector_input_size: int | None = F(None, lo=32)
    detector_conf: float = F(0.25, lo=0.0, hi=1.0)
    detector_iou: float = F(0.45, lo=0.0, hi=1.0)
    depth: str | None = None
    depth_kind: str = F("monodepth2", choices=("monodepth2", "midas", "pydnet"))
    depth_min_m: float = F(0.1, lo=0.0, lo_open=True)
    depth_max_m: float = F(100.0, lo=0.0, lo_open=True)
    #: pydnet (NHWC disparity) kinds: input width, a multiple of 64; the height follows the frame's aspect;
    #: None keeps PyDNet's KITTI pixel count 640x192 at the frame's aspect (1280x720 -> 448x256).
    depth_input_width: int | None = F(None, lo=64)
    #: Stereo baseline (m) a disparity network learnt from: its own metric scale (0.54 = KITTI).
    depth_stereo_constant: float = F(0.54, lo=0.0, lo_open=True)
    #: Run the depth network at most this often (s; 0 = every frame); estimates carry the map's age.
    depth_interval_s: float = F(0.0, lo=0.0)
    #: Run the depth network in its own thread on the newest frame, at its own rate.
    depth_thread: bool = False
    #: Tiled detection for small obstacles: tile side in frame px (0 = whole frame only).
    detector_tile_px: int = F(0, lo=0)
    detector_tile_overlap: float = F(0.25, lo=0.0, hi=0.9)
    #: Each tile runs once per this interval (s), spread over the frames (0 = every tile, every frame);
    #: the whole frame runs every frame. 0.2 s refreshes obstacles at the 5 Hz they need: YOLOX-nano + PyDNet
    #: with 320-px tiles on 2 cores gave VIP estimates at 8.4 Hz with every tile every frame, 26 Hz with 0.2 s.
    detector_tile_interval_s: float = F(0.2, lo=0.0)
    #: "vest" finds the VIP by their hazard vest's colour; "detector" uses a VIP class of the detector.
    vip_detector: str = F("vest", choices=("vest", "detector"))
    vip_class: str = "vip"
    reid: str | None = None
    reid_threshold: float = F(0.9, lo=-1.0, hi=1.0, doc="retail-0288: same person 0.98-1.00, different 0.53-0.87")
    providers: list[str] = F(factory=lambda: ["CPUExecutionProvider"])
    threads: int | None = F(None, lo=1)
    #: Run perception in a worker thread (real time); lockstep runs it inline.
    worker: bool = True


@dataclass(frozen=True)
class VestConfig:
    """Colour thresholds for the hazard vest (OpenCV HSV: H 0-179, S and V 0-255)."""

    #: List of [h_lo, s_lo, v_lo, h_hi, s_hi, v_hi] ranges; defaults: fluorescent yellow, orange.
    hsv_ranges: list[list[int]] = F(factory=lambda: [[22, 110, 120, 42, 255, 255], [5, 140, 140, 20, 255, 255]])
    min_area_px: int = F(60, lo=1)
    min_fill: float = F(0.35, lo=0.0, hi=1.0)
    aspect_min: float = F(0.5, lo=0.0, lo_open=True, doc="vest box height / width")
    aspect_max: float = F(3.0, lo=0.0, lo_open=True)
    morph_kernel_px: int = F(5, lo=1)
    vest_height_m: float = F(0.63, lo=0.0, lo_open=True)
    #: Colour search runs on the frame downscaled to at most this width (areas/kernels stay in frame px).
    max_width_px: int = F(640, lo=32)
    #: At most this many ranked vest candidates per frame.
    max_candidates: int = F(5, lo=1)
    #: Fill of the blob box's emptier end third (top or bottom) over its fuller one: rejects cones.
    min_taper: float = F(0.45, lo=0.0, hi=1.0)
    #: Shortest box side of a vest, frame px (smaller fragments are noise, not measurable vests).
    min_side_px: int = F(12, lo=1)


@dataclass(frozen=True)
class RecalibrationConfig:
    """Dynamic recalibration (paper Algorithm 1)."""

    enabled: bool = True
    window: int = F(5, lo=1)
    window_s: float = F(5.0, lo=0.0, lo_open=True)
    alpha: float = F(0.75, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    tau: float = F(0.30, lo=0.0, lo_open=True)
    fps: float = F(30.0, lo=0.0, lo_open=True)
    seed: int = 0


@dataclass(frozen=True)
class EstimationConfig:
    """Which estimators run, and their calibration (a calibration YAML overrides the numbers)."""

    calibration_file: str | None = None
    vip_methods: list[str] = F(factory=lambda: ["regression", "neo", "geometric", "vest_width"])
    obstacle_methods: list[str] = F(factory=lambda: ["neo", "geometric"])
    #: Regression d = a*w + b*h + c*A + intercept on the VIP (vest) box in frame pixels.
    regression: dict[str, float] | None = None
    regression_features: list[str] = F(factory=lambda: ["w", "h", "area"])
    focal_px: float | None = F(None, lo=0.0, lo_open=True)
    neo_m: float | None = None
    neo_s: float | None = None
    normalization: str = F(
        "lt", choices=("center", "five_point_uniform", "five_point_center_weighted", "disc", "ring", "lt", "median", "mean")
    )
    percentile: float = F(10.0, lo=0.0, hi=100.0, lo_open=True)
    stride: int = F(2, lo=1, doc="pixel sampling stride inside boxes (DESIGN: stride-2 sample + partition)")
    class_heights: dict[str, float] = F(factory=dict)
    recalibration: RecalibrationConfig = F(factory=RecalibrationConfig)
    blur_threshold: float = F(15.0, lo=0.0)
    #: Relative jump in the VIP box's aspect (h/w) or height that marks the reference unreliable.
    reference_jump: float = F(0.25, lo=0.0, lo_open=True)
    #: The vest-width source (estimation/vest_width.py): width samples kept (450 = 15 s at 30 FPS), samples
    #: needed before it reads, and the aspect (h/w) tolerance against its median that counts as standing.
    vest_width_window: int = F(450, lo=1)
    vest_width_min_samples: int = F(30, lo=1)
    vest_width_aspect_tol: float = F(0.08, lo=0.0, lo_open=True)
    #: The vest aspect (h/w) this far below its standing baseline puts the height sources in doubt for the VIP
    #: filter's `nearest` (neo_flight/pipeline_scene.py): 15 % clears the realistic profile's box jitter, whose
    #: aspect change has a sigma of 0.087 while walking and a lag-one autocorrelation of 0.55 (issue 14 note).
    doubt_foreshortening: float = F(0.15, lo=0.0, lo_open=True, hi=1.0)



def validate_models(c: ModelsConfig) -> list[str]:
    """ModelsConfig: the depth range is not empty."""
    if c.depth_min_m >= c.depth_max_m:
        return [f"depth_min_m ({c.depth_min_m}) must be below depth_max_m ({c.depth_max_m})"]
    return []


def validate_vest(c: VestConfig) -> list[str]:
    """VestConfig: each HSV range has six numbers in OpenCV's ranges, lo <= hi; the aspect band is not empty."""
    out = []
    for i, r in enumerate(c.hsv_ranges):
        if len(r) != 6:
            out.append(f"hsv_ranges[{i}]: got {r!r}, expected [h_lo, s_lo, v_lo, h_hi, s_hi, v_hi]")
            continue
        if not (0 <= r[0] <= r[3] <= 179):
            out.append(f"hsv_ranges[{i}]: hue {r[0]}..{r[3]} must lie in 0..179 with lo <= hi")
        if not (0 <= r[1] <= r[4] <= 255 and 0 <= r[2] <= r[5] <= 255):
            out.append(f"hsv_ranges[{i}]: saturation/value must lie in 0..255 with lo <= hi")
    if c.aspect_min >= c.aspect_max:
        out.append(f"aspect_min ({c.aspect_min}) must be below aspect_max ({c.aspect_max})")
    return out
