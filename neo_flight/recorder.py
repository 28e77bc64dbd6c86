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

__all__ = ["FlightRecorder", "read_log", "to_jsonable", "LOG_SCHEMA_VERSION"]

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
        fh = open(p, encoding="utf-8")
    except OSError as exc:
        raise InvalidInputError(f"cannot read flight log {p}: {exc.strerror}") from exc
    with fh:
        lines = fh.readlines()
    for i, line in enumerate(lines):
        line = line.strip()
        if not line:
            continue
        try:
            yield json.loads(line)
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                log.warning("flight log %s: last record truncated, skipped", p)
                return
            raise InvalidInputError(f"flight log {p} line {i + 1} is not JSON: {exc}") from exc
