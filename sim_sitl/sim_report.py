"""`report.md` of a simulated flight: the headline numbers against the acceptance targets."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["write_report", "TARGETS"]

#: Acceptance targets of the follow mission (issue: "The follow mission and closed-loop SITL").
TARGETS = {
    "time_in_band_frac": (">=", 0.95),
    "min_vip_distance_m": (">=", 1.8),
    "filtered_median_abs_m": ("<=", 0.15),
    "recall": (">=", 0.95),
    "false_alarms_per_min": ("<=", 1.0),
    "setpoint_rate_hz": (">=", 10.0),
    "collisions": ("<=", 0),
}


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def _check(name: str, value: Any) -> str:
    op, target = TARGETS[name]
    if value is None:
        return "n/a"
    ok = value >= target if op == ">=" else value <= target
    return f"{'pass' if ok else 'FAIL'} ({op} {target})"


def write_report(path: str | Path, metrics: Mapping[str, Any], plots: Sequence[Path], scenario: Any) -> Path:
    """Write the markdown report; returns its path."""
    m = metrics
    f = m["follow"]
    filt = m["vip_distance_error_m"].get("filtered", {})
    cues = m["cues"]
    lines = [
        f"# Simulated flight: {m['scenario']} (seed {m['seed']})",
        "",
        f"{getattr(scenario, 'description', '')}",
        "",
        f"- simulated {m['sim_seconds']:.1f} s in {m['wall_seconds']:.1f} s wall "
        f"(realtime factor {_fmt(m['realtime_factor'])})",
        f"- outcome: **{m['failsafe']['outcome']}**; recalibrations: {m.get('recalibrations', 0)}",
        "",
        "## Acceptance numbers",
        "",
        "| metric | value | target |",
        "|---|---|---|",
        f"| time with true distance in [2, 4] m after acquisition | {_fmt(f['time_in_band_frac'])} | "
        f"{_check('time_in_band_frac', f['time_in_band_frac'])} |",
        f"| closest approach to the VIP, m | {_fmt(f['min_vip_distance_m'])} | "
        f"{_check('min_vip_distance_m', f['min_vip_distance_m'])} |",
        f"| filtered VIP distance, median abs error, m | {_fmt(filt.get('median_abs'))} | "
        f"{_check('filtered_median_abs_m', filt.get('median_abs'))} |",
        f"| hazard recall | {_fmt(cues['recall'])} ({cues['hazards_cued']}/{cues['hazards_true']}) | "
        f"{_check('recall', cues['recall'])} |",
        f"| false alarms per minute | {_fmt(cues['false_alarms_per_min'])} | "
        f"{_check('false_alarms_per_min', cues['false_alarms_per_min'])} |",
        f"| setpoint rate, Hz (lowest 1 s window: {_fmt(m.get('setpoint_rate_min_hz'))}) | "
        f"{_fmt(m['setpoint_rate_hz'])} | {_check('setpoint_rate_hz', m['setpoint_rate_hz'])} |",
        f"| collisions | {m['collisions']} | {_check('collisions', m['collisions'])} |",
        f"| h' RMS error against its line, m | {_fmt(f['h_offset_rms_error_m'])} | |",
        "",
        "## VIP distance error (true - estimated), m",
        "",
        "| method | median abs | p95 abs | median signed | frames |",
        "|---|---|---|---|---|",
    ]
    for method, s in m["vip_distance_error_m"].items():
        lines.append(f"| {method} | {_fmt(s.get('median_abs'))} | {_fmt(s.get('p95_abs'))} | "
                     f"{_fmt(s.get('median_signed'))} | {s.get('count', 0)} |")
    lines += ["", "## Obstacle distance error, m", "", "| method | class | median abs | p95 abs | frames |",
              "|---|---|---|---|---|"]
    for method, per in m["obstacle_distance_error_m"].items():
        for cls, s in per.items():
            lines.append(f"| {method} | {cls} | {_fmt(s.get('median_abs'))} | {_fmt(s.get('p95_abs'))} | "
                         f"{s.get('count', 0)} |")
    lines += ["", "## Supervisor states", ""]
    for ev in m["failsafe"]["events"]:
        lines.append(f"- t={ev['t']:.2f} s: **{ev['state']}** — {ev['reason']}")
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    else:
        lines += ["", "No plots: matplotlib is not installed (`pip install 'neo-flight[report]'`)."]
    p = Path(path)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p
