"""PNG figures of a campaign report (needs matplotlib: the `report` extra)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sim_sitl.campaign.stats import headline  # noqa: E402

__all__ = ["pass_rate_figure", "distribution_figure"]

_DIST = (("min_distance_m", "true min VIP distance, m", 2.0), ("time_in_band", "time in [2, 4] m", None),
         ("recall", "cue recall", None), ("false_alarms_per_min", "false alarms / min", None))


def pass_rate_figure(body: Mapping[str, Any], path: Path) -> bool:
    """Scenario × profile grid of pass rates, each cell labelled with k/n and its 95 % Wilson interval."""
    cells = [c for c in body["summary"]["pass_rates"] if c["pass"] is not None]
    if not cells:
        return False
    scen = sorted({c["scenario"] for c in cells})
    prof = list(dict.fromkeys(c["profile"] for c in cells))
    import numpy as np

    grid = np.full((len(scen), len(prof)), np.nan)
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(prof), 1.0 + 0.6 * len(scen)))
    for c in cells:
        i, j = scen.index(c["scenario"]), prof.index(c["profile"])
        p = c["pass"]
        grid[i, j] = p["rate"]
        ax.text(j, i, f"{p['k']}/{p['n']}\n[{100 * p['ci95'][0]:.0f}–{100 * p['ci95'][1]:.0f} %]",
                ha="center", va="center", fontsize=8)
    ax.imshow(grid, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(prof)), prof)
    ax.set_yticks(range(len(scen)), scen)
    ax.set_title("pass rate against each scenario's expect block (95 % Wilson CI)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def distribution_figure(body: Mapping[str, Any], path: Path) -> bool:
    """Per profile: the spread of the four headline numbers over the runs (box plots, every run a dot)."""
    per: dict = {}
    for r in body["runs"]:
        if r["status"] == "ok":
            per.setdefault(r["profile"], []).append(headline(r.get("metrics")))
    if not per:
        return False
    profiles = list(per)
    fig, axes = plt.subplots(1, len(_DIST), figsize=(3.2 * len(_DIST), 3.2))
    for ax, (key, label, line) in zip(axes, _DIST):
        data = [[h[key] for h in per[p] if h[key] is not None] for p in profiles]
        ax.boxplot([d if d else [float("nan")] for d in data], showfliers=False)
        for j, d in enumerate(data):
            ax.plot([j + 1] * len(d), d, ".", alpha=0.5, color="tab:blue")
        if line is not None:
            ax.axhline(line, color="red", lw=0.8, ls="--")
        ax.set_xticks(range(1, len(profiles) + 1), profiles, rotation=30, fontsize=8)
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
