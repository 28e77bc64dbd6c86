"""onnxruntime sessions created once, with providers and threads from config, and model introspection.

Every failure to load or every model that does not fit what the caller expects becomes one
`ModelError` naming the file and what was expected.
"""
from __future__ import annotations

import time

import ast
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from neo_flight.errors import ModelError

__all__ = [
    "TensorInfo",
    "ModelInfo",
    "create_session",
    "model_info",
    "static_dim",
    "parse_names",
    "guess_detector_layout",
    "DETECTOR_LAYOUTS",
]

log = logging.getLogger(__name__)

#: Detector output layouts we decode.
DETECTOR_LAYOUTS = ("yolov8", "yolox", "fastestdet")


@dataclass(frozen=True)
class TensorInfo:
    """Name, shape (int for static dims, str/None for dynamic ones) and element type of one tensor."""

    name: str
    shape: tuple[Any, ...]
    type: str

    def describe(self) -> str:
        dims = ", ".join(str(d) if d is not None else "?" for d in self.shape)
        return f"{self.name} [{dims}] {self.type}"


@dataclass(frozen=True)
class ModelInfo:
    """What a model file declares: inputs, outputs, metadata props."""

    path: str
    inputs: tuple[TensorInfo, ...]
    outputs: tuple[TensorInfo, ...]
    metadata: dict[str, str] = field(default_factory=dict)
    producer: str = ""


def static_dim(d: Any) -> int | None:
    """The dimension as an int when static and positive, else None (dynamic)."""
    return int(d) if isinstance(d, int) and d > 0 else None


def _providers(requested: Sequence[str] | None) -> list[str]:
    import onnxruntime as ort

    available = ort.get_available_providers()
    wanted = list(requested) if requested else ["CPUExecutionProvider"]
    chosen = [p for p in wanted if p in available]
    missing = [p for p in wanted if p not in available]
    if missing:
        log.warning("onnxruntime providers %s are not available here (available: %s); using %s",
                    missing, available, chosen or ["CPUExecutionProvider"])
    if "CPUExecutionProvider" not in chosen:
        chosen.append("CPUExecutionProvider")  # always keep a fallback
    return chosen


def create_session(model_path: str | Path, *, providers: Sequence[str] | None = None,
                   threads: int | None = None) -> Any:
    """An `onnxruntime.InferenceSession` for the file; `ModelError` when missing or unreadable."""
    import onnxruntime as ort

    p = Path(model_path)
    if p.is_dir():
        raise ModelError(f"model path {p} is a folder, not a model file: give the .onnx file inside it")
    if not p.is_file():
        raise ModelError(
            f"model file {p} does not exist: models are never downloaded; export it on a machine with "
            f"internet (see the README, 'Perception models') and give its path in models.* of the config"
        )
    so = ort.SessionOptions()
    # Some exports print harmless initializer warnings; a failed run (e.g. a probe of the wrong layout)
    # raises an exception with the same message, so the log is left to fatal errors only.
    so.log_severity_level = 4
    if threads is not None:
        so.intra_op_num_threads = int(threads)
        so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # Idle intra-op threads must not spin after a run: on a small companion computer they would
    # steal the cores that pre/post-processing, estimation and the control loop need next.
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(p), so, providers=_providers(providers))
    except Exception as exc:  # onnxruntime raises its own untyped errors
        raise ModelError(f"cannot load model {p} with onnxruntime: {exc}") from exc


def model_info(session: Any, path: str | Path = "") -> ModelInfo:
    """Inputs, outputs and metadata props of a loaded session."""
    meta = session.get_modelmeta()
    ins = tuple(TensorInfo(i.name, tuple(i.shape), i.type) for i in session.get_inputs())
    outs = tuple(TensorInfo(o.name, tuple(o.shape), o.type) for o in session.get_outputs())
    return ModelInfo(str(path), ins, outs, dict(meta.custom_metadata_map or {}), meta.producer_name or "")


def parse_names(value: str | None) -> list[str] | None:
    """Class names from an Ultralytics `names` metadata prop (`{0: 'person', ...}`) or a list literal."""
    if not value:
        return None
    try:
        obj = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return None
    if isinstance(obj, dict):
        try:
            return [str(obj[k]) for k in sorted(obj, key=int)]
        except (TypeError, ValueError):
            return None
    if isinstance(obj, (list, tuple)):
        return [str(v) for v in obj]
    return None


def _grid_cells(h: int, w: int, strides: Sequence[int] = (8, 16, 32)) -> int:
    return sum((h // s) * (w // s) for s in strides)


def guess_detector_layout(input_shape: Sequence[Any], output_shape: Sequence[Any]) -> str | None:
    """The detector layout an output shape fits, from static dims only; None when it cannot tell.

    yolov8: [B, 4 + nc, N] (channels before anchors); yolox: [B, N, 5 + nc] with N the
    stride-8/16/32 grid cell count; fastestdet: [B, 5 + nc, H, W].
    """
    dims = [static_dim(d) for d in output_shape]
    if len(dims) == 4:
        return "fastestdet" if dims[1] is None or dims[1] > 5 else None
    if len(dims) != 3:
        return None
    a, b = dims[1], dims[2]
    if a is not None and b is not None:
        if a < b:
            return "yolov8" if a > 4 else None
        ih, iw = (static_dim(d) for d in input_shape[2:4]) if len(input_shape) == 4 else (None, None)
        if ih and iw and a == _grid_cells(ih, iw) and b > 5:
            return "yolox"
        if b > 5:
            return "yolox"
        # [1, 4+nc, N] with fewer anchors than channels (tiny exports): cannot be [1, N, 5+nc].
        return "yolov8" if a > 4 else None
    if a is not None and b is None:
        return "yolov8" if a > 4 else None
    if b is not None and a is None:
        return "yolox" if b > 5 else None
    return None


def run_timed(preprocess: Callable[[Any], tuple[Any, Any]], infer: Callable[[Any], Any],
              postprocess: Callable[[Any, Any], Any], frame: Any) -> tuple[Any, dict[str, float]]:
    """preprocess -> infer -> postprocess on one frame, with each step's seconds."""
    t0 = time.perf_counter()
    blob, meta = preprocess(frame)
    t1 = time.perf_counter()
    out = infer(blob)
    t2 = time.perf_counter()
    result = postprocess(out, meta)
    t3 = time.perf_counter()
    return result, {"preprocess": t1 - t0, "inference": t2 - t1, "postprocess": t3 - t2}
