"""What the mission publishes for the ground view, and how the server reads it without slowing it.

The mission calls `LiveFeed(frame, result, step_s)` at the end of every frame. That call only
stores references (the frame and the step result are not changed after the step) and appends a
small plot point and the frame's cues under a lock held for microseconds; it never encodes,
serialises or waits for a browser. The server's thread asks for `state()` and `camera()` when a
browser wants them and does the work there, from the newest snapshot: a slow browser sees fewer
frames, the loop never waits.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from neo_flight.config import FlightConfig
from neo_flight.geometry import camera_intrinsics, offset_band
from neo_flight.view.frames import NO_IMAGE_NOTE, CameraView
from neo_flight.view.options import ViewOptions
from neo_flight.view.state import EMPTY_STATE, HistoryPoint, build_state, history_point, percentile

__all__ = ["SnapshotBox", "LiveFeed", "frame_record", "fov_band"]

#: Plot points closer together than this are not kept (10 Hz is plenty for a 30 s plot).
HISTORY_SPACING_S = 0.1
#: Frame-time samples kept for the statistics.
MAX_TIMINGS = 200_000


class SnapshotBox:
    """Newest-wins box: `put` replaces the content and never waits for a reader."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._item: Any = None
        self._seq = 0

    def put(self, item: Any) -> int:
        with self._lock:
            self._seq += 1
            self._item = item
            return self._seq

    def get(self) -> tuple[int, Any]:
        """(sequence number, newest item); (0, None) before the first `put`."""
        with self._lock:
            return self._seq, self._item


@dataclass(frozen=True)
class _Published:
    frame: Any
    result: Any


def frame_record(result: Any, frame: Any = None) -> dict[str, Any]:
    """The flight-log-shaped record of a live step (what the state and the annotation are built from)."""
    from neo_flight.video import record_from_step  # the annotation's own record shape

    rec = record_from_step(result)
    scene = getattr(result, "scene", None)
    if scene is not None:
        rec["latency"] = getattr(scene, "latency", None)
    if frame is not None:
        rec["frame"] = frame.index
    rec["errors"] = list(getattr(result, "errors", []) or [])
    return rec


def fov_band(cfg: FlightConfig, record: dict[str, Any]) -> tuple[float, float, float] | None:
    """(lo, hi, h' now) of the FoV height band at the record's VIP distance, or None."""
    track, tel = record.get("track") or {}, record.get("telemetry") or {}
    d, alt = track.get("distance"), tel.get("altitude")
    if track.get("status") not in ("tracking", "coasting") or d is None or alt is None:
        return None
    intr = camera_intrinsics(cfg.camera)
    lo, hi = offset_band(float(d), intr.vfov_rad, cfg.camera.pitch_rad, cfg.follow.vip_height_m,
                         cfg.follow.visible_fraction)
    return lo, hi, float(alt) - cfg.follow.vip_height_m


class LiveFeed:
    """The mission's publisher (call it per frame) and the server's source (`state`, `camera`)."""

    mode = "live"

    def __init__(self, config: FlightConfig | None = None, options: ViewOptions | None = None,
                 setpoint_count: Callable[[], float | None] | None = None) -> None:
        self.config = config or FlightConfig()
        self.options = options or ViewOptions()
        #: Setpoints sent so far by the link (for the setpoint rate), read once per frame.
        self.setpoint_count = setpoint_count
        self.box = SnapshotBox()
        self._lock = threading.Lock()
        self._history: collections.deque[HistoryPoint] = collections.deque()
        self._cues: collections.deque[dict] = collections.deque(maxlen=self.options.cue_log)
        self._timings: collections.deque[tuple[int, float]] = collections.deque(maxlen=MAX_TIMINGS)
        self._periods: collections.deque[tuple[int, float]] = collections.deque(maxlen=MAX_TIMINGS)
        self._last_wall: float | None = None
        self._t0: float | None = None
        #: Browsers watching (the server keeps this up to date; read by the mission per frame).
        self.clients = 0
        self.stop_requested_by: str | None = None

    @property
    def stop_enabled(self) -> bool:
        return True

    # ------------------------------------------------------------------ mission side
    def __call__(self, frame: Any, result: Any, step_s: float = 0.0) -> None:
        """Publish one frame. Cheap and non-blocking by design (see the module doc)."""
        wall0 = time.perf_counter()
        sp = None
        if self.setpoint_count is not None:
            try:
                sp = self.setpoint_count()
            except Exception:  # noqa: BLE001 - a missing counter only hides the rate
                sp = None
        point = history_point(result.t, result.track, result.telemetry, sp)
        if self._t0 is None:
            self._t0 = point.t
        cues = [{"t": c.t, "text": c.text, "level": c.level, "kind": c.kind} for c in (result.cues or ())]
        clients = self.clients
        with self._lock:
            h = self._history
            if not h or point.t - h[-1].t >= HISTORY_SPACING_S or point.t < h[-1].t:
                h.append(point)
            while h and h[0].t < point.t - self.options.history_s:
                h.popleft()
            self._cues.extend(cues)
            self.box.put(_Published(frame, result))
            now = time.perf_counter()
            self._timings.append((clients, step_s + (now - wall0)))
            if self._last_wall is not None:
                self._periods.append((clients, now - self._last_wall))
            self._last_wall = now

    # ------------------------------------------------------------------ server side
    def note_stop(self, source: str) -> None:
        self.stop_requested_by = self.stop_requested_by or source

    def _copy(self) -> tuple[list[HistoryPoint], list[dict]]:
        with self._lock:
            return list(self._history), list(self._cues)

    def state(self, t: float | None = None) -> dict[str, Any]:
        seq, pub = self.box.get()
        extra = {"mode": self.mode, "seq": seq, "band_m": [self.config.follow.d_min, self.config.follow.d_max],
                 "rings_m": [self.config.safety.zones.imminent_m, self.config.safety.zones.caution_m],
                 "stop": {"enabled": True, "requested": self.stop_requested_by is not None},
                 "loop": self.frame_time_stats(window=300), "camera_note": "", "t0": self._t0}
        if pub is None:
            return {**EMPTY_STATE, **extra}
        history, cues = self._copy()
        rec = frame_record(pub.result, pub.frame)
        if pub.frame is None or pub.frame.image is None:
            extra["camera_note"] = NO_IMAGE_NOTE
        return build_state(rec, history, cues, extra)

    def camera(self, t: float | None = None) -> CameraView | None:
        seq, pub = self.box.get()
        if pub is None:
            return None
        rec = frame_record(pub.result, pub.frame)
        _, cues = self._copy()
        cue = cues[-1] if cues else None
        t_now = rec.get("t") or 0.0
        cue_text = cue["text"] if cue and 0.0 <= t_now - cue["t"] <= 2.5 else ""
        frame = pub.frame
        image = frame.image if frame is not None else None
        cam = self.config.camera
        size = (frame.width, frame.height) if frame is not None else (cam.width, cam.height)
        return CameraView(seq, image, size, rec, cue_text, "" if image is not None else NO_IMAGE_NOTE,
                          fov_band(self.config, rec))

    # ------------------------------------------------------------------ measurement
    def frame_time_stats(self, window: int | None = None) -> dict[str, Any]:
        """Mission frame time (step + publish) and frame period, ms: median and p95, overall and by
        the number of browsers connected while the frame ran. `window`: only the last N frames."""
        with self._lock:  # only the last `window` are copied while the mission may be waiting
            timings, periods = _tail(self._timings, window), _tail(self._periods, window)

        def stats(xs: list[float]) -> dict[str, Any]:
            return {"n": len(xs), "median_ms": _ms(percentile(xs, 50)), "p95_ms": _ms(percentile(xs, 95))}

        by: dict[str, Any] = {}
        for k in sorted({c for c, _ in timings}):
            by[str(k)] = {"frame": stats([s for c, s in timings if c == k]),
                          "period": stats([s for c, s in periods if c == k])}
        return {"frame": stats([s for _, s in timings]), "period": stats([s for _, s in periods]),
                "by_clients": by}


def _tail(d: collections.deque, n: int | None) -> list:
    if not n or n >= len(d):
        return list(d)
    return [d[i] for i in range(len(d) - n, len(d))]


def _ms(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(1000.0 * v, 3)
