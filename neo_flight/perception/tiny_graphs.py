"""Tiny real ONNX graphs with exactly the YOLOv8 and Monodepth2/MiDaS I/O layouts.

Used by the tests (the whole pre/post-processing chain through onnxruntime, no mock) and by
`neo-flight bench` when no model file is given (to time our own overhead around a network).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["bright_box_yolov8", "constant_yolov8", "channel_mean_depth", "save"]


def _onnx():
    import onnx
    from onnx import TensorProto, helper

    return onnx, TensorProto, helper


def _input(name: str, h: int | None, w: int | None, dynamic_batch: bool = False):
    onnx, TP, helper = _onnx()
    dims = ["batch" if dynamic_batch else 1, 3, h if h is not None else "height", w if w is not None else "width"]
    return helper.make_tensor_value_info(name, TP.FLOAT, dims)


def _model(graph, names: Sequence[str] | None):
    onnx, _, helper = _onnx()
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    if names is not None:
        helper.set_model_props(model, {"names": repr({i: n for i, n in enumerate(names)})})
    onnx.checker.check_model(model)
    return model


def bright_box_yolov8(nc: int = 2, cls: int = 1, score: float = 0.9, *, size: tuple[int, int] | None = (640, 640),
                      n_anchors: int = 8, names: Sequence[str] | None = ("person", "bicycle"),
                      threshold: float = 0.5, dynamic_batch: bool = False):
    """YOLOv8-layout detector [1, 4+nc, N] that reports the bounding box of input pixels brighter
    than `threshold` in every channel (white) in anchor 0 with class `cls` at `score`; other anchors 0.

    It sees the letterboxed tensor, so it checks letterbox and box mapping end to end.
    size: (w, h) for a static input, None for dynamic H, W.
    """
    onnx, TP, helper = _onnx()
    w, h = (size if size is not None else (None, None))
    nodes = [
        helper.make_node("ReduceMin", ["images"], ["chmax"], axes=[1], keepdims=0),  # [1, H, W]: white only
        helper.make_node("Constant", [], ["thr"], value=helper.make_tensor("thr", TP.FLOAT, [], [threshold])),
        helper.make_node("Greater", ["chmax", "thr"], ["mask_b"]),
        helper.make_node("Cast", ["mask_b"], ["mask"], to=TP.FLOAT),
        helper.make_node("ReduceMax", ["mask"], ["cols"], axes=[1], keepdims=0),  # [1, W]
        helper.make_node("ReduceMax", ["mask"], ["rows"], axes=[2], keepdims=0),  # [1, H]
        helper.make_node("ArgMax", ["cols"], ["x1i"], axis=1, keepdims=0, select_last_index=0),
        helper.make_node("ArgMax", ["cols"], ["x2i"], axis=1, keepdims=0, select_last_index=1),
        helper.make_node("ArgMax", ["rows"], ["y1i"], axis=1, keepdims=0, select_last_index=0),
        helper.make_node("ArgMax", ["rows"], ["y2i"], axis=1, keepdims=0, select_last_index=1),
    ]
    for n in ("x1", "x2", "y1", "y2"):
        nodes.append(helper.make_node("Cast", [f"{n}i"], [f"{n}f"], to=TP.FLOAT))  # [1]
    one = helper.make_tensor("one", TP.FLOAT, [1], [1.0])
    half = helper.make_tensor("half", TP.FLOAT, [1], [0.5])
    nodes += [
        helper.make_node("Constant", [], ["one"], value=one),
        helper.make_node("Constant", [], ["half"], value=half),
        helper.make_node("Add", ["x2f", "one"], ["x2e"]),  # last bright column + 1 = right edge
        helper.make_node("Add", ["y2f", "one"], ["y2e"]),
        helper.make_node("Add", ["x1f", "x2e"], ["sx"]),
        helper.make_node("Mul", ["sx", "half"], ["cx"]),
        helper.make_node("Add", ["y1f", "y2e"], ["sy"]),
        helper.make_node("Mul", ["sy", "half"], ["cy"]),
        helper.make_node("Sub", ["x2e", "x1f"], ["bw"]),
        helper.make_node("Sub", ["y2e", "y1f"], ["bh"]),
    ]
    scores = [0.0] * nc
    scores[cls] = score
    const_scores = helper.make_tensor("scores", TP.FLOAT, [nc], scores)
    nodes += [
        helper.make_node("Constant", [], ["scores"], value=const_scores),
        helper.make_node("Concat", ["cx", "cy", "bw", "bh", "scores"], ["col"], axis=0),  # [4+nc]
        helper.make_node("Constant", [], ["shape_col"], value=helper.make_tensor("shape_col", TP.INT64, [3], [1, 4 + nc, 1])),
        helper.make_node("Reshape", ["col", "shape_col"], ["col3"]),
        helper.make_node("Constant", [], ["pads"], value=helper.make_tensor("pads", TP.INT64, [6], [0, 0, 0, 0, 0, n_anchors - 1])),
        helper.make_node("Pad", ["col3", "pads"], ["output0"]),
    ]
    out = helper.make_tensor_value_info("output0", TP.FLOAT, [1, 4 + nc, n_anchors])
    graph = helper.make_graph(nodes, "bright_box_yolov8", [_input("images", h, w, dynamic_batch)], [out])
    return _model(graph, names)


def constant_yolov8(pred: np.ndarray, *, size: tuple[int, int] = (640, 640), names: Sequence[str] | None = None):
    """YOLOv8-layout detector whose output is the fixed array `pred` [1, 4+nc, N] (plus 0 x input)."""
    onnx, TP, helper = _onnx()
    pred = np.asarray(pred, np.float32)
    w, h = size
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Constant", [], ["zero"], value=helper.make_tensor("zero", TP.FLOAT, [], [0.0])),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Constant", [], ["pred"], value=onnx.numpy_helper.from_array(pred, "pred")),
        helper.make_node("Add", ["pred", "z"], ["output0"]),
    ]
    out = helper.make_tensor_value_info("output0", TP.FLOAT, list(pred.shape))
    graph = helper.make_graph(nodes, "constant_yolov8", [_input("images", h, w)], [out])
    return _model(graph, names)


def channel_mean_depth(kind: str = "monodepth2", *, size: tuple[int, int] | None = (1024, 320), offset: float = 3.0):
    """Depth-layout graph: monodepth2 -> [1, 1, H, W] sigmoid(mean over channels);
    midas -> [1, H, W] mean over channels + offset (positive relative inverse depth)."""
    onnx, TP, helper = _onnx()
    w, h = (size if size is not None else (None, None))
    if kind == "monodepth2":
        nodes = [
            helper.make_node("ReduceMean", ["input"], ["m"], axes=[1], keepdims=1),
            helper.make_node("Sigmoid", ["m"], ["disp"]),
        ]
        out = helper.make_tensor_value_info("disp", TP.FLOAT, [1, 1, h or "height", w or "width"])
    else:
        nodes = [
            helper.make_node("ReduceMean", ["input"], ["m"], axes=[1], keepdims=0),
            helper.make_node("Constant", [], ["off"], value=helper.make_tensor("off", TP.FLOAT, [], [offset])),
            helper.make_node("Add", ["m", "off"], ["inv_depth"]),
        ]
        out = helper.make_tensor_value_info("inv_depth", TP.FLOAT, [1, h or "height", w or "width"])
    graph = helper.make_graph(nodes, f"channel_mean_{kind}", [_input("input", h, w)], [out])
    return _model(graph, None)


def save(model, path: str | Path) -> Path:
    """Write a model built here to `path`."""
    import onnx

    p = Path(path)
    onnx.save(model, str(p))
    return p
