"""The labelled-dataset format `neo-flight eval` reads.

A dataset is a folder holding the frames and one `labels.jsonl`. The first line may be a header
`{"format": "neo-flight-labels", "version": 1, ...}` (free-form extras: name, seed, generator).
Every other line is one frame:

```
{"image": "frames/000123.png" | null,         # path relative to the folder (null: no image stored)
 "t": 12.033,                                  # capture time, s (monotonic within a sequence)
 "index": 123,                                 # frame index (unique in the dataset)
 "sequence": "dyn_run1",                       # video / run the frame belongs to
 "kind": "static_vip" | "static_obstacle" | "dynamic" | "adversarial" | "other",
 "scene": "AM_Simple",                         # background / lighting setting
 "tags": ["lighting_change"],                  # free scene tags
 "intrinsics": {"width": 1280, "height": 720, "fx": .., "fy": .., "cx": .., "cy": ..},
 "depth": "depth/000123.npy" | null,           # depth-like scores (larger = farther), any size,
                                               #   mapped to the frame by scaling
 "depth_raw": "depth/000123_raw.npy" | null,   # the network's own output, when stored
 "depth_raw_kind": "disparity" | "depth" | null,  # how to turn depth_raw into scores if no "depth"
 "objects": [{"class": "person", "box": [x1, y1, x2, y2],   # frame pixels
              "distance": 3.0,                 # true distance, m (camera z to the object)
              "is_vip": true, "height": 1.75 | null,       # true object height, m, when known
              "id": "vip1" | null,             # instance id (same object across frames)
              "adversarial": ["bend"],         # e.g. bend, sit, truncated
              "occluded": 0 | null,            # 0 visible .. 3 mostly hidden (KITTI-like), null unknown
              "tags": ["centre_on_background"]}]}   # free per-object tags
```
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

import numpy as np

from neo_flight.errors import InvalidInputError
from neo_flight.types import Box, CameraIntrinsics

__all__ = [
    "DatasetError",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FRAME_KINDS",
    "LABELS_FILE",
    "ObjectLabel",
    "FrameLabel",
    "LabelledDataset",
    "DatasetWriter",
    "read_dataset",
    "write_dataset",
]

FORMAT_NAME = "neo-flight-labels"
FORMAT_VERSION = 1
LABELS_FILE = "labels.jsonl"
FRAME_KINDS = ("static_vip", "static_obstacle", "dynamic", "adversarial", "other")
DEPTH_RAW_KINDS = ("disparity", "depth")


class DatasetError(InvalidInputError):
    """A labelled dataset is malformed; the message names the file, line and field."""


def _num(value: Any, where: str, *, positive: bool = False, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DatasetError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise DatasetError(f"{where}: expected a finite number, got {value!r}")
    if positive and v <= 0:
        raise DatasetError(f"{where}: expected a positive number, got {value!r}")
    return v


def _str_list(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise DatasetError(f"{where}: expected a list of strings, got {value!r}")
    return tuple(value)


@dataclass(frozen=True)
class ObjectLabel:
    """One labelled object in one frame."""

    class_name: str
    box: Box
    distance: float
    is_vip: bool = False
    height: float | None = None
    object_id: str | None = None
    adversarial: tuple[str, ...] = ()
    occluded: int | None = None
    tags: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "class": self.class_name,
            "box": [round(v, 3) for v in self.box.as_tuple()],
            "distance": self.distance,
            "is_vip": self.is_vip,
            "height": self.height,
            "id": self.object_id,
            "adversarial": list(self.adversarial),
            "occluded": self.occluded,
            "tags": list(self.tags),
        }

    @classmethod
    def from_json(cls, d: Any, where: str) -> "ObjectLabel":
        if not isinstance(d, Mapping):
            raise DatasetError(f"{where}: an object must be a JSON object, got {d!r}")
        for key in ("class", "box", "distance"):
            if key not in d:
                raise DatasetError(f"{where}: object lacks required field {key!r}")
        if not isinstance(d["class"], str) or not d["class"]:
            raise DatasetError(f"{where}.class: expected a class name, got {d['class']!r}")
        b = d["box"]
        if not isinstance(b, (list, tuple)) or len(b) != 4:
            raise DatasetError(f"{where}.box: expected [x1, y1, x2, y2], got {b!r}")
        coords = [_num(v, f"{where}.box[{i}]") for i, v in enumerate(b)]
        try:
            box = Box(*coords)  # type: ignore[arg-type]
        except InvalidInputError as exc:
            raise DatasetError(f"{where}.box: {exc}") from exc
        occ = d.get("occluded")
        if occ is not None and (isinstance(occ, bool) or not isinstance(occ, int)):
            raise DatasetError(f"{where}.occluded: expected an integer or null, got {occ!r}")
        oid = d.get("id")
        if oid is not None and not isinstance(oid, (str, int)):
            raise DatasetError(f"{where}.id: expected a string or null, got {oid!r}")
        is_vip = d.get("is_vip", False)
        if not isinstance(is_vip, bool):
            raise DatasetError(f"{where}.is_vip: expected true/false, got {is_vip!r}")
        return cls(
            class_name=d["class"],
            box=box,
            distance=_num(d["distance"], f"{where}.distance", positive=True),  # type: ignore[arg-type]
            is_vip=is_vip,
            height=_num(d.get("height"), f"{where}.height", positive=True, allow_none=True),
            object_id=None if oid is None else str(oid),
            adversarial=_str_list(d.get("adversarial"), f"{where}.adversarial"),
            occluded=occ,
            tags=_str_list(d.get("tags"), f"{where}.tags"),
        )


@dataclass(frozen=True)
class FrameLabel:
    """One labelled frame. Paths are relative to the dataset folder."""

    index: int
    t: float
    intrinsics: CameraIntrinsics
    objects: tuple[ObjectLabel, ...]
    image: str | None = None
    sequence: str = "default"
    kind: str = "other"
    scene: str = "unknown"
    tags: tuple[str, ...] = ()
    depth: str | None = None
    depth_raw: str | None = None
    depth_raw_kind: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in FRAME_KINDS:
            raise DatasetError(f"frame {self.index}: kind must be one of {FRAME_KINDS}, got {self.kind!r}")
        if self.depth_raw_kind is not None and self.depth_raw_kind not in DEPTH_RAW_KINDS:
            raise DatasetError(
                f"frame {self.index}: depth_raw_kind must be one of {DEPTH_RAW_KINDS}, got {self.depth_raw_kind!r}"
            )

    @property
    def vip(self) -> ObjectLabel | None:
        for o in self.objects:
            if o.is_vip:
                return o
        return None

    @property
    def has_depth(self) -> bool:
        return self.depth is not None or (self.depth_raw is not None and self.depth_raw_kind is not None)

    def to_json(self) -> dict[str, Any]:
        k = self.intrinsics
        return {
            "image": self.image,
            "t": self.t,
            "index": self.index,
            "sequence": self.sequence,
            "kind": self.kind,
            "scene": self.scene,
            "tags": list(self.tags),
            "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
            "depth": self.depth,
            "depth_raw": self.depth_raw,
            "depth_raw_kind": self.depth_raw_kind,
            "objects": [o.to_json() for o in self.objects],
        }

    @classmethod
    def from_json(cls, d: Any, where: str) -> "FrameLabel":
        if not isinstance(d, Mapping):
            raise DatasetError(f"{where}: a frame must be a JSON object, got {type(d).__name__}")
        for key in ("t", "index", "intrinsics", "objects"):
            if key not in d:
                raise DatasetError(f"{where}: frame lacks required field {key!r}")
        idx = d["index"]
        if isinstance(idx, bool) or not isinstance(idx, int):
            raise DatasetError(f"{where}.index: expected an integer, got {idx!r}")
        k = d["intrinsics"]
        if not isinstance(k, Mapping):
            raise DatasetError(f"{where}.intrinsics: expected an object with width, height, fx, fy, cx, cy")
        try:
            intr = CameraIntrinsics(
                int(_num(k.get("width"), f"{where}.intrinsics.width", positive=True)),  # type: ignore[arg-type]
                int(_num(k.get("height"), f"{where}.intrinsics.height", positive=True)),  # type: ignore[arg-type]
                _num(k.get("fx"), f"{where}.intrinsics.fx", positive=True),  # type: ignore[arg-type]
                _num(k.get("fy"), f"{where}.intrinsics.fy", positive=True),  # type: ignore[arg-type]
                _num(k.get("cx"), f"{where}.intrinsics.cx"),  # type: ignore[arg-type]
                _num(k.get("cy"), f"{where}.intrinsics.cy"),  # type: ignore[arg-type]
            )
        except InvalidInputError as exc:
            raise DatasetError(f"{where}.intrinsics: {exc}") from exc
        objs = d["objects"]
        if not isinstance(objs, list):
            raise DatasetError(f"{where}.objects: expected a list, got {objs!r}")
        for key in ("image", "depth", "depth_raw", "depth_raw_kind", "sequence", "kind", "scene"):
            v = d.get(key)
            if v is not None and not isinstance(v, str):
                raise DatasetError(f"{where}.{key}: expected a string or null, got {v!r}")
        return cls(
            index=idx,
            t=_num(d["t"], f"{where}.t"),  # type: ignore[arg-type]
            intrinsics=intr,
            objects=tuple(ObjectLabel.from_json(o, f"{where}.objects[{i}]") for i, o in enumerate(objs)),
            image=d.get("image"),
            sequence=d.get("sequence") or "default",
            kind=d.get("kind") or "other",
            scene=d.get("scene") or "unknown",
            tags=_str_list(d.get("tags"), f"{where}.tags"),
            depth=d.get("depth"),
            depth_raw=d.get("depth_raw"),
            depth_raw_kind=d.get("depth_raw_kind"),
        )


@dataclass
class LabelledDataset:
    """A dataset folder read into memory (labels only; depth maps load on demand)."""

    root: Path
    frames: list[FrameLabel]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[FrameLabel]:
        return iter(self.frames)

    def load_depth(self, frame: FrameLabel) -> np.ndarray:
        """The frame's depth-like score map (larger = farther), float32 2-D; NaN where unknown."""
        if frame.depth is not None:
            arr = self._load_npy(frame.depth, frame)
        elif frame.depth_raw is not None and frame.depth_raw_kind is not None:
            raw = self._load_npy(frame.depth_raw, frame)
            if frame.depth_raw_kind == "depth":
                arr = raw
            else:  # disparity: depth-like score = 1 / disparity, undefined where disparity <= 0
                with np.errstate(divide="ignore", invalid="ignore"):
                    arr = np.where(raw > 0, 1.0 / raw, np.nan)
        else:
            raise DatasetError(
                f"frame {frame.index} has no depth map: add a 'depth' .npy (or 'depth_raw' with "
                f"'depth_raw_kind'), or evaluate without the depth-map methods (--methods regression geometric)"
            )
        return np.asarray(arr, dtype=np.float32)

    def _load_npy(self, rel: str, frame: FrameLabel) -> np.ndarray:
        path = self.root / rel
        if not path.is_file():
            raise DatasetError(f"frame {frame.index}: depth file {path} does not exist")
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"frame {frame.index}: cannot read depth file {path}: {exc}") from exc
        if arr.ndim != 2:
            raise DatasetError(f"frame {frame.index}: depth file {path} must hold a 2-D array, got {arr.shape}")
        return arr

    def image_path(self, frame: FrameLabel) -> Path | None:
        return None if frame.image is None else self.root / frame.image


def read_dataset(path: str | Path) -> LabelledDataset:
    """Read a dataset folder (or its labels.jsonl); every malformed line raises `DatasetError`."""
    p = Path(path)
    labels = p / LABELS_FILE if p.is_dir() else p
    if not labels.is_file():
        raise DatasetError(
            f"no {LABELS_FILE} at {p}: a dataset is a folder with a {LABELS_FILE} "
            f"(make one with `neo-flight sim dataset --protocol paper --out DIR`)"
        )
    frames: list[FrameLabel] = []
    meta: dict[str, Any] = {}
    seen: set[int] = set()
    with labels.open("r", encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            line = line.strip()
            if not line:
                continue
            where = f"{labels}:{lineno}"
            try:
                d = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from exc
            if isinstance(d, dict) and "format" in d:
                if d["format"] != FORMAT_NAME:
                    raise DatasetError(f"{where}: format {d['format']!r} is not {FORMAT_NAME!r}")
                if d.get("version", FORMAT_VERSION) > FORMAT_VERSION:
                    raise DatasetError(
                        f"{where}: format version {d.get('version')} is newer than this reader "
                        f"({FORMAT_VERSION}); upgrade neo-flight"
                    )
                meta = dict(d)
                continue
            fr = FrameLabel.from_json(d, where)
            if fr.index in seen:
                raise DatasetError(f"{where}: frame index {fr.index} appears twice")
            seen.add(fr.index)
            frames.append(fr)
    if not frames:
        raise DatasetError(f"{labels} holds no frames")
    return LabelledDataset(root=labels.parent, frames=frames, meta=meta)


class DatasetWriter:
    """Streams frames into a dataset folder: `add(frame, depth=None)`, then `close()` (or use `with`)."""

    def __init__(self, root: str | Path, meta: Mapping[str, Any] | None = None) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._fh = (self.root / LABELS_FILE).open("w", encoding="utf-8")
        header = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **dict(meta or {})}
        self._fh.write(json.dumps(header) + "\n")
        self.count = 0

    def add(
        self,
        frame: FrameLabel,
        depth: np.ndarray | None = None,
        image: np.ndarray | None = None,
        depth_dtype: Any = np.float16,
    ) -> FrameLabel:
        """Write one frame; `depth` (scores) and `image` (BGR) are stored as files beside the labels."""
        changes: dict[str, Any] = {}
        if depth is not None:
            arr = np.asarray(depth)
            if arr.ndim != 2:
                raise DatasetError(f"frame {frame.index}: depth must be 2-D, got {arr.shape}")
            rel = f"depth/{frame.index:06d}.npy"
            (self.root / "depth").mkdir(exist_ok=True)
            np.save(self.root / rel, arr.astype(depth_dtype))
            changes["depth"] = rel
        if image is not None:
            import cv2  # only writers of images need OpenCV

            rel = f"frames/{frame.index:06d}.png"
            (self.root / "frames").mkdir(exist_ok=True)
            if not cv2.imwrite(str(self.root / rel), image):
                raise DatasetError(f"frame {frame.index}: could not write image {self.root / rel}")
            changes["image"] = rel
        if changes:
            frame = FrameLabel(**{**frame.__dict__, **changes})
        self._fh.write(json.dumps(frame.to_json()) + "\n")
        self.count += 1
        return frame

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_dataset(
    root: str | Path,
    frames: Iterable[FrameLabel],
    depths: Mapping[int, np.ndarray] | None = None,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write a whole dataset at once; `depths` maps frame index to its score map."""
    depths = depths or {}
    with DatasetWriter(root, meta) as w:
        for f in frames:
            w.add(f, depth=depths.get(f.index))
    return Path(root)
