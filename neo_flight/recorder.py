"""Flight log: JSON lines, one record per frame, flushed as it goes.

A killed process loses at most the record being written. `read_log` tolerates a
truncated last line for the same reason.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from neo_flight.errors import InvalidInputError

__all__ = ["FlightRecorder", "read_log", "to_jsonable", "LOG_SCHEMA_VERSION", "FrameSaver", "frame_path",
           "list_frames", "default_frames_dir"]

log = logging.getLogger(__name__)

#: Bumped when a record's shape changes incompatibly.
LOG_SCHEMA_VERSION = 1


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, numpy scalars/arrays (small ones), tuples -> plain JSON values; NaN/inf -> None."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, np.ndarray) and v.size > 64:
                continue  # images, depth maps and embeddings stay out of the log
            out[f.name] = to_jsonable(v)
        return out
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()] if obj.size <= 64 else None
    return str(obj)


def _shallow(obj: Any) -> Any:
    """One level of `to_jsonable` for json's `default` hook."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, np.ndarray) and v.size > 64:
                continue
            out[f.name] = v
        return out
    if isinstance(obj, np.ndarray):
        return obj.tolist() if obj.size <= 64 else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Mapping):
        return {str(k): v for k, v in obj.items()}
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=str)
    return str(obj)


class FlightRecorder:
    """Writes one JSON object per line to `path`; a header record first."""

    def __init__(self, path: str | Path, header: Mapping[str, Any] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w", encoding="utf-8", buffering=1)
        self.records = 0
        self.write({"type": "header", "schema": LOG_SCHEMA_VERSION, **dict(header or {})})

    def write(self, record: Mapping[str, Any]) -> None:
        if self._fh is None:
            raise InvalidInputError(f"flight log {self.path} is closed")
        try:
            # fast path: the C encoder walks the record, `_shallow` opens dataclasses and arrays
            line = json.dumps(record, separators=(",", ":"), allow_nan=False, default=_shallow)
        except ValueError:  # a NaN/inf somewhere: the slow path turns those into null
            line = json.dumps(to_jsonable(record), separators=(",", ":"), allow_nan=False)
        self._fh.write(line + "\n")
        self._fh.flush()
        self.records += 1

    def sync(self) -> None:
        """Flush to disk (used at state changes, where losing the record matters most)."""
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: str | Path) -> Iterator[dict[str, Any]]:
    """Records of a flight log; a truncated last line (killed process) is skipped with a warning."""
    p = Path(path)
    try:
        with open(p, encoding="utf-8") as fh:
            lines = fh.readlines()
    except OSError as exc:
        raise InvalidInputError(f"cannot read flight log {p}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"flight log {p} is not a text file (byte {exc.start} is not UTF-8); give the "
                                f"flight.jsonl a run wrote") from exc
    for i, line in enumerate(lines):
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, RecursionError) as exc:
            if i == len(lines) - 1 and isinstance(exc, json.JSONDecodeError):
                log.warning("flight log %s: last record truncated, skipped", p)
                return
            raise InvalidInputError(f"flight log {p} line {i + 1} is not JSON: {exc}") from exc
        if not isinstance(rec, dict):
            raise InvalidInputError(f"flight log {p} line {i + 1}: expected a JSON object (a record), got "
                                    f"{type(rec).__name__}; is this a NeoFlight flight log?")
        yield rec


# ---------------------------------------------------------------------- recorded camera frames
#: Recorded frames are JPEGs named by frame index, so a log record's "frame" finds its image.
FRAME_NAME = "{index:06d}.jpg"


def frame_path(directory: str | Path, index: int) -> Path:
    """Where frame `index` is (or would be) saved in `directory`."""
    return Path(directory) / FRAME_NAME.format(index=int(index))


def default_frames_dir(log_path: str | Path) -> Path:
    """The frames folder that belongs to a flight log: `frames/` beside it."""
    return Path(log_path).parent / "frames"


def list_frames(directory: str | Path) -> dict[int, Path]:
    """Frame index -> image path for the recorded frames in `directory` (JPEG or PNG named by index)."""
    out: dict[int, Path] = {}
    d = Path(directory)
    if not d.is_dir():
        return out
    for p in d.iterdir():
        if p.suffix.lower() in (".jpg", ".jpeg", ".png") and p.stem.isdigit():
            out[int(p.stem)] = p
    return dict(sorted(out.items()))


class FrameSaver:
    """Saves every `every`-th camera frame (by frame index) as a JPEG of `quality` into `directory`.

    Meant for the flight loop: a frame that cannot be written is dropped, counted and logged.
    """

    def __init__(self, directory: str | Path, every: int = 1, quality: int = 85) -> None:
        if int(every) < 1:
            raise InvalidInputError(f"FrameSaver every must be >= 1, got {every}")
        if not 1 <= int(quality) <= 100:
            raise InvalidInputError(f"FrameSaver JPEG quality must be in 1..100, got {quality}")
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InvalidInputError(f"cannot create frames folder {self.directory}: {exc.strerror}") from exc
        self.every = int(every)
        self.quality = int(quality)
        self.saved = 0
        self.failed = 0

    def save(self, index: int, image: np.ndarray | None) -> Path | None:
        """Write frame `index` if it is due; returns its path, or None (not due, no image, failed)."""
        if image is None or int(index) % self.every:
            return None
        import cv2  # only frame recording needs it

        path = frame_path(self.directory, index)
        try:
            ok = cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        except (cv2.error, TypeError, ValueError) as exc:
            ok = False
            log.debug("frame %s not saved: %s", index, exc)
        if not ok:
            self.failed += 1
            log.warning("frame %s could not be saved to %s (%d failed so far)", index, path, self.failed)
            return None
        self.saved += 1
        return path

    def save_frame(self, frame: Any) -> Path | None:
        """`save` for a `neo_flight.types.Frame` (its index and image)."""
        return self.save(frame.index, frame.image)
