"""Geometric (pinhole) distance model (paper §3.2, Eq. 9): z = f * h_o / h_i.

`focal_px` is the focal length in pixels of the frame the boxes are in (from the
camera's intrinsics or `calibrate_focal_length`); `h_o` comes from a class-height
table (Geometric) or the instance's true height (Geometric*).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from neo_flight.errors import CalibrationError, EstimationError, InvalidInputError
from neo_flight.types import Box

__all__ = [
    "DEFAULT_CLASS_HEIGHTS",
    "GeometricEstimator",
    "FocalEstimate",
    "focal_length_from_fov",
    "calibrate_focal_length",
    "canonical_class",
]

#: Typical heights (m) of the objects on a pavement. The first block is the paper's
#: (§5.2: bystander 1.65, scooter 1.12, bicycle 0.97, car 1.70; vest 0.63); the rest are
#: typical public figures for COCO classes (adult dog at the withers, standard street furniture).
DEFAULT_CLASS_HEIGHTS: dict[str, float] = {
    "person": 1.65,
    "bystander": 1.65,
    "motorcycle": 1.12,
    "scooter": 1.12,
    "bicycle": 0.97,
    "car": 1.70,
    "vip_vest": 0.63,
    "vip": 0.63,
    "truck": 3.00,
    "bus": 3.10,
    "train": 3.80,
    "dog": 0.55,
    "cat": 0.25,
    "horse": 1.60,
    "bench": 0.85,
    "fire hydrant": 0.75,
    "stop sign": 2.10,
    "parking meter": 1.30,
    "traffic light": 0.90,
    "potted plant": 0.70,
    "chair": 0.90,
    "suitcase": 0.65,
    "backpack": 0.45,
    "handbag": 0.30,
    "umbrella": 1.00,
    "skateboard": 0.12,
    "dining table": 0.75,
    "couch": 0.85,
    "bird": 0.25,
}


def canonical_class(name: str) -> str:
    """Lower-case class name with '_' and '-' read as spaces (so 'fire_hydrant' finds 'fire hydrant')."""
    return " ".join(str(name).lower().replace("_", " ").replace("-", " ").split())


@dataclass(frozen=True)
class FocalEstimate:
    """Focal length (px) calibrated from reference frames: median and quartiles over frames."""

    median: float
    q1: float
    q3: float
    n: int = 0


def focal_length_from_fov(fov_rad: float, size_px: float) -> float:
    """Pinhole focal length (px) of a camera whose `size_px` image spans `fov_rad` (same axis)."""
    if not (math.isfinite(fov_rad) and 0.0 < fov_rad < math.pi):
        raise InvalidInputError(f"fov_rad must be in (0, pi), got {fov_rad!r}")
    if not (math.isfinite(size_px) and size_px > 0):
        raise InvalidInputError(f"size_px must be > 0, got {size_px!r}")
    return 0.5 * size_px / math.tan(0.5 * fov_rad)


def calibrate_focal_length(box_heights_px: Sequence[float], true_height_m: float,
                           distance_m: float | Sequence[float]) -> FocalEstimate:
    """Per-frame f = h_i * z / h_o (Eq. 9 solved for f); median and quartiles over the frames."""
    h = np.asarray(box_heights_px, dtype=np.float64).ravel()
    if h.size == 0:
        raise CalibrationError("focal-length calibration needs at least one reference frame")
    z = np.broadcast_to(np.asarray(distance_m, dtype=np.float64), h.shape) if np.ndim(distance_m) == 0 else \
        np.asarray(distance_m, dtype=np.float64).ravel()
    if z.shape != h.shape:
        raise CalibrationError(f"got {h.size} box heights but {z.size} distances")
    if not (math.isfinite(true_height_m) and true_height_m > 0):
        raise CalibrationError(f"true height must be a positive length in metres, got {true_height_m!r}")
    if not (np.all(np.isfinite(h)) and np.all(h > 0) and np.all(np.isfinite(z)) and np.all(z > 0)):
        raise CalibrationError("box heights (px) and distances (m) must be finite and positive")
    f = h * z / true_height_m
    q1, med, q3 = np.percentile(f, [25, 50, 75])
    return FocalEstimate(float(med), float(q1), float(q3), int(f.size))


def _box_height(box: Box | Sequence[float]) -> float:
    if isinstance(box, Box):
        return box.height
    try:
        _, y1, _, y2 = (float(v) for v in box)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"box must be a Box or (x1, y1, x2, y2), got {box!r}") from exc
    h = y2 - y1
    if not math.isfinite(h) or h <= 0:
        raise EstimationError(f"box height must be positive and finite, got {h!r}")
    return h


class GeometricEstimator:
    """z = focal_px * h_o / h_i for boxes in the pixels of the frame `focal_px` belongs to."""

    def __init__(self, focal_px: float, class_heights: Mapping[str, float] | None = None, *,
                 include_defaults: bool = True) -> None:
        if not (math.isfinite(float(focal_px)) and focal_px > 0):
            raise InvalidInputError(f"focal_px must be a positive number of pixels, got {focal_px!r}")
        self.focal_px = float(focal_px)
        table = dict(DEFAULT_CLASS_HEIGHTS) if include_defaults else {}
        table.update(class_heights or {})  # given heights override the defaults
        self.class_heights: dict[str, float] = {}
        for name, hgt in table.items():
            if not (math.isfinite(float(hgt)) and hgt > 0):
                raise InvalidInputError(f"class height for {name!r} must be a positive length in metres, got {hgt!r}")
            self.class_heights[canonical_class(name)] = float(hgt)

    def height_of(self, class_name: str) -> float:
        try:
            return self.class_heights[canonical_class(class_name)]
        except KeyError:
            raise EstimationError(
                f"no height known for class {class_name!r}: add it to estimation.class_heights (metres)"
            ) from None

    def distance(self, box: Box | Sequence[float], class_name: str, true_height: float | None = None) -> float:
        """Distance (m); `true_height` (m) gives Geometric*, else the class table is used."""
        if true_height is not None:
            if not (math.isfinite(float(true_height)) and true_height > 0):
                raise InvalidInputError(f"true_height must be a positive length in metres, got {true_height!r}")
            h_o = float(true_height)
        else:
            h_o = self.height_of(class_name)
        return self.focal_px * h_o / _box_height(box)
