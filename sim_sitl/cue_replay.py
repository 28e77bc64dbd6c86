"""Replay a flight log's perception estimates through the hazard stack and score the cues again.

The hazard zones and the cue policy only read perception's estimates (`estimates` in each frame
record) and the supervisor's state; while following, hazards steer nothing (the supervisor looks at
them only before take-off). So a log replays the cue half of a flight exactly: change the zones,
the fusion or the cue policy, replay yesterday's flights, and `strict_cue_metrics` says what the
change does on the very same perception output. That is how issue 14's false alarms were found and
fixed; `python -m sim_sitl.cue_replay RUN_DIR ...` prints each run's strict figures and the pool.

The records must carry what the zones use: each estimate's `det_score`, `span_x` (with
`span_at_edge_depth`), `truncated` and `side_cut` (logs older than `side_cut` replay every box as whole)
(`neo_flight/app/mission.py` logs them since issue 14), and each frame's `capture_t` and `vip_walk_mps`
(the VIP's walk the zones move their tracks by; `vip_speed_of`).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Iterable, Mapping, Sequence

from controllers.own_motion import forward_speed
from neo_flight.config import FlightConfig
from neo_flight.estimation.fusion import fuse_per_detection
from neo_flight.types import Box, Detection, ObjectEstimate
from safety.cues import CuePolicy
from safety.zone_reference import vest_reference_reliable
from safety.zones import HazardZones
from sim_sitl.strict_cues import strict_cue_metrics

__all__ = ["replay_cues", "estimates_of", "vip_speed_of", "main"]


def _estimate(e: Mapping[str, Any], det: Detection) -> ObjectEstimate:
    span = tuple(e["span_x"]) if e.get("span_x") else None
    return ObjectEstimate(det, e["method"], float(e["distance"]), float(e["bearing"]), tuple(e["position"]),
                          bool(e.get("extrapolated", False)), e.get("score"), e.get("depth_age_s"), span,
                          bool(e.get("truncated", False)),
                          span_at_edge_depth=bool(e.get("span_at_edge_depth", False)),
                          side_cut=bool(e.get("side_cut", False)))


def estimates_of(items: Iterable[Mapping[str, Any]]) -> list[ObjectEstimate]:
    """Logged estimates as `ObjectEstimate`s, one `Detection` per detected box (as perception made them:
    the fusion groups a detection's estimates by that object)."""
    dets: dict[tuple, Detection] = {}
    out = []
    for e in items:
        key = (e["class"], tuple(e["box"]), bool(e.get("is_vip", False)))
        det = dets.get(key)
        if det is None:
            score = e.get("det_score")
            det = dets[key] = Detection(Box(*map(float, e["box"])), e["class"], 1.0 if score is None else float(score),
                                        bool(e.get("is_vip", False)), e.get("track_id"))
        out.append(_estimate(e, det))
    return out


def vip_speed_of(r: Mapping[str, Any], following: bool = True) -> float | None:
    """The VIP's ground speed the mission gave the zones in a frame record (`vip_walk_mps`). Logs older than
    that key are read by `neo_flight.app.zone_walk.zone_walk_speed`'s rule (`following`: the state the frame
    started in, the previous record's): none unless following and tracking on live telemetry; then the track's
    `ground_speed`, or before that field its `rate` plus the drone's forward speed from the logged telemetry
    (NED velocity and yaw), which is how the filter forms it."""
    if "vip_walk_mps" in r:
        return r["vip_walk_mps"]
    track = r.get("track") or {}
    tel = r.get("telemetry") or {}
    if not following or track.get("status") != "tracking" or not tel.get("link_ok"):
        return None
    if "ground_speed" in track:
        return track["ground_speed"]
    att = tel.get("attitude")
    own = forward_speed(SimpleNamespace(velocity=tel.get("velocity"),
                                        yaw=att[2] if isinstance(att, (list, tuple)) and len(att) == 3 else None))
    try:
        return None if own is None else float(track["rate"]) + own
    except (KeyError, TypeError, ValueError):
        return None


def _hazard_record(h: Any) -> dict[str, Any]:
    return dataclasses.asdict(h)


def replay_cues(records: Iterable[Mapping[str, Any]], config: FlightConfig | None = None) -> list[dict[str, Any]]:
    """The frame records with `hazards` and `cues` replaced by what the current stack makes of their
    estimates (the same calls, in the same order, as the mission loop)."""
    cfg = config or FlightConfig()
    zc = cfg.safety.zones
    zones = HazardZones(zc)
    policy = CuePolicy(cfg.safety.cues, bands_m=(zc.imminent_m, zc.caution_m))
    state = "preflight"
    out = []
    for r in records:
        if r.get("type") != "frame":
            continue
        t = float(r["t"])
        following = state == "follow"  # the state the frame started in (the zones run before the supervisor)
        if r.get("state") != state:
            state = r.get("state")
            policy.on_state(t, state, r.get("reason", ""))
        if "estimates" in r:
            obstacles = fuse_per_detection(estimates_of(r["estimates"]["obstacles"]), zc.method)
            update = zones.update(t, estimates_of(r["estimates"]["vip"]), obstacles,
                                  vip_reliable=vest_reference_reliable(r.get("heights_may_read_far"),
                                                                       r.get("reference_reliable", True)),
                                  capture_t=r.get("capture_t"), vip_speed_mps=vip_speed_of(r, following))
            policy.on_zones(t, update)
            hazards = update.hazards
        else:
            hazards = zones.current()
        said = []
        while (c := policy.next(t)) is not None:
            said.append({"t": c.t, "text": c.text, "kind": c.kind, "level": c.level, "hazard_id": c.hazard_id})
        out.append({**r, "hazards": [_hazard_record(h) for h in hazards], "cues": said})
    return out


def _read(path: Path) -> list[dict[str, Any]]:
    log = path / "flight.jsonl" if path.is_dir() else path
    with open(log, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders (or flight.jsonl files)")
    args = ap.parse_args(argv)
    pool = {"episodes": 0, "cued_in_time": 0, "cues": 0, "wrong_cues": 0, "minutes": 0.0}
    for run in args.runs:
        s = strict_cue_metrics(replay_cues(_read(run)))
        imm = s["by_level"]["imminent"]
        pool["episodes"] += imm["episodes"]
        pool["cued_in_time"] += imm["cued_in_time"]
        pool["cues"] += s["cues"]
        pool["wrong_cues"] += s["wrong_cues"]
        pool["minutes"] += s["follow_minutes"]
        print(f"{run}: imminent in time {imm['cued_in_time']}/{imm['episodes']}, cues {s['cues']}, "
              f"wrong {s['wrong_cues']}")
    e, c = pool["episodes"], pool["cues"]
    print(f"pooled: imminent timely recall {pool['cued_in_time'] / e if e else float('nan'):.3f}, "
          f"precision {(c - pool['wrong_cues']) / c if c else float('nan'):.3f}, "
          f"false alarms/min {pool['wrong_cues'] / pool['minutes'] if pool['minutes'] else float('nan'):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
