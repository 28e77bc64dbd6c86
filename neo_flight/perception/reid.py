"""Person re-identification embeddings (OpenVINO person-reidentification-retail-0288 layout).

Input [1, 256, 128, 3] NHWC BGR float (a person crop resized to 128x256) or NCHW [1, 3, 256, 128];
output [1, D]. Embeddings are returned L2-normalised, so cosine similarity is a dot product
(about 0.97 for the same person, 0.3-0.7 for different people).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from neo_flight.errors import InvalidInputError, ModelError
from neo_flight.perception.letterbox import as_bgr_image
from neo_flight.perception.onnx_session import create_session, model_info, static_dim
from neo_flight.types import Box

__all__ = ["OnnxReidEmbedder", "cosine"]


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine similarity of two vectors."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(np.dot(a, b) / (na * nb)) if na > 0 and nb > 0 else 0.0


class OnnxReidEmbedder:
    """`embed(frame, box) -> unit vector` for the person in `box` (frame pixels)."""

    def __init__(self, model_path: str | Path, *, providers: Sequence[str] | None = None,
                 threads: int | None = None) -> None:
        self.path = Path(model_path)
        self.session = create_session(self.path, providers=providers, threads=threads)
        info = model_info(self.session, self.path)
        inp = info.inputs[0]
        shape = inp.shape
        if len(shape) != 4:
            raise ModelError(f"{self.path}: expected an image input [1, H, W, 3] or [1, 3, H, W], got {inp.describe()}")
        if static_dim(shape[3]) == 3:
            self.nhwc, self.h, self.w = True, static_dim(shape[1]) or 256, static_dim(shape[2]) or 128
        elif static_dim(shape[1]) == 3:
            self.nhwc, self.h, self.w = False, static_dim(shape[2]) or 256, static_dim(shape[3]) or 128
        else:
            raise ModelError(f"{self.path}: cannot tell the channel axis of {inp.describe()}: expected 3 channels")
        self.input_name, self.output_name = inp.name, info.outputs[0].name

    def embed(self, frame: Any, box: Box) -> np.ndarray:
        image = as_bgr_image(frame)
        b = box.clipped(image.shape[1], image.shape[0])
        if b is None or b.width < 2 or b.height < 2:
            raise InvalidInputError(f"re-ID box {box.as_tuple()} lies outside the {image.shape[1]}x{image.shape[0]} frame")
        crop = image[int(b.y1):int(math.ceil(b.y2)), int(b.x1):int(math.ceil(b.x2))]
        x = cv2.resize(crop, (self.w, self.h), interpolation=cv2.INTER_LINEAR).astype(np.float32)
        x = x[None] if self.nhwc else x.transpose(2, 0, 1)[None]
        e = self.session.run([self.output_name], {self.input_name: np.ascontiguousarray(x)})[0].reshape(-1)
        n = float(np.linalg.norm(e))
        return (e / n).astype(np.float32) if n > 0 else e.astype(np.float32)
