"""Closed-loop metrics from a flight log's records (the `metrics.json` schema of DESIGN.md).

Each frame record carries the mission's estimates, track, state and cues, and (in the
simulator) a `truth` entry written by the runner: the true VIP distance, heights,
object boxes and their true distances to the VIP. Everything here is a pure
function of those records, so `neo-flight replay` can recompute it from a log.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from safety.zones import classify
from sim_sitl.strict_cues import box_iou, strict_cue_metrics
from sim_sitl.identity_metrics import identity_metrics

__all__ = ["compute_metrics", "error_stats", "match_estimates"]

VIP_METHODS = ("regression", "neo", "geometric", "vest_width")
OBSTACLE_METHODS = ("neo", "geometric")
#: A cue counts for a true hazard episode if it names the hazard within this long after it began.
CUE_WINDOW_S = 3.0


def error_stats(errors: Sequence[float], signed: bool = True) -> dict[str, float | None | int]:
    """median_abs, p95_abs, median_signed (true - predicted, the paper's sign) and count."""
    e = np.asarray([x for x in errors if x is not None and math.isfinite(x)], dtype=float)
    if e.size == 0:
        return {"median_abs": None, "p95_abs": None, "median_signed": None, "count": 0}
    a = np.abs(e)
    out: dict[str, float | None | int] = {
        "median_abs": float(np.median(a)),
        "p95_abs": float(np.percentile(a, 95)),
        "count": int(e.size),
    }
    if signed:
        out["median_signed"] = float(np.median(e))
    return out


def match_estimates(estimates: Sequence[Mapping[str, Any]], objects: Sequence[Mapping[str, Any]],
                    min_iou: float = 0.3) -> list[tuple[Mapping[str, Any], Mapping[str, Any]]]:
    """Pair obstacle estimates with true objects by best box IoU (class must agree loosely)."""
    pairs = []
    for est in estimates:
        best, best_iou = None, min_iou
        for obj in objects:
            if obj.get("is_vip") or obj.get("box") is None:
                continue
            iou = box_iou(est["box"], obj["box"])
            if iou > best_iou:
                best, best_iou = obj, iou
        if best is not None:
            pairs.append((est, best))
    return pairs


def _frames(records: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in records if r.get("type") == "frame"]


def compute_metrics(
    records: Iterable[Mapping[str, Any]],
    *,
    scenario: str,
    seed: int,
    sim_seconds: float,
    wall_seconds: float,
    d_band: tuple[float, float] = (2.0, 4.0),
    bands: tuple[float, float] = (1.5, 5.5),
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The metrics.json dictionary (DESIGN.md schema, extra keys under their own names)."""
    frames = _frames(records)
    truth_frames = [r for r in frames if r.get("truth")]
    metrics: dict[str, Any] = {
        "scenario": scenario,
        "seed": seed,
        "sim_seconds": sim_seconds,
        "wall_seconds": wall_seconds,
        "realtime_factor": (sim_seconds / wall_seconds) if wall_seconds > 0 else None,
    }
    metrics["follow"] = _follow_metrics(truth_frames, d_band)
    metrics["vip_distance_error_m"] = _vip_errors(truth_frames)
    metrics["obstacle_distance_error_m"] = _obstacle_errors(truth_frames)
    metrics["cues"] = _cue_metrics(truth_frames, bands, sim_seconds)
    metrics["cues"]["strict"] = strict_cue_metrics(truth_frames, bands)  # issue 14: by object and level
    metrics["failsafe"] = _failsafe(frames)
    metrics["collisions"] = _collisions(truth_frames)
    metrics["setpoint_rate_hz"] = _setpoint_rate(truth_frames)
    metrics["identity"] = identity_metrics(truth_frames)
    if extra:
        for k, v in extra.items():
            metrics.setdefault(k, v)
    return metrics


def _acquired_index(frames: Sequence[Mapping[str, Any]]) -> int | None:
    for i, r in enumerate(frames):
        if r.get("state") == "follow":
            return i
    return None


def _follow_metrics(frames: Sequence[Mapping[str, Any]], d_band: tuple[float, float]) -> dict[str, Any]:
    i0 = _acquired_index(frames)
    airborne = [r for r in frames if r["truth"].get("airborne")]
    min_d = min((r["truth"]["vip_distance"] for r in airborne), default=None)
    if i0 is None:
        return {"time_in_band_frac": None, "min_vip_distance_m": min_d, "h_offset_rms_error_m": None,
                "acquired_at_s": None}
    # the following phase: from acquisition until the mission first lands (a stop or a failsafe)
    end = next((j for j in range(i0, len(frames)) if frames[j].get("state") in ("land", "landed", "emergency")),
               len(frames))
    after = [r for r in frames[i0:end] if r["truth"].get("airborne")]
    following = [r for r in after if r.get("state") == "follow"]
    in_band = [d_band[0] <= r["truth"]["vip_distance"] <= d_band[1] for r in after]
    h_err = [r["truth"]["h_offset"] - r["truth"]["h_target"] for r in following
             if r["truth"].get("h_target") is not None]
    return {
        "time_in_band_frac": float(np.mean(in_band)) if in_band else None,
        "min_vip_distance_m": min_d,
        "h_offset_rms_error_m": float(np.sqrt(np.mean(np.square(h_err)))) if h_err else None,
        "acquired_at_s": frames[i0]["t"],
    }


def _vip_errors(frames: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-source errors against the truth at the estimate's capture (`scene_frame`: perception may be
    late); the filtered track, predicted to the command time, against the truth of its own frame."""
    errs: dict[str, list[float]] = {m: [] for m in (*VIP_METHODS, "filtered")}
    by_frame = {r.get("frame"): r["truth"] for r in frames}
    for r in frames:
        truth = r["truth"]
        d_true = truth.get("vip_distance_cam")
        # only airborne frames: a landed drone watching the VIP walk 8-15 m away is not following
        if d_true is None or not truth.get("vip_visible") or not truth.get("airborne"):
            continue
        cap = by_frame.get(r.get("scene_frame", r.get("frame"))) or truth
        d_cap = cap.get("vip_distance_cam") if cap.get("vip_visible") else None
        for e in (r.get("estimates") or {}).get("vip", []):
            if e["method"] in errs and e.get("distance") is not None and d_cap is not None:
                errs[e["method"]].append(d_cap - e["distance"])
        tr = r.get("track")
        if tr and tr.get("status") == "tracking" and tr.get("distance") is not None:
            errs["filtered"].append(d_true - tr["distance"])
    return {m: error_stats(v) for m, v in errs.items()}


def _obstacle_errors(frames: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, dict[str, list[float]]] = {m: {} for m in OBSTACLE_METHODS}
    by_frame = {r.get("frame"): r["truth"] for r in frames}
    for r in frames:
        # the truth of the frame the estimates were captured from (perception may be late)
        objs = (by_frame.get(r.get("scene_frame", r.get("frame"))) or r["truth"]).get("objects", [])
        ests = (r.get("estimates") or {}).get("obstacles", [])
        for method in OBSTACLE_METHODS:
            mine = [e for e in ests if e["method"] == method and e.get("distance") is not None]
            for est, obj in match_estimates(mine, objs):
                out[method].setdefault(obj["class"], []).append(obj["distance_cam"] - est["distance"])
    return {m: {c: {k: v for k, v in error_stats(errs).items() if k != "median_signed"}
                for c, errs in sorted(per.items())} for m, per in out.items()}


def _true_episodes(frames: Sequence[Mapping[str, Any]], bands: tuple[float, float]) -> list[dict[str, Any]]:
    """Episodes of a true hazard: a visible object in a band, ahead of the VIP, during the flight."""
    open_eps: dict[tuple[int, str], dict[str, Any]] = {}
    episodes: list[dict[str, Any]] = []
    for r in frames:
        t = r["t"]
        if r.get("state") not in ("follow", "hold"):
            continue
        seen = set()
        for obj in r["truth"].get("objects", []):
            if obj.get("is_vip") or obj.get("box") is None or obj.get("ahead", 0.0) < 0.0:
                continue
            level = classify(obj["distance_to_vip"], bands)
            if level is None:
                continue
            key = (obj["id"], level)
            seen.add(key)
            ep = open_eps.get(key)
            if ep is None:
                ep = {"id": obj["id"], "class": obj["class"], "level": level, "start": t, "end": t}
                open_eps[key] = ep
                episodes.append(ep)
            ep["end"] = t
        for key in [k for k in open_eps if k not in seen]:
            # a one-frame gap does not end an episode; a second one does
            ep = open_eps[key]
            if t - ep["end"] > 0.5:
                del open_eps[key]
    return episodes


def _cue_metrics(frames: Sequence[Mapping[str, Any]], bands: tuple[float, float], sim_seconds: float) -> dict[str, Any]:
    episodes = [ep for ep in _true_episodes(frames, bands) if ep["end"] - ep["start"] >= 0.5]
    cues = [(r["t"], _cue_class(r, c)) for r in frames for c in (r.get("cues") or []) if c.get("kind") == "hazard"]
    latencies = []
    cued = 0
    for ep in episodes:
        # a cue given up to 1 s before the true episode counts too (the estimate can lead the truth)
        hit = next((t for t, cls in cues
                    if ep["start"] - 1.0 <= t <= max(ep["end"], ep["start"] + CUE_WINDOW_S) and cls == ep["class"]),
                   None)
        if hit is not None:
            cued += 1
            latencies.append(max(0.0, hit - ep["start"]))
    # a hazard cue is a false alarm when no true object of its class was near the VIP's caution band
    false = sum(1 for t, cls in cues if cls not in _classes_near(frames, t, bands[1]))
    flight_min = max(sim_seconds, 1e-9) / 60.0
    return {
        "hazards_true": len(episodes),
        "hazards_cued": cued,
        "recall": (cued / len(episodes)) if episodes else None,
        "false_alarms_per_min": false / flight_min,
        "latency_s_p95": float(np.percentile(latencies, 95)) if latencies else None,
        "hazard_cues": len(cues),
        "false_alarms": false,
    }


def _cue_class(record: Mapping[str, Any], cue: Mapping[str, Any]) -> str | None:
    """The class of the hazard a cue names (looked up by hazard id in the same record)."""
    for h in record.get("hazards") or []:
        if h.get("id") == cue.get("hazard_id"):
            return h.get("class_name")
    return None


def _classes_near(frames: Sequence[Mapping[str, Any]], t: float, caution_m: float, margin: float = 1.0) -> set:
    """Classes of true visible objects within caution + margin of the VIP within 1 s of time t."""
    out = set()
    for r in frames:
        if abs(r["t"] - t) > 1.0:
            continue
        for obj in r["truth"].get("objects", []):
            if not obj.get("is_vip") and obj.get("box") is not None and obj["distance_to_vip"] <= caution_m + margin:
                out.add(obj["class"])
    return out


def _failsafe(frames: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    events = []
    prev = None
    for r in frames:
        st = r.get("state")
        if st != prev:
            events.append({"t": r["t"], "state": st, "reason": r.get("reason", "")})
            prev = st
    last = frames[-1] if frames else {}
    tel = last.get("telemetry") or {}
    final = last.get("state")
    if final == "landed" and not tel.get("armed", False):
        outcome = "landed_disarmed"
    elif final == "landed":
        outcome = "landed"
    else:
        outcome = f"ended_in_{final}"
    return {"events": events, "outcome": outcome}


def _collisions(frames: Sequence[Mapping[str, Any]]) -> int:
    count, inside = 0, False
    for r in frames:
        hit = bool(r["truth"].get("collision"))
        if hit and not inside:
            count += 1
        inside = hit
    return count


def _setpoint_rate(frames: Sequence[Mapping[str, Any]]) -> float | None:
    """Mean setpoint rate the vehicle received while the mission was commanding motion."""
    active = [r for r in frames if r.get("state") in ("follow", "hold") and r["truth"].get("setpoints") is not None]
    if len(active) < 2:
        return None
    span = active[-1]["t"] - active[0]["t"]
    n = active[-1]["truth"]["setpoints"] - active[0]["truth"]["setpoints"]
    return n / span if span > 0 else None


def recalibration_effect(records: Iterable[Mapping[str, Any]], t_change: float, t_settled: float) -> dict[str, Any]:
    """What dynamic recalibration bought after a scene change (scenario times).

    On the same frames after the change has settled (scenario time >= `t_settled`), Neo's error
    with the coefficients it actually used (`recalibrated`) against the error the calibration-time
    coefficients would have given (`uncorrected`: the first frame's (m, s) applied to the same
    scores), for the VIP and for the obstacles.
    """
    frames = [r for r in _frames(records) if r.get("truth")]
    recal_ts = [r["truth"]["scenario_t"] for r in frames
                if r.get("recalibrated") and r["truth"].get("scenario_t", -1.0) >= t_change]
    coeffs = next((r["neo_coefficients"] for r in frames if r.get("neo_coefficients")), None)
    out: dict[str, Any] = {"change_at_s": t_change, "settled_at_s": t_settled,
                           "recalibrations_after_change": len(recal_ts),
                           "first_recalibration_s": recal_ts[0] if recal_ts else None,
                           "calibration_coefficients": coeffs}
    if coeffs is None:
        return out
    m0, s0 = coeffs
    errs: dict[str, dict[str, list[float]]] = {k: {"recalibrated": [], "uncorrected": []} for k in ("vip", "obstacles")}
    for r in frames:
        if r["truth"].get("scenario_t", -1.0) < t_settled:
            continue
        est = r.get("estimates") or {}
        d_true = r["truth"].get("vip_distance_cam")
        for e in est.get("vip", []):
            if e["method"] == "neo" and d_true is not None and e.get("score") is not None:
                errs["vip"]["recalibrated"].append(d_true - e["distance"])
                errs["vip"]["uncorrected"].append(d_true - (m0 * e["score"] + s0))
        mine = [e for e in est.get("obstacles", []) if e["method"] == "neo" and e.get("score") is not None]
        for e, o in match_estimates(mine, r["truth"].get("objects", [])):
            errs["obstacles"]["recalibrated"].append(o["distance_cam"] - e["distance"])
            errs["obstacles"]["uncorrected"].append(o["distance_cam"] - (m0 * e["score"] + s0))
    for k, v in errs.items():
        out[k] = {name: error_stats(x) for name, x in v.items()}
    return out


def min_setpoint_rate(frames: list[dict], window_s: float = 1.0) -> float | None:
    """Lowest setpoint rate over any 1 s window while the mission commanded motion."""
    active = [r for r in frames if r.get("state") in ("follow", "hold") and (r.get("truth") or {}).get("setpoints") is not None]
    if len(active) < 2 or active[-1]["t"] - active[0]["t"] < window_s:
        return None
    lo = math.inf
    j = 0
    for i, r in enumerate(active):
        while active[j]["t"] < r["t"] - window_s:
            j += 1
        if r["t"] - active[0]["t"] < window_s:
            continue
        span = r["t"] - active[j]["t"]
        if span >= 0.9 * window_s:
            lo = min(lo, (r["truth"]["setpoints"] - active[j]["truth"]["setpoints"]) / span)
    return None if lo is math.inf else lo
