"""Perception models: the ONNX object detector, the ONNX depth network, the hazard-vest colour detector and
person re-identification.

The names load on first use (PEP 562 `__getattr__`), so `import neo_flight.perception.vest` does not pull in
onnxruntime, and a machine without it can still use the vest detector.
"""
from __future__ import annotations

from neo_flight.lazy_face import lazy_face

__all__ = ["OnnxYoloDetector", "OnnxDepthModel", "VestDetector", "OnnxReidEmbedder"]

#: Public name -> the module defining it.
_FACE = {
    "OnnxYoloDetector": "neo_flight.perception.yolo",
    "OnnxDepthModel": "neo_flight.perception.depth",
    "VestDetector": "neo_flight.perception.vest",
    "OnnxReidEmbedder": "neo_flight.perception.reid",
}


__getattr__, __dir__ = lazy_face(__name__, _FACE, globals())
