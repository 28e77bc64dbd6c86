"""PNG plots of a flight from its log records (matplotlib, the optional `report` extra)."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["plots_available", "write_flight_plots"]

log = logging.getLogger(__name__)

LEVEL_COLOURS = {"imminent": "tab:red", "caution": "tab:orange"}


def plots_available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def write_flight_plots(records: Sequence[Mapping[str, Any]], out_dir: str | Path,
                       d_band: tuple[float, float] = (2.0, 4.0)) -> list[Path]:
    """Distance, height, trajectory and hazard/cue timeline plots; [] when matplotlib is missing."""
    if not plots_available():
        log.warning("matplotlib is not installed (pip install 'neo-flight[report]'): no plots written")
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames = [r for r in records if r.get("type") == "frame"]
    written = []
    for name, fn in (
        ("distance.png", _distance),
        ("height.png", _height),
        ("trajectory.png", _trajectory),
        ("timeline.png", _timeline),
    ):
        fig = plt.figure(figsize=(9, 4.5))
        try:
            fn(fig, frames, d_band)
            fig.tight_layout()
            fig.savefig(out / name, dpi=90)
            written.append(out / name)
        finally:
            plt.close(fig)
    return written


def _series(frames, getter):
    ts, vs = [], []
    for r in frames:
        try:
            v = getter(r)
        except (KeyError, TypeError, IndexError):
            v = None
        if v is not None:
            ts.append(r["t"])
            vs.append(v)
    return ts, vs


def _distance(fig, frames, d_band):
    ax = fig.add_subplot(111)
    ax.axhspan(d_band[0], d_band[1], color="tab:green", alpha=0.12, label=f"[{d_band[0]:g}, {d_band[1]:g}] m band")
    ax.plot(*_series(frames, lambda r: r["truth"]["vip_distance"]), "k-", lw=1.5, label="true")
    for method, style in (("regression", "g."), ("neo", "m."), ("geometric", "c."), ("vest_width", "y.")):
        ax.plot(*_series(frames, lambda r, m=method: _method(r, m)), style, ms=2, label=method)
    ax.plot(*_series(frames, lambda r: r["track"]["distance"]), "b-", lw=1, label="filtered")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("VIP distance [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("VIP distance: true vs estimated vs filtered")


def _method(r, method):
    for e in (r.get("estimates") or {}).get("vip", []):
        if e["method"] == method:
            return e["distance"]
    return None


def _height(fig, frames, d_band):
    ax = fig.add_subplot(111)
    t_lo, lo = _series(frames, lambda r: r["truth"]["h_band"][0])
    t_hi, hi = _series(frames, lambda r: r["truth"]["h_band"][1])
    if lo and hi and len(lo) == len(hi):
        ax.fill_between(t_lo, lo, hi, color="tab:blue", alpha=0.12, label="FoV band")
    ax.plot(*_series(frames, lambda r: r["truth"]["h_target"]), "b--", lw=1, label="target h'")
    ax.plot(*_series(frames, lambda r: r["truth"]["h_offset"]), "k-", lw=1.2, label="h' (drone - VIP height)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("h' [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Height offset against its target and the FoV band")


def _trajectory(fig, frames, d_band):
    ax = fig.add_subplot(111)
    _, drone = _series(frames, lambda r: r["truth"]["drone"][:2])
    _, vip = _series(frames, lambda r: r["truth"]["vip"][:2])
    if drone:
        ax.plot([p[1] for p in drone], [p[0] for p in drone], "b-", label="drone")
    if vip:
        ax.plot([p[1] for p in vip], [p[0] for p in vip], "k-", label="VIP")
    seen = set()
    for r in frames:
        for o in (r.get("truth") or {}).get("world_objects", []):
            if o["id"] in seen:
                continue
            seen.add(o["id"])
            ax.plot(o["position"][1], o["position"][0], "s", color="tab:red", ms=4)
            ax.annotate(o["class"], (o["position"][1], o["position"][0]), fontsize=7)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax.set_title("Top-down trajectories")


def _timeline(fig, frames, d_band):
    ax = fig.add_subplot(111)
    ids: dict[Any, int] = {}
    for r in frames:
        for h in r.get("hazards") or []:
            row = ids.setdefault(h["id"], len(ids))
            ax.plot(r["t"], row, "|", color=LEVEL_COLOURS.get(h["level"], "grey"), ms=8)
    for r in frames:
        for c in r.get("cues") or []:
            ax.axvline(r["t"], color="tab:purple" if c.get("kind") == "hazard" else "tab:gray", lw=0.6, alpha=0.6)
            ax.annotate(c.get("text", ""), (r["t"], len(ids) + 0.2), rotation=70, fontsize=6)
    ax.set_yticks(range(len(ids)))
    ax.set_yticklabels([f"hazard {k}" for k in ids])
    ax.set_xlabel("time [s]")
    ax.set_title("Hazards (red imminent, orange caution) and cues")
