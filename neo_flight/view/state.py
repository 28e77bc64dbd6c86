"""The `/api/state` document, built from a flight-log-shaped record (live and replay alike).

A record is the dict `FollowMission._record` writes (`t`, `state`, `reason`, `track`, `telemetry`,
`hazards`, `cues`, `estimates`, `latency`, ...). Positions on the top-down plot are local NED
metres (north, east) from the telemetry; the VIP is placed from the filtered track (distance and
bearing from the drone's heading) and each hazard from its offset to the VIP (`ahead` along the
camera's forward axis, `lateral` to its right), as `safety.zones` measures them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from neo_flight.video import finite_or_none as _num

__all__ = ["HistoryPoint", "history_point", "build_state", "landing_confirmed", "percentile", "EMPTY_STATE"]

#: Track statuses in which the VIP has a position worth drawing.
_PLACED = ("tracking", "coasting")


@dataclass(frozen=True)
class HistoryPoint:
    """One frame, reduced to what the plots need."""

    t: float
    vip_distance: float | None
    drone: tuple[float, float] | None
    vip: tuple[float, float] | None
    #: Setpoints sent so far (a counter), for the setpoint rate; None when unknown.
    setpoints: float | None = None


def _get(obj: Any, key: str) -> Any:
    """A field of a dataclass or a key of a mapping (live results and log records look alike)."""
    if obj is None:
        return None
    if isinstance(obj, Mapping):
        return obj.get(key)
    return getattr(obj, key, None)


def _pose(telemetry: Any) -> tuple[float, float, float] | None:
    pos, att = _get(telemetry, "position"), _get(telemetry, "attitude")
    if not pos or not att or len(pos) < 2 or len(att) < 3:
        return None
    n, e, yaw = _num(pos[0]), _num(pos[1]), _num(att[2])
    if n is None or e is None or yaw is None:
        return None
    return n, e, yaw


def _vip_cam(track: Any) -> tuple[float, float] | None:
    """(x right, z forward) of the VIP on the ground in the camera frame, from the track."""
    if _get(track, "status") not in _PLACED:
        return None
    d, b = _num(_get(track, "distance")), _num(_get(track, "bearing")) or 0.0
    if d is None:
        return None
    return d * math.sin(b), d * math.cos(b)


def _to_world(pose: tuple[float, float, float], x: float, z: float) -> tuple[float, float]:
    n, e, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return n + z * c - x * s, e + z * s + x * c


def history_point(t: float, track: Any, telemetry: Any, setpoints: float | None = None) -> HistoryPoint:
    """Reduce one frame (live objects or log dicts) to a plot point."""
    pose = _pose(telemetry)
    vip_cam = _vip_cam(track)
    dist = _num(_get(track, "distance")) if _get(track, "status") in _PLACED else None
    drone = (pose[0], pose[1]) if pose else None
    vip = _to_world(pose, *vip_cam) if pose and vip_cam else None
    return HistoryPoint(float(t), dist, drone, vip, setpoints)


def landing_confirmed(telemetry: Any) -> bool:
    """True once telemetry shows the autopilot in a LAND mode or the drone on the ground."""
    if not telemetry:
        return False
    mode = str(_get(telemetry, "mode") or "").upper()
    return "LAND" in mode or bool(_get(telemetry, "landed")) or _get(telemetry, "armed") is False


def percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    s = sorted(values)
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _hazards(record: Mapping[str, Any], pose, vip_cam) -> list[dict]:
    out = []
    for hz in record.get("hazards") or []:
        if not isinstance(hz, Mapping):
            continue
        lat, ahead = _num(hz.get("lateral")), _num(hz.get("ahead"))
        pos = None
        if pose and vip_cam and lat is not None and ahead is not None:
            pos = _to_world(pose, vip_cam[0] + lat, vip_cam[1] + ahead)
        out.append({"id": hz.get("id"), "class": hz.get("class_name"), "level": hz.get("level"),
                    "distance_to_vip_m": _num(hz.get("distance_to_vip")), "side": hz.get("side"),
                    "n": pos[0] if pos else None, "e": pos[1] if pos else None})
    return out


def _setpoint_rate(history: Sequence[HistoryPoint], window_s: float = 2.0) -> float | None:
    pts = [p for p in history if p.setpoints is not None]
    if len(pts) < 2:
        return None
    last = pts[-1]
    first = next((p for p in pts if p.t >= last.t - window_s), pts[0])
    if first is last:
        first = pts[-2]
    dt = last.t - first.t
    return (last.setpoints - first.setpoints) / dt if dt > 0 else None  # type: ignore[operator]


EMPTY_STATE: dict[str, Any] = {
    "t": None, "state": "waiting", "reason": "no frame yet", "action": None, "vip_distance_m": None,
    "battery": None, "battery_voltage_v": None, "link_ok": None, "drone": None, "vip": None, "hazards": [], "track": {"drone": [], "vip": []},
    "distance_history": [], "cues": [], "landing_confirmed": False,
}


def build_state(record: Mapping[str, Any], history: Sequence[HistoryPoint], cues: Sequence[Mapping[str, Any]],
                extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The `/api/state` document for one record, its recent history and the cue log."""
    track, tel = record.get("track") or None, record.get("telemetry") or None
    pose = _pose(tel)
    vip_cam = _vip_cam(track)
    vip = _to_world(pose, *vip_cam) if pose and vip_cam else None
    latency = _num(record.get("latency"))
    doc: dict[str, Any] = {
        "t": _num(record.get("t")),
        "frame": record.get("frame"),
        "state": record.get("state"),
        "reason": record.get("reason") or "",
        "action": record.get("action"),
        "vip_distance_m": _num(_get(track, "distance")) if _get(track, "status") in _PLACED else None,
        "vip_track_status": _get(track, "status"),
        "battery": _num(_get(tel, "battery")),
        "battery_voltage_v": _num(_get(tel, "battery_voltage")),  # the whole pack; None when not reported
        "link_ok": bool(_get(tel, "link_ok")) if tel else False,
        "heartbeat_age_s": _num(_get(tel, "heartbeat_age")),
        "autopilot_mode": _get(tel, "mode"),
        "armed": _get(tel, "armed"),
        "altitude_m": _num(_get(tel, "altitude")),
        "pilot_override": bool(_get(tel, "pilot_override")),
        "landing_confirmed": landing_confirmed(tel),
        "latency_s": latency,
        "setpoint_rate_hz": _setpoint_rate(history),
        "identity_ambiguous": bool(record.get("identity_ambiguous")),
        "drone": {"n": pose[0], "e": pose[1], "yaw": pose[2]} if pose else None,
        "vip": {"n": vip[0], "e": vip[1]} if vip else None,
        "hazards": _hazards(record, pose, vip_cam),
        "track": {"drone": [list(p.drone) for p in history if p.drone],
                  "vip": [list(p.vip) for p in history if p.vip]},
        "distance_history": [[p.t, p.vip_distance] for p in history],
        "cues": list(cues),
        "errors": list(record.get("errors") or []),
    }
    if extra:
        doc.update(extra)
    return doc
