"""Strict cue scoring from the flight log: by object and by level (`metrics.json` `cues.strict`).

A pure function of the frame records, so `neo-flight replay` and an outside checker get the same
numbers from a log. The rules (issue 14):

- True hazard distance: VIP position to the nearest point of the object's world footprint
  (`truth.objects[].footprint_distance_to_vip`; logs without it fall back to `distance_to_vip`).
- Episode of level L: a true object within L's outer edge (imminent 1.5 m, caution 5.5 m) for at
  least `MIN_EPISODE_S`, on frames where the mission is following (`state == "follow"`) and the
  object is visible (`box` not None) and ahead of the VIP (`ahead >= 0`). Gaps up to `JOIN_GAP_S`
  (a frame or two of occlusion) do not split an episode. An imminent episode lies inside a caution one.
- A cue names its object through its hazard: `cue.hazard_id` -> the same record's `hazards[]` entry
  -> its `box` -> the true object whose `box` overlaps it most in that frame (IoU >= `MIN_IOU`).
- Episode cued: a cue for THAT object, of level L or higher, within [start - 1 s, end]; cued in time
  (`timely`): within [start - 1 s, start + 0.5 s]. Latency: max(0, first such cue - start).
- Wrong cue (a false alarm): it matches no true object, or the object's true distance at cue time is
  outside its level's band widened by the margin: imminent [0, 1.5 + 0.3] m, caution
  [1.5 - 0.5, 5.5 + 0.5] m (so an under-call, "caution" for an object at 0.8 m, is wrong too).
- Rates per minute of following (frames with `state == "follow"`).
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["strict_cue_metrics", "footprint_distance", "LEVELS", "MARGIN_M", "MIN_EPISODE_S",
           "EARLY_S", "TIMELY_S", "MIN_IOU"]

LEVELS = ("imminent", "caution")
_RANK = {"caution": 1, "imminent": 2}
#: Tolerance on each level's band before a cue counts as wrong, m.
MARGIN_M = {"imminent": 0.3, "caution": 0.5}
MIN_EPISODE_S = 0.5
#: A cue this long before an episode starts counts (the estimate may lead the truth).
EARLY_S = 1.0
#: A timely cue comes at most this long after the episode starts.
TIMELY_S = 0.5
JOIN_GAP_S = 0.2
MIN_IOU = 0.1


def footprint_distance(point: Sequence[float], body: Any) -> float:
    """Horizontal distance from `point` (north, east, ...) to the nearest point of `body`'s footprint
    rectangle (a `sim_sitl.world.Body`: center, yaw, length along the heading, width across); 0 inside."""
    c, s = math.cos(body.yaw), math.sin(body.yaw)
    dn, de = point[0] - body.center[0], point[1] - body.center[1]
    along, across = c * dn + s * de, -s * dn + c * de
    da = max(0.0, abs(along) - 0.5 * body.length)
    dc = max(0.0, abs(across) - 0.5 * body.width)
    return math.hypot(da, dc)


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x1, y1, x2, y2) boxes given as sequences (flight-log boxes)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _true_distance(obj: Mapping[str, Any]) -> float:
    d = obj.get("footprint_distance_to_vip", obj.get("distance_to_vip"))
    return math.inf if d is None else float(d)


def _bands(bands: tuple[float, float]) -> dict[str, tuple[float, float]]:
    imminent, caution = bands
    return {"imminent": (0.0, imminent), "caution": (imminent, caution)}


def _episodes(frames: Sequence[Mapping[str, Any]], bands: tuple[float, float]) -> list[dict[str, Any]]:
    outer = {"imminent": bands[0], "caution": bands[1]}
    open_eps: dict[tuple[str, str], dict[str, Any]] = {}
    done: list[dict[str, Any]] = []
    for r in frames:
        if r.get("state") != "follow":
            continue
        t = float(r["t"])
        for obj in r["truth"].get("objects", []):
            if obj.get("is_vip") or obj.get("box") is None or (obj.get("ahead") or 0.0) < 0.0:
                continue
            d = _true_distance(obj)
            for level in LEVELS:
                if d > outer[level]:
                    continue
                key = (obj["id"], level)
                ep = open_eps.get(key)
                if ep is not None and t - ep["end"] > JOIN_GAP_S + 1e-9:
                    done.append(open_eps.pop(key))
                    ep = None
                if ep is None:
                    ep = open_eps[key] = {"id": obj["id"], "class": obj.get("class"), "level": level,
                                          "start": t, "end": t}
                ep["end"] = t
    done.extend(open_eps.values())
    return sorted((e for e in done if e["end"] - e["start"] >= MIN_EPISODE_S - 1e-9), key=lambda e: e["start"])


def _matched_cues(frames: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Every hazard cue with the true object it names (None: none) and that object's true distance."""
    out = []
    for r in frames:
        hazards = {h.get("id"): h for h in r.get("hazards") or []}
        objects = [o for o in (r.get("truth") or {}).get("objects", []) if not o.get("is_vip") and o.get("box")]
        for c in r.get("cues") or []:
            if c.get("kind") != "hazard" or c.get("level") not in _RANK:
                continue
            h = hazards.get(c.get("hazard_id"))
            box = h.get("box") if h else None
            best, best_iou = None, MIN_IOU
            if box is not None:
                for o in objects:
                    iou = box_iou(box, o["box"])
                    if iou >= best_iou:
                        best, best_iou = o, iou
            out.append({"t": float(c.get("t", r["t"])), "level": c["level"], "id": best["id"] if best else None,
                        "distance": _true_distance(best) if best else None})
    return out


def _wrong(cue: Mapping[str, Any], bands: tuple[float, float]) -> bool:
    if cue["id"] is None:
        return True
    lo, hi = _bands(bands)[cue["level"]]
    m = MARGIN_M[cue["level"]]
    return not (lo - m <= cue["distance"] <= hi + m) if cue["level"] == "caution" else cue["distance"] > hi + m


def _follow_minutes(frames: Sequence[Mapping[str, Any]]) -> float:
    total = 0.0
    for a, b in zip(frames, frames[1:]):
        if a.get("state") == "follow":
            total += max(0.0, float(b["t"]) - float(a["t"]))
    return total / 60.0


def _block(episodes: list[dict], cues: list[dict], minutes: float, bands: tuple[float, float]) -> dict[str, Any]:
    cued = timely = 0
    latencies = []
    for ep in episodes:
        hits = [c["t"] for c in cues if c["id"] == ep["id"] and _RANK[c["level"]] >= _RANK[ep["level"]]
                and ep["start"] - EARLY_S <= c["t"] <= ep["end"]]
        if hits:
            cued += 1
            first = min(hits)
            latencies.append(max(0.0, first - ep["start"]))
            timely += first <= ep["start"] + TIMELY_S
    wrong = sum(1 for c in cues if _wrong(c, bands))
    n_ep = len(episodes)
    return {
        "episodes": n_ep,
        "cued": cued,
        "cued_in_time": timely,
        "recall": cued / n_ep if n_ep else None,
        "timely_recall": timely / n_ep if n_ep else None,
        "cues": len(cues),
        "wrong_cues": wrong,
        "precision": (len(cues) - wrong) / len(cues) if cues else None,
        "false_alarms_per_min": wrong / minutes if minutes > 0 else None,
        "latency_s_p95": float(np.percentile(latencies, 95)) if latencies else None,
    }


def strict_cue_metrics(records: Iterable[Mapping[str, Any]],
                       bands: tuple[float, float] = (1.5, 5.5)) -> dict[str, Any]:
    """The `cues.strict` block: overall and `by_level` {imminent, caution} (see the module's rules)."""
    frames = [r for r in records if r.get("type") == "frame" and r.get("truth")]
    episodes = _episodes(frames, bands)
    cues = _matched_cues(frames)
    minutes = _follow_minutes(frames)
    out = _block(episodes, cues, minutes, bands)
    out["follow_minutes"] = minutes
    out["by_level"] = {lv: _block([e for e in episodes if e["level"] == lv], [c for c in cues if c["level"] == lv],
                                  minutes, bands) for lv in LEVELS}
    out["missed"] = [{k: e[k] for k in ("id", "level", "start", "end")} for e in episodes
                     if not any(c["id"] == e["id"] and _RANK[c["level"]] >= _RANK[e["level"]]
                                and e["start"] - EARLY_S <= c["t"] <= e["start"] + TIMELY_S for c in cues)][:20]
    return out
