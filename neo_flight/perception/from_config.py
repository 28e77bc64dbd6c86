"""Perception's own from_config: the networks `models.*` names (None where a path is not given) and
the vest detector from the `vest` section. Only the wiring (`neo_flight.app.wiring`) calls these."""
from __future__ import annotations

from typing import Any

from neo_flight.config import ModelsConfig, VestConfig

__all__ = ["detector_from_config", "depth_from_config", "reid_from_config", "vest_from_config"]


def detector_from_config(m: ModelsConfig) -> Any:
    """The ONNX detector, wrapped for tiled detection where `detector_tile_px` is set."""
    if not m.detector:
        return None
    from neo_flight.perception.yolo import OnnxYoloDetector

    det = OnnxYoloDetector(m.detector, input_size=m.detector_input_size or 640, conf=m.detector_conf,
                           iou=m.detector_iou, providers=m.providers, threads=m.threads, layout=m.detector_layout)
    if m.detector_tile_px:
        from neo_flight.perception.tiling import TiledDetector

        det = TiledDetector(det, m.detector_tile_px, m.detector_tile_overlap, m.detector_tile_interval_s)
    return det


def depth_from_config(m: ModelsConfig) -> Any:
    if not m.depth:
        return None
    from neo_flight.perception.depth import OnnxDepthModel

    return OnnxDepthModel(m.depth, kind=m.depth_kind, min_depth=m.depth_min_m, max_depth=m.depth_max_m,
                          providers=m.providers, threads=m.threads, input_width=m.depth_input_width,
                          stereo_constant=m.depth_stereo_constant)


def reid_from_config(m: ModelsConfig) -> Any:
    if not m.reid:
        return None
    from neo_flight.perception.reid import OnnxReidEmbedder

    return OnnxReidEmbedder(m.reid, providers=m.providers, threads=m.threads)


def vest_from_config(vest: VestConfig) -> Any:
    """The hazard-vest colour detector with the `vest` section's thresholds."""
    from neo_flight.perception.vest import VestDetector

    return VestDetector(vest)
