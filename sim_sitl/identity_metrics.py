"""Whom did the drone follow? Per frame, the box the mission took for its VIP against the true boxes.

A frame counts for object X when the mission was following a tracked VIP and the VIP box it
used (the person box Neo scores, else the vest box) lies more inside X's true box than inside the
true VIP's (`truth.vip_box`), by containment = intersection / area of the mission's box. Ties go
to the VIP. The true boxes are those of the frame the estimate was captured on (`scene_frame`; with a
perception delay the estimate acted on is older than the frame it is logged with), else the logged
frame's own. The result feeds `expect.never_follow` (sim_sitl.expect).
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

__all__ = ["identity_metrics"]

#: A stranger must hold at least this much of the mission's VIP box to count.
MIN_CONTAINMENT = 0.5


def _containment(a: Sequence[float], b: Sequence[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    area = (a[2] - a[0]) * (a[3] - a[1])
    return ix * iy / area if area > 0 else 0.0


def _vip_box(record: Mapping[str, Any]) -> Sequence[float] | None:
    ests = (record.get("estimates") or {}).get("vip") or []
    for method in ("neo", "regression", "geometric"):
        for e in ests:
            if e.get("method") == method and e.get("box") is not None:
                return e["box"]
    return None


def identity_metrics(frames: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """{"frames_checked": n, "followed": {object_id: frames}} over following frames with a VIP box."""
    followed: dict[str, int] = {}
    checked = 0
    by_frame = {r.get("frame"): r.get("truth") for r in frames if r.get("truth")}
    for r in frames:
        truth = by_frame.get(r.get("scene_frame", r.get("frame"))) or r.get("truth") or {}
        tr = r.get("track") or {}
        if r.get("state") != "follow" or tr.get("status") != "tracking":
            continue
        box = _vip_box(r)
        if box is None:
            continue
        checked += 1
        vip_true = truth.get("vip_box")
        own = _containment(box, vip_true) if vip_true is not None else 0.0
        best, best_c = None, max(own, MIN_CONTAINMENT)
        for o in truth.get("objects", []):
            if o.get("box") is None or o.get("is_vip"):
                continue
            c = _containment(box, o["box"])
            if c > best_c:
                best, best_c = o["id"], c
        if best is not None:
            followed[best] = followed.get(best, 0) + 1
    return {"frames_checked": checked, "followed": followed}
