"""Issue 14 acceptance: the stack under the realistic error profile (sim_sitl/realistic/), strict scoring.

Long: default, obstacles, adversarial, turns, second_vest x seeds 0-9 against the issue's targets
(`sim_sitl.realistic.acceptance.TARGETS`), strict rates pooled over the seeds of a scenario. Short
(default run): one seed, 20 s: no collision, the 2 m rule, and no cue for a false positive - every
hazard cue names a real object (persistent ghosts are stopped by track-level confirmation).
"""
from __future__ import annotations

import pytest

from neo_flight.recorder import read_log
from sim_sitl.realistic.acceptance import SCENARIOS, misses, run_one, summarize
from sim_sitl.runner import RunOptions, SimRunner
from sim_sitl.strict_cues import _matched_cues


def test_short_realistic_flight_cues_only_real_objects(tmp_path):
    m = SimRunner(RunOptions(scenario="default", seed=0, duration=20.0, errors="realistic", out_dir=tmp_path,
                             plots=False)).run()
    assert m["collisions"] == 0
    assert m["follow"]["min_vip_distance_m"] >= 2.0
    frames = [r for r in read_log(tmp_path / "flight.jsonl") if r.get("type") == "frame" and r.get("truth")]
    cues = _matched_cues(frames)
    assert cues, "the bicycle the VIP passes was never cued"
    assert all(c["id"] is not None for c in cues), [c for c in cues if c["id"] is None]
    strict = m["cues"]["strict"]
    assert strict["by_level"]["imminent"]["episodes"] >= 1
    assert strict["by_level"]["imminent"]["recall"] == 1.0  # the bicycle's imminent episode was cued


@pytest.fixture(scope="module")
def grid_rows():
    """The realistic grid, flown once for both tests below: {scenario: [row per seed 0-9]}."""
    return {}


def _rows(grid_rows, scenario):
    if scenario not in grid_rows:
        grid_rows[scenario] = [run_one(scenario, seed, "realistic") for seed in range(10)]
    return grid_rows[scenario]


@pytest.mark.long
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_realistic_grid_keeps_the_safety_rules(grid_rows, scenario):
    rows = _rows(grid_rows, scenario)
    assert all(r["collisions"] == 0 for r in rows)
    assert all(r["true_min_m"] is not None and r["true_min_m"] >= 2.0 for r in rows), rows


@pytest.mark.long
@pytest.mark.xfail(strict=True, reason="issue 14 is open: under the realistic profile the stack misses the band, "
                                       "strict precision / false-alarm and imminent-recall targets (README table); "
                                       "strict, so the day it meets them this test says so")
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_realistic_acceptance_grid(grid_rows, scenario):
    summary = summarize(_rows(grid_rows, scenario))[0]
    assert not misses(summary), misses(summary)
