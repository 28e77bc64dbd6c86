"""YOLO-family detectors on onnxruntime: Ultralytics YOLOv8/YOLO11 (primary), YOLOX, FastestDet.

All three share `detect(frame) -> list[Detection]` in frame pixels. Layouts:
- yolov8: output [1, 4 + nc, N], cx cy w h in input pixels, per-class scores, no objectness;
  input RGB /255, letterboxed centred with pad 114 (Ultralytics).
- yolox: output [1, N, 5 + nc] undecoded grid outputs for strides 8/16/32; input BGR 0..255 placed
  top-left on a 114 canvas.
- fastestdet: output [1, 5 + nc, H, W] (obj, tanh offsets, sigmoid w/h, class scores); input BGR
  /255 stretched to the input size.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np

from neo_flight.errors import ModelError
from neo_flight.perception.nonfinite import check_finite_output
from neo_flight.perception.coco import COCO80
from neo_flight.perception.letterbox import Letterbox, LetterboxMeta, as_bgr_image
from neo_flight.perception.onnx_session import (
    DETECTOR_LAYOUTS,
    create_session,
    guess_detector_layout,
    model_info,
    run_timed,
    parse_names,
    static_dim,
)
from neo_flight.types import Box, Detection

__all__ = ["OnnxYoloDetector", "decode_yolov8", "decode_yolox", "decode_fastestdet", "nms"]

log = logging.getLogger(__name__)

_YOLOX_STRIDES = (8, 16, 32)


def nms(xyxy: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, conf: float, iou: float,
        max_det: int = 300) -> np.ndarray:
    """Indices kept by class-aware NMS (OpenCV), best first."""
    if len(scores) == 0:
        return np.empty(0, np.int64)
    xywh = np.column_stack([xyxy[:, 0], xyxy[:, 1], xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]])
    keep = cv2.dnn.NMSBoxesBatched(xywh.tolist(), scores.astype(float).tolist(),
                                   class_ids.astype(int).tolist(), float(conf), float(iou), top_k=max_det)
    keep = np.asarray(keep, np.int64).reshape(-1)
    return keep[np.argsort(-scores[keep], kind="stable")][:max_det]


def decode_yolov8(out: np.ndarray, conf: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """[1, 4 + nc, N] -> (xyxy in input px, score, class id) above `conf`."""
    pred = out[0]
    cls = pred[4:]
    best = cls.argmax(axis=0)
    score = np.take_along_axis(cls, best[None], axis=0)[0]
    keep = np.flatnonzero(score >= conf)
    cx, cy, w, h = (pred[i, keep] for i in range(4))
    xyxy = np.column_stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h])
    return xyxy, score[keep], best[keep]


def _yolox_grid(in_h: int, in_w: int) -> tuple[np.ndarray, np.ndarray]:
    xy, st = [], []
    for s in _YOLOX_STRIDES:
        gh, gw = in_h // s, in_w // s
        gy, gx = np.mgrid[0:gh, 0:gw]
        xy.append(np.column_stack([gx.ravel(), gy.ravel()]))
        st.append(np.full(gh * gw, s))
    return np.concatenate(xy).astype(np.float32), np.concatenate(st).astype(np.float32)


def decode_yolox(out: np.ndarray, conf: float, grid: tuple[np.ndarray, np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """[1, N, 5 + nc] undecoded -> (xyxy in input px, obj x cls score, class id) above `conf`."""
    pred = out[0]
    # The exported head's objectness and class scores are sigmoids (<= 1), so obj x cls >= conf needs
    # obj >= conf: the class argmax then runs on those few rows, not on all 3549 x 80 (0.14 -> 0.03 ms).
    rows = np.flatnonzero(pred[:, 4] >= conf) if conf > 0 else np.arange(len(pred))
    cls = pred[rows, 5:]
    best = cls.argmax(axis=1)
    score = pred[rows, 4] * cls[np.arange(len(best)), best]
    sel = np.flatnonzero(score >= conf)
    keep = rows[sel]
    gxy, stride = grid[0][keep], grid[1][keep]
    p = pred[keep]
    cxy = (p[:, 0:2] + gxy) * stride[:, None]
    wh = np.exp(p[:, 2:4]) * stride[:, None]
    xyxy = np.column_stack([cxy - 0.5 * wh, cxy + 0.5 * wh])
    return xyxy, score[sel], best[sel]


def decode_fastestdet(out: np.ndarray, conf: float, in_w: int, in_h: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """[1, 5 + nc, H, W] -> (xyxy in input px, obj^0.6 x cls^0.4, class id) above `conf`."""
    pred = out[0]
    _, gh, gw = pred.shape
    flat = pred.reshape(pred.shape[0], -1)
    cls = flat[5:]
    best = cls.argmax(axis=0)
    cls_best = np.take_along_axis(cls, best[None], axis=0)[0]
    score = np.power(np.clip(flat[0], 0, None), 0.6) * np.power(np.clip(cls_best, 0, None), 0.4)
    keep = np.flatnonzero(score >= conf)
    gy, gx = np.divmod(keep, gw)
    cx = (gx + np.tanh(flat[1, keep])) / gw * in_w
    cy = (gy + np.tanh(flat[2, keep])) / gh * in_h
    w = 1.0 / (1.0 + np.exp(-flat[3, keep])) * in_w
    h = 1.0 / (1.0 + np.exp(-flat[4, keep])) * in_h
    xyxy = np.column_stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h])
    return xyxy, score[keep], best[keep]


def _load_names(names: Sequence[str] | str | Path | None) -> list[str] | None:
    if names is None:
        return None
    if isinstance(names, (str, Path)):
        p = Path(names)
        try:
            return [ln.strip() for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
        except OSError as exc:
            raise ModelError(f"cannot read class names file {p}: {exc.strerror}") from exc
    return [str(n) for n in names]


class OnnxYoloDetector:
    """A YOLO-family ONNX detector; `detect(frame)` returns `Detection`s in frame pixels.

    `classes` keeps only those class names (or indices); `names` overrides the model's class
    names (a list or a file with one name a line); otherwise names come from the `names`
    metadata prop (Ultralytics) or COCO-80 when the model has 80 classes.
    `input_size` is used only where the model's input is dynamic.
    """

    def __init__(self, model_path: str | Path, *, input_size: int | tuple[int, int] = 640, conf: float = 0.25,
                 iou: float = 0.45, classes: Iterable[str | int] | None = None,
                 providers: Sequence[str] | None = None, threads: int | None = None,
                 layout: str = "auto", names: Sequence[str] | str | Path | None = None,
                 max_det: int = 300) -> None:
        if layout not in ("auto",) + DETECTOR_LAYOUTS:
            raise ModelError(f"detector layout must be auto, {', '.join(DETECTOR_LAYOUTS)}; got {layout!r}")
        self.path = Path(model_path)
        self.conf, self.iou, self.max_det = float(conf), float(iou), int(max_det)
        self.session = create_session(self.path, providers=providers, threads=threads)
        self.info = model_info(self.session, self.path)
        if len(self.info.inputs) != 1 or len(self.info.outputs) < 1:
            raise ModelError(f"{self.path}: expected one image input and a detection output, got inputs "
                             f"{[i.describe() for i in self.info.inputs]}")
        inp = self.info.inputs[0]
        if len(inp.shape) != 4 or static_dim(inp.shape[1]) not in (3, None):
            raise ModelError(f"{self.path}: expected an NCHW image input [1, 3, H, W], got {inp.describe()}")
        self.input_name = inp.name
        self.output_name = self.info.outputs[0].name
        size = (input_size, input_size) if isinstance(input_size, int) else tuple(input_size)  # (w, h)
        h, w = static_dim(inp.shape[2]), static_dim(inp.shape[3])
        self.input_w, self.input_h = w or int(size[0]), h or int(size[1])
        self.layout = self._resolve_layout(layout)
        self._pre = {
            "yolov8": Letterbox(self.input_w, self.input_h, mode="centre", rgb=True, scale=1 / 255.0),
            "yolox": Letterbox(self.input_w, self.input_h, mode="topleft", rgb=False, scale=1.0),
            "fastestdet": Letterbox(self.input_w, self.input_h, mode="stretch", rgb=False, scale=1 / 255.0),
        }[self.layout]
        self._grid = _yolox_grid(self.input_h, self.input_w) if self.layout == "yolox" else None
        self.names = self._resolve_names(names)
        self._keep_ids = self._class_filter(classes)
        self.last_timings: dict[str, float] = {}

    # ----------------------------------------------------------------- setup
    def _probe_shape(self) -> tuple[int, ...]:
        x = np.zeros((1, 3, self.input_h, self.input_w), np.float32)
        try:
            return tuple(self.session.run([self.output_name], {self.input_name: x})[0].shape)
        except Exception as exc:
            raise ModelError(f"{self.path}: a test run at input {self.input_w}x{self.input_h} failed: {exc}") from exc

    def _resolve_layout(self, layout: str) -> str:
        in_shape = (1, 3, self.input_h, self.input_w)
        out_shape = self.info.outputs[0].shape
        guessed = guess_detector_layout(in_shape, out_shape)
        if guessed is None or any(static_dim(d) is None for d in out_shape[1:]):
            out_shape = self._probe_shape()
            guessed = guess_detector_layout(in_shape, out_shape)
        self.output_shape = tuple(out_shape)
        if layout == "auto":
            if guessed is None:
                raise ModelError(
                    f"{self.path}: output shape {list(out_shape)} fits no known detector layout: expected "
                    f"[1, 4+nc, N] (yolov8), [1, N, 5+nc] (yolox) or [1, 5+nc, H, W] (fastestdet)")
            return guessed
        expected = {"yolov8": "[1, 4+nc, N]", "yolox": "[1, N, 5+nc]", "fastestdet": "[1, 5+nc, H, W]"}[layout]
        ok = (len(out_shape) == 4) if layout == "fastestdet" else (len(out_shape) == 3 and guessed == layout)
        if not ok:
            raise ModelError(f"{self.path}: layout {layout!r} expects output {expected}, the model gives "
                             f"{list(out_shape)}")
        if layout == "yolox":
            cells = sum((self.input_h // s) * (self.input_w // s) for s in _YOLOX_STRIDES)
            if out_shape[1] != cells:
                raise ModelError(f"{self.path}: yolox output has {out_shape[1]} rows, expected {cells} grid cells "
                                 f"for strides 8/16/32 at {self.input_w}x{self.input_h}")
        return layout

    @property
    def num_classes(self) -> int:
        s = self.output_shape
        return {"yolov8": s[1] - 4, "yolox": s[2] - 5, "fastestdet": s[1] - 5}[self.layout]

    def _resolve_names(self, names: Sequence[str] | str | Path | None) -> list[str]:
        nc = self.num_classes
        given = _load_names(names)
        source = "given names"
        if given is None:
            given, source = parse_names(self.info.metadata.get("names")), "the model's names metadata"
        if given is None:
            if nc == 80:
                return list(COCO80)
            return [f"class_{i}" for i in range(nc)]
        if len(given) != nc:
            raise ModelError(f"{self.path}: {source} list {len(given)} classes, the output has {nc}")
        return given

    def _class_filter(self, classes: Iterable[str | int] | None) -> np.ndarray | None:
        if classes is None:
            return None
        ids = []
        for c in classes:
            if isinstance(c, (int, np.integer)):
                ids.append(int(c))
            elif c in self.names:
                ids.append(self.names.index(c))
            else:
                raise ModelError(f"{self.path}: class {c!r} is not among the model's classes ({', '.join(self.names[:10])}...)")
        return np.asarray(sorted(set(ids)), np.int64)

    # ----------------------------------------------------------------- run
    def preprocess(self, frame: Any) -> tuple[np.ndarray, LetterboxMeta]:
        return self._pre(as_bgr_image(frame))

    def infer(self, blob: np.ndarray) -> np.ndarray:
        return self.session.run([self.output_name], {self.input_name: blob})[0]

    def postprocess(self, out: np.ndarray, meta: LetterboxMeta) -> list[Detection]:
        if out.ndim != len(self.output_shape) or out.shape[1:] != self.output_shape[1:]:
            raise ModelError(f"{self.path}: output shape changed to {list(out.shape)}, expected {list(self.output_shape)}")
        check_finite_output(self, out)
        if self.layout == "yolov8":
            xyxy, score, cls = decode_yolov8(out, self.conf)
        elif self.layout == "yolox":
            xyxy, score, cls = decode_yolox(out, self.conf, self._grid)
        else:
            xyxy, score, cls = decode_fastestdet(out, self.conf, self.input_w, self.input_h)
        if self._keep_ids is not None and len(cls):
            m = np.isin(cls, self._keep_ids)
            xyxy, score, cls = xyxy[m], score[m], cls[m]
        keep = nms(xyxy, score, cls, self.conf, self.iou, self.max_det)
        boxes = meta.to_frame(xyxy[keep]) if len(keep) else np.empty((0, 4))
        dets = []
        # python floats (tolist), not numpy scalars: Box then takes its fast validation path
        for (x1, y1, x2, y2), s, c in zip(boxes.tolist(), score[keep].tolist(), cls[keep].tolist()):
            if x2 - x1 < 1e-3 or y2 - y1 < 1e-3:
                continue  # fully outside the frame after clipping
            dets.append(Detection(Box(x1, y1, x2, y2), self.names[c], s))
        return dets

    def detect(self, frame: Any) -> list[Detection]:
        """Detections in frame pixels, best first."""
        dets, self.last_timings = run_timed(self.preprocess, self.infer, self.postprocess, frame)
        return dets
