"""The 2 m rule read back from a flight log alone: no setpoint towards the VIP while the TRUE distance is below d_min.

Per frame the log holds `truth.vip_distance` (true drone-to-VIP range), `truth.drone` ([n, e, d, yaw])
and `truth.vip` ([n, e]) written by the simulator, and the `guarded` command the mission sent. A
setpoint counts as "towards the VIP" when its horizontal part has a positive component along the
true direction from the drone to the VIP (body FRD, vx forward), above `eps` m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

__all__ = ["RuleReport", "check_rule"]


@dataclass(frozen=True)
class RuleReport:
    """What the log says about the rule: violations (t, true distance, speed towards the VIP) and the true minimum."""

    d_min: float
    true_min_m: float | None
    frames_checked: int
    violations: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def holds(self) -> bool:
        return not self.violations and (self.true_min_m is None or self.true_min_m >= self.d_min)


def _towards(cmd: Mapping[str, Any], truth: Mapping[str, Any]) -> float:
    n, e, _, yaw = truth["drone"]
    vn, ve = truth["vip"]
    b = math.atan2(ve - e, vn - n) - yaw
    return float(cmd.get("vx", 0.0)) * math.cos(b) + float(cmd.get("vy", 0.0)) * math.sin(b)


def check_rule(records: Iterable[Mapping[str, Any]], d_min: float = 2.0, eps: float = 1e-3) -> RuleReport:
    """Check every airborne frame of a simulator flight log against the d_min rule on the true distance."""
    violations: list[tuple[float, float, float]] = []
    true_min = math.inf
    n = 0
    for r in records:
        truth = r.get("truth") if r.get("type") == "frame" else None
        if not truth or not truth.get("airborne") or truth.get("vip_distance") is None:
            continue
        n += 1
        d = float(truth["vip_distance"])
        true_min = min(true_min, d)
        cmd = r.get("guarded")
        if d < d_min and isinstance(cmd, Mapping) and "drone" in truth and "vip" in truth:
            along = _towards(cmd, truth)
            if along > eps:
                violations.append((float(r["t"]), d, along))
    return RuleReport(d_min, None if n == 0 else true_min, n, violations)
