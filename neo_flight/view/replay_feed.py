"""A flight log played through the ground view: the same page, a time slider, STOP disabled.

The browser owns its playhead and asks for `/api/state?t=` and `/api/frame.jpg?t=`; nothing on
the server changes when it seeks. Without recorded frames (`frames/` beside the log, written by
`fly` with `recorder.save_frames`) the camera panel draws the boxes on a blank frame and says so.
"""
from __future__ import annotations

import bisect
import logging
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from neo_flight.config import FlightConfig
from neo_flight.errors import InvalidInputError
from neo_flight.recorder import list_frames
from neo_flight.view.frames import NO_FRAMES_NOTE, CameraView
from neo_flight.view.options import ViewOptions
from neo_flight.view.snapshot import HISTORY_SPACING_S, fov_band
from neo_flight.view.state import HistoryPoint, build_state, history_point

__all__ = ["ReplayFeed"]

log = logging.getLogger(__name__)

#: How far back (records) to look for a recorded image when this record has none.
IMAGE_LOOKBACK = 30
CUE_HOLD_S = 2.5


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


class ReplayFeed:
    """`state(t)` and `camera(t)` of a flight log at any time `t` of it."""

    mode = "replay"
    stop_enabled = False

    def __init__(self, records: Sequence[Mapping[str, Any]], frames_dir: str | Path | None = None,
                 config: FlightConfig | None = None, options: ViewOptions | None = None) -> None:
        self.config = config or FlightConfig()
        self.options = options or ViewOptions()
        self.records = sorted((r for r in records if r.get("type") == "frame" and _finite(r.get("t"))),
                              key=lambda r: float(r["t"]))
        if not self.records:
            raise InvalidInputError("the flight log holds no frame records with a time: nothing to replay")
        self.ts = [float(r["t"]) for r in self.records]
        self.points = self._points()
        self.cues = [({"t": float(r["t"]), "text": c.get("text"), "level": c.get("level"), "kind": c.get("kind")})
                     for r in self.records for c in (r.get("cues") or []) if isinstance(c, Mapping) and c.get("text")]
        self.cue_ts = [c["t"] for c in self.cues]
        self.images = list_frames(frames_dir) if frames_dir else {}
        self.clients = 0
        self.size = self._frame_size()

    def _points(self) -> list[HistoryPoint]:
        out, sent = [], 0
        for r in self.records:
            truth_sp = (r.get("truth") or {}).get("setpoints")
            sent += 1 if r.get("guarded") else 0
            out.append(history_point(float(r["t"]), r.get("track"), r.get("telemetry"),
                                     float(truth_sp) if _finite(truth_sp) else float(sent)))
        return out

    def _frame_size(self) -> tuple[int, int]:
        """The camera size the boxes refer to: the config's, grown to hold every box in the log."""
        w, h = self.config.camera.width, self.config.camera.height
        for r in self.records:
            for group in ((r.get("estimates") or {}).get("vip") or [], (r.get("estimates") or {}).get("obstacles") or []):
                for e in group:
                    box = e.get("box") or ()
                    if len(box) == 4 and all(_finite(v) for v in box):
                        w, h = max(w, int(math.ceil(box[2]))), max(h, int(math.ceil(box[3])))
        return w, h

    @property
    def t_range(self) -> tuple[float, float]:
        return self.ts[0], self.ts[-1]

    def index_at(self, t: float | None) -> int:
        if t is None or not _finite(t):
            return 0
        return max(0, min(len(self.ts) - 1, bisect.bisect_right(self.ts, float(t)) - 1))

    def _history(self, i: int) -> list[HistoryPoint]:
        t = self.ts[i]
        j = bisect.bisect_left(self.ts, t - self.options.history_s)
        out: list[HistoryPoint] = []
        for p in self.points[j:i + 1]:
            if not out or p.t - out[-1].t >= HISTORY_SPACING_S:
                out.append(p)
        if out and out[-1] is not self.points[i]:
            out.append(self.points[i])
        return out

    def state(self, t: float | None = None) -> dict[str, Any]:
        i = self.index_at(t)
        rec = self.records[i]
        k = bisect.bisect_right(self.cue_ts, self.ts[i])
        cues = self.cues[max(0, k - self.options.cue_log):k]
        extra = {"mode": self.mode, "seq": i, "t_range": list(self.t_range),
                 "band_m": [self.config.follow.d_min, self.config.follow.d_max],
                 "rings_m": [self.config.safety.zones.imminent_m, self.config.safety.zones.caution_m],
                 "stop": {"enabled": False, "requested": False},
                 "camera_note": "" if self.images else NO_FRAMES_NOTE, "loop": None, "t0": self.ts[0]}
        return build_state(rec, self._history(i), cues, extra)

    def _image(self, i: int) -> Any:
        import cv2

        for j in range(i, max(-1, i - IMAGE_LOOKBACK), -1):
            idx = self.records[j].get("frame")
            if idx is not None and int(idx) in self.images:
                img = cv2.imread(str(self.images[int(idx)]), cv2.IMREAD_COLOR)
                if img is not None:
                    return img
        return None

    def camera(self, t: float | None = None) -> CameraView:
        i = self.index_at(t)
        rec = self.records[i]
        image = self._image(i) if self.images else None
        k = bisect.bisect_right(self.cue_ts, self.ts[i])
        cue = self.cues[k - 1] if k else None
        cue_text = cue["text"] if cue and self.ts[i] - cue["t"] <= CUE_HOLD_S else ""
        note = "" if image is not None else (NO_FRAMES_NOTE if not self.images else "no recorded frame near this time")
        truth = rec.get("truth") or {}
        fov = fov_band(self.config, rec)
        if fov is None and truth.get("h_band") and _finite(truth.get("h_offset")):
            fov = (float(truth["h_band"][0]), float(truth["h_band"][1]), float(truth["h_offset"]))
        return CameraView(("replay", i), image, self.size, rec, cue_text, note, fov)
