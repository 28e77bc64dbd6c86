"""Annotated MP4 of the drone's camera view, as the paper's supplementary video shows results.

`annotate_frame(image, record)` draws one flight-log record (the dict `FollowMission._record`
writes) on its camera frame: every box with its per-method distances, the VIP box with the
filtered track, hazards coloured by band, supervisor state and reason, the guarded command and
the cue spoken. `Annotator` keeps a spoken cue on screen for a while (a cue lives in one record,
one frame: too short to read). `VideoWriter` writes MP4 (H.264 through PyAV when available, else
OpenCV's mp4v). `MissionVideo` glues both for a live run (`neo-flight sim --video`).
"""
from __future__ import annotations

import logging
import math
from fractions import Fraction
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from neo_flight.errors import InvalidInputError, NeoFlightError
from neo_flight.recorder import to_jsonable

__all__ = [
    "annotate_frame", "Annotator", "VideoWriter", "VideoWriteError", "MissionVideo", "record_from_step",
    "h264_available", "HAZARD_COLOURS",
]

log = logging.getLogger(__name__)

# BGR colours.
HAZARD_COLOURS = {"imminent": (0, 0, 255), "caution": (0, 165, 255)}
VIP_COLOUR = (60, 220, 60)
OBSTACLE_COLOUR = (225, 225, 225)
STATE_COLOURS = {
    "follow": (60, 220, 60), "acquire": (230, 200, 60), "takeoff": (230, 200, 60), "hold": (0, 215, 255),
    "land": (0, 120, 255), "emergency": (0, 0, 255), "landed": (200, 200, 200), "preflight": (200, 200, 200),
}
CUE_COLOUR = (255, 120, 220)
METHOD_ABBREV = {"regression": "reg", "neo": "neo", "geometric": "geo", "geometric_star": "geo*", "vest_width": "vw"}
#: A hazard is drawn on a box whose ground position (relative to the VIP) lies within this of it.
HAZARD_MATCH_M = 1.5
_FONT = cv2.FONT_HERSHEY_SIMPLEX


class VideoWriteError(NeoFlightError):
    """The video file cannot be opened or written."""


# ---------------------------------------------------------------------- annotation
def annotate_frame(image_bgr: np.ndarray, record: Mapping[str, Any], *, cue_text: str | None = None) -> np.ndarray:
    """A copy of `image_bgr` with `record` drawn on it; `cue_text` overrides the record's own cue."""
    img = _as_bgr(image_bgr)
    h, w = img.shape[:2]
    scale = max(0.4, 0.55 * h / 720.0)
    thick = max(1, int(round(1.6 * h / 720.0)))
    est = record.get("estimates") or {}
    groups = _group_boxes(est.get("vip") or [], est.get("obstacles") or [])
    hazards = [hz for hz in (record.get("hazards") or []) if isinstance(hz, Mapping)]
    matched = _match_hazards(groups, hazards)
    truth = record.get("truth") or {}
    track = record.get("track") or None

    for gi, g in enumerate(groups):
        hz = matched.get(gi)
        if g["is_vip"]:
            colour, width = VIP_COLOUR, thick + 2
            lines = [_vip_title(track, truth), _method_line("", g["estimates"], 2)]
        else:
            colour = HAZARD_COLOURS.get(hz.get("level"), OBSTACLE_COLOUR) if hz else OBSTACLE_COLOUR
            width = thick + (1 if hz else 0)
            lines = [_method_line(g["class"], g["estimates"])]
            if hz:
                lines.append(f"{hz.get('level', '?').upper()} {_fmt_m(hz.get('distance_to_vip'))} from VIP")
        x1, y1, x2, y2 = (int(round(v)) for v in g["box"])
        cv2.rectangle(img, (x1, y1), (x2, y2), colour, width, cv2.LINE_8)
        _label_block(img, [ln for ln in lines if ln], (x1, y1), colour, scale * 0.85, thick)

    _hud(img, record, track, truth, hazards, scale, thick)
    text = cue_text if cue_text is not None else _record_cue_text(record)
    if text:
        _banner(img, f'"{text}"', int(h * 0.80), CUE_COLOUR, scale * 1.15, thick + 1)
    return img


class Annotator:
    """`annotate_frame` with memory: a spoken cue stays on screen for `cue_hold_s` (record time)."""

    def __init__(self, cue_hold_s: float = 2.5) -> None:
        self.cue_hold_s = float(cue_hold_s)
        self._cue: tuple[float, str] | None = None

    def note(self, record: Mapping[str, Any]) -> str:
        """Remember the record's cue (also for records without a saved frame); the cue to show now."""
        t = finite_or_none(record.get("t"))
        text = _record_cue_text(record)
        if text:
            self._cue = (t if t is not None else 0.0, text)
            return text
        if self._cue is not None and t is not None and 0.0 <= t - self._cue[0] <= self.cue_hold_s:
            return self._cue[1]
        return ""

    def __call__(self, image_bgr: np.ndarray, record: Mapping[str, Any]) -> np.ndarray:
        return annotate_frame(image_bgr, record, cue_text=self.note(record))


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
        raise InvalidInputError(f"expected an HxW or HxWx3 image array, got {getattr(image, 'shape', type(image))}")
    if image.ndim == 2:
        return cv2.cvtColor(np.ascontiguousarray(image, dtype=np.uint8), cv2.COLOR_GRAY2BGR)
    if image.shape[2] == 4:
        return cv2.cvtColor(np.ascontiguousarray(image, dtype=np.uint8), cv2.COLOR_BGRA2BGR)
    if image.shape[2] != 3:
        raise InvalidInputError(f"expected 1, 3 or 4 channels, got shape {image.shape}")
    return np.array(image, dtype=np.uint8, copy=True)


def finite_or_none(v: Any) -> float | None:
    """`v` as a finite float, or None when it is missing, not a number, NaN or infinite."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _fmt_m(v: Any, digits: int = 1) -> str:
    f = finite_or_none(v)
    return f"{f:.{digits}f} m" if f is not None else "-- m"


def _group_boxes(vip: Sequence[Mapping], obstacles: Sequence[Mapping]) -> list[dict[str, Any]]:
    """One entry per detected box, holding every method's estimate of it (VIP entries flagged)."""
    groups: dict[tuple, dict[str, Any]] = {}
    for is_vip_list, ests in ((True, vip), (False, obstacles)):
        for e in ests:
            box = e.get("box")
            if not isinstance(box, (list, tuple)) or len(box) != 4 or any(finite_or_none(v) is None for v in box):
                continue
            key = (e.get("class"), *(round(float(v), 1) for v in box))
            g = groups.setdefault(key, {"class": e.get("class") or "?", "box": [float(v) for v in box],
                                        "is_vip": False, "estimates": []})
            g["is_vip"] = g["is_vip"] or is_vip_list or bool(e.get("is_vip"))
            if not any(x.get("method") == e.get("method") for x in g["estimates"]):
                g["estimates"].append(e)
    # VIP last so its box is drawn on top of an obstacle behind it.
    return sorted(groups.values(), key=lambda g: g["is_vip"])


def _match_hazards(groups: list[dict[str, Any]], hazards: Sequence[Mapping]) -> dict[int, Mapping]:
    """Hazards carry no box: find each one's box by class and ground position relative to the VIP."""
    vip = next((g for g in groups if g["is_vip"]), None)
    vip_pos = {}
    if vip is not None:
        for e in vip["estimates"]:
            p = e.get("position")
            if isinstance(p, (list, tuple)) and len(p) == 3 and finite_or_none(p[0]) is not None and finite_or_none(p[2]) is not None:
                vip_pos[e.get("method")] = (float(p[0]), float(p[2]))
    out: dict[int, Mapping] = {}
    for hz in sorted(hazards, key=lambda x: 0 if x.get("level") == "imminent" else 1):
        cls = hz.get("class_name")
        cands = [i for i, g in enumerate(groups) if not g["is_vip"] and g["class"] == cls and i not in out]
        lat, ahead = finite_or_none(hz.get("lateral")), finite_or_none(hz.get("ahead"))
        best, best_d = None, HAZARD_MATCH_M
        if lat is not None and ahead is not None and vip_pos:
            for i in cands:
                for e in groups[i]["estimates"]:
                    p = e.get("position")
                    ref = vip_pos.get(e.get("method")) or next(iter(vip_pos.values()))
                    if not isinstance(p, (list, tuple)) or len(p) != 3 or finite_or_none(p[0]) is None or finite_or_none(p[2]) is None:
                        continue
                    d = math.hypot(float(p[0]) - ref[0] - lat, float(p[2]) - ref[1] - ahead)
                    if d < best_d:
                        best, best_d = i, d
        if best is None and len(cands) == 1 and sum(1 for x in hazards if x.get("class_name") == cls) == 1:
            best = cands[0]  # the only box of the only hazard of its class
        if best is not None:
            out[best] = hz
    return out


def _method_line(cls: str, ests: Sequence[Mapping], digits: int = 1) -> str:
    order = {"regression": 0, "neo": 1, "geometric": 2, "vest_width": 3}
    parts = [f"{METHOD_ABBREV.get(e.get('method'), str(e.get('method'))[:4])} {_fmt_m(e.get('distance'), digits)}"
             for e in sorted(ests, key=lambda e: order.get(e.get("method"), 9))]
    return "  ".join(([cls] if cls else []) + parts)


def _vip_title(track: Mapping | None, truth: Mapping) -> str:
    s = "VIP"
    if track:
        s += f"  track {_fmt_m(track.get('distance'), 2)} {track.get('status', '')}"
    true_d = finite_or_none(truth.get("vip_distance")) if truth else None
    if true_d is not None:
        s += f"  (true {true_d:.2f} m)"
    return s


def _record_cue_text(record: Mapping[str, Any]) -> str:
    cues = [c for c in (record.get("cues") or []) if isinstance(c, Mapping) and c.get("text")]
    return " / ".join(str(c["text"]) for c in cues)


def _text(img, text, org, colour, scale, thick, bg=(0, 0, 0)) -> tuple[int, int]:
    """Text with a dark backdrop at baseline-left `org`; returns its (width, height)."""
    (tw, th), base = cv2.getTextSize(text, _FONT, scale, thick)
    x, y = org
    x = max(0, min(x, img.shape[1] - tw - 2))
    y = max(th + 2, min(y, img.shape[0] - base - 1))
    if bg is not None:
        x0, y0, x1, y1 = x - 2, y - th - 3, x + tw + 2, y + base + 1
        roi = img[max(0, y0):max(0, y1), max(0, x0):max(0, x1)]
        if roi.size:
            roi[...] = (roi.astype(np.uint16) * 2 // 5).astype(np.uint8)  # darken, keep the scene visible
    cv2.putText(img, text, (x, y), _FONT, scale, colour, thick, cv2.LINE_AA)
    return tw, th + base + 4


def _label_block(img, lines, top_left, colour, scale, thick) -> None:
    """Lines stacked above the box (below its top edge when there is no room above)."""
    x, y = top_left
    heights = [cv2.getTextSize(ln, _FONT, scale, thick)[0][1] + 8 for ln in lines]
    total = sum(heights)
    y = y - total + heights[0] - 4 if y - total > 0 else y + heights[0] + 2
    for ln, hgt in zip(lines, heights):
        _text(img, ln, (x, y), colour, scale, thick)
        y += hgt


def _banner(img, text, y, colour, scale, thick) -> None:
    (tw, _), _ = cv2.getTextSize(text, _FONT, scale, thick)
    while tw > img.shape[1] - 10 and scale > 0.3:
        scale *= 0.85
        (tw, _), _ = cv2.getTextSize(text, _FONT, scale, thick)
    _text(img, text, ((img.shape[1] - tw) // 2, y), colour, scale, thick)


def _cmd_text(label: str, c: Mapping | None) -> str:
    if not c:
        return f"{label}: none"
    return (f"{label}: vx {finite_or_none(c.get('vx')) or 0.0:+.2f}  vy {finite_or_none(c.get('vy')) or 0.0:+.2f}  "
            f"vz {finite_or_none(c.get('vz')) or 0.0:+.2f} m/s  yaw {finite_or_none(c.get('yaw_rate')) or 0.0:+.2f} rad/s")


def _hud(img, record, track, truth, hazards, scale, thick) -> None:
    h, w = img.shape[:2]
    state = str(record.get("state") or "?")
    reason = str(record.get("reason") or "")
    colour = STATE_COLOURS.get(state, (255, 255, 255))
    line_h = int(30 * scale / 0.55)
    t = finite_or_none(record.get("t"))
    _text(img, state.upper(), (8, line_h), colour, scale * 1.25, thick + 1)
    _text(img, (reason[:90] if reason else ""), (8, 2 * line_h + 4), colour, scale, thick)
    info = []
    if t is not None:
        info.append(f"t {t:7.2f} s")
    if record.get("frame") is not None:
        info.append(f"frame {record['frame']}")
    tel = record.get("telemetry") or {}
    if finite_or_none(tel.get("altitude")) is not None:
        info.append(f"alt {tel['altitude']:.1f} m")
    if finite_or_none(tel.get("battery")) is not None:
        info.append(f"bat {tel['battery']:.0f}%")
    if finite_or_none(tel.get("battery_voltage")) is not None:
        info.append(f"{tel['battery_voltage']:.2f} V")
    if info:
        s = "  ".join(info)
        (tw, _), _ = cv2.getTextSize(s, _FONT, scale, thick)
        _text(img, s, (w - tw - 8, line_h), (255, 255, 255), scale, thick)
    y = 2 * line_h + 4
    if track:
        s = f"track {_fmt_m(track.get('distance'), 2)}  {track.get('status', '')}"
        (tw, _), _ = cv2.getTextSize(s, _FONT, scale, thick)
        _text(img, s, (w - tw - 8, y), VIP_COLOUR, scale, thick)
        y += line_h
    for hz in sorted(hazards, key=lambda x: 0 if x.get("level") == "imminent" else 1)[:5]:
        s = (f"{str(hz.get('level', '?')).upper()} {hz.get('class_name', '?')} {hz.get('side', '')} "
             f"{_fmt_m(hz.get('distance_to_vip'))}")
        (tw, _), _ = cv2.getTextSize(s, _FONT, scale, thick)
        _text(img, s, (w - tw - 8, y), HAZARD_COLOURS.get(hz.get("level"), OBSTACLE_COLOUR), scale, thick)
        y += line_h
    if record.get("identity_ambiguous"):
        _text(img, "IDENTITY AMBIGUOUS", (8, 3 * line_h + 8), HAZARD_COLOURS["caution"], scale, thick)
    if record.get("recalibrated"):
        _text(img, "Neo recalibrated", (8, 4 * line_h + 8), CUE_COLOUR, scale, thick)
    guarded, asked = record.get("guarded"), record.get("command")
    _text(img, _cmd_text("sent", guarded), (8, h - 10), (255, 255, 255), scale, thick)
    if asked and guarded and any(finite_or_none(asked.get(k)) != finite_or_none(guarded.get(k)) for k in ("vx", "vy", "vz", "yaw_rate")):
        _text(img, _cmd_text("asked", asked), (8, h - 10 - line_h), (170, 170, 170), scale, thick)


# ---------------------------------------------------------------------- live runs
def record_from_step(result: Any) -> dict[str, Any]:
    """The parts of a flight-log record that `annotate_frame` draws, from an app `StepResult`."""
    rec = {k: to_jsonable(getattr(result, k, None)) for k in
           ("t", "state", "reason", "action", "track", "command", "guarded", "hazards", "cues", "telemetry")}
    scene = getattr(result, "scene", None)
    if scene is not None:
        rec["estimates"] = {"vip": [_estimate(e) for e in scene.vip_estimates],
                            "obstacles": [_estimate(e) for e in scene.obstacles]}
        rec["identity_ambiguous"] = bool(getattr(scene, "identity_ambiguous", False))
        rec["recalibrated"] = bool(getattr(scene, "recalibrated", False))
        rec["frame"] = getattr(scene, "frame_index", None)
    return rec


def _estimate(e: Any) -> dict[str, Any]:
    d = e.detection
    return {"method": e.method, "class": d.class_name, "distance": to_jsonable(e.distance),
            "position": to_jsonable(e.position), "box": to_jsonable(d.box.as_tuple()), "is_vip": d.is_vip}


class MissionVideo:
    """Annotated camera video of a live run: `add(image, record_or_step_result)`, then `close()`."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int], codec: str = "auto",
                 cue_hold_s: float = 2.5) -> None:
        self.writer = VideoWriter(path, fps, size, codec=codec)
        self.annotator = Annotator(cue_hold_s)
        self.failed = 0

    def add(self, image_bgr: np.ndarray, record: Any) -> None:
        """Never raises inside a flight loop: a bad frame is dropped, counted and logged."""
        try:
            rec = record if isinstance(record, Mapping) else record_from_step(record)
            self.writer.write(self.annotator(image_bgr, rec))
        except Exception as exc:  # noqa: BLE001 - video is a by-product, never a reason to stop flying
            self.failed += 1
            log.warning("video frame dropped (%d so far): %s", self.failed, exc)

    @property
    def path(self) -> Path:
        return self.writer.path

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> "MissionVideo":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------- writing
def h264_available() -> bool:
    """True when PyAV with libx264 is installed (the optional `video` extra)."""
    try:
        import av
    except ImportError:
        return False
    return "libx264" in getattr(av, "codecs_available", ())


class VideoWriter:
    """MP4 writer: `codec` "h264" (PyAV/libx264), "mp4v" (OpenCV) or "auto" (h264 when available)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int], codec: str = "auto") -> None:
        self.path = Path(path)
        f = finite_or_none(fps)
        if f is None or f <= 0:
            raise InvalidInputError(f"video fps must be a positive number, got {fps!r}")
        try:
            width, height = (int(v) for v in size)
        except (TypeError, ValueError):
            raise InvalidInputError(f"video size must be (width, height), got {size!r}") from None
        if width <= 0 or height <= 0:
            raise InvalidInputError(f"video size must be positive, got {width}x{height}")
        if codec not in ("auto", "h264", "mp4v"):
            raise InvalidInputError(f"video codec must be auto, h264 or mp4v, got {codec!r}")
        if codec == "h264" and not h264_available():
            raise VideoWriteError("H.264 needs PyAV with libx264: pip install 'neo-flight[video]', or use codec mp4v")
        if codec == "auto":
            # libx264's yuv420p wants even sizes; an odd one goes to mp4v rather than being padded.
            codec = "h264" if h264_available() and width % 2 == 0 and height % 2 == 0 else "mp4v"
        self.fps, self.size, self.codec = f, (width, height), codec
        self.frames = 0
        self._resized_warned = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise VideoWriteError(f"cannot create the folder for video {self.path}: {exc.strerror}") from exc
        self._cv = self._av = self._stream = None
        if codec == "h264":
            self._open_av(width, height, f)
        else:
            self._cv = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), f, (width, height))
            if not self._cv.isOpened():
                self._cv = None
                raise VideoWriteError(f"cannot open video {self.path} for writing (OpenCV mp4v): "
                                      "check that the folder is writable and the name ends in .mp4")

    def _open_av(self, width: int, height: int, fps: float) -> None:
        import av

        # yuv420p needs even sizes: frames are padded by a pixel where needed.
        self._enc_size = (width + width % 2, height + height % 2)
        try:
            self._av = av.open(str(self.path), mode="w")
            stream = self._av.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
            stream.width, stream.height = self._enc_size
            stream.pix_fmt = "yuv420p"
            stream.options = {"preset": "veryfast", "crf": "23"}
            self._stream = stream
        except Exception as exc:  # PyAV raises its own FFmpeg error types
            if self._av is not None:
                self._av.close()
            self._av = None
            raise VideoWriteError(f"cannot open video {self.path} for writing (H.264): {exc}") from exc

    def write(self, image_bgr: np.ndarray) -> None:
        """Append one BGR frame (resized to the video size when it differs)."""
        if self._cv is None and self._av is None:
            raise VideoWriteError(f"video {self.path} is closed")
        img = _as_bgr(image_bgr)
        if (img.shape[1], img.shape[0]) != self.size:
            if not self._resized_warned:
                log.warning("video %s: frame %dx%d resized to %dx%d", self.path, img.shape[1], img.shape[0], *self.size)
                self._resized_warned = True
            img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        if self._cv is not None:
            self._cv.write(img)
        else:
            import av

            if self._enc_size != self.size:
                img = cv2.copyMakeBorder(img, 0, self._enc_size[1] - self.size[1], 0,
                                         self._enc_size[0] - self.size[0], cv2.BORDER_REPLICATE)
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="bgr24")
            for packet in self._stream.encode(frame):
                self._av.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        if self._av is not None:
            try:
                for packet in self._stream.encode(None):
                    self._av.mux(packet)
            finally:
                self._av.close()
                self._av = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
