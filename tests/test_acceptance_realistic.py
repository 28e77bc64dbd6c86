"""Issue 14 acceptance: the stack under the realistic error profile (sim_sitl/realistic/), strict scoring.

Long: default, obstacles, adversarial, turns, second_vest x seeds 0-9 against the issue's targets
(`sim_sitl.realistic.acceptance.TARGETS`), strict rates pooled over the seeds of a scenario. Short
(default run): one seed, 20 s: no collision, the 2 m rule, and no cue for a false positive - every
hazard cue names a real object (persistent ghosts are stopped by track-level confirmation).
"""
from __future__ import annotations

import dataclasses

import pytest

from neo_flight.config import FlightConfig
from neo_flight.recorder import read_log
from sim_sitl.cue_replay import replay_cues
from sim_sitl.realistic.acceptance import SCENARIOS, misses, run_one, summarize
from sim_sitl.rule_check import check_rule
from sim_sitl.runner import RunOptions, SimRunner
from sim_sitl.strict_cues import _matched_cues, strict_cue_metrics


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
    # the log replays the cue half of the flight exactly (sim_sitl/cue_replay.py: how issue 14 was tuned)
    records = list(read_log(tmp_path / "flight.jsonl"))
    said = [(c["t"], c["text"], c["level"]) for r in frames for c in r.get("cues") or []]
    again = [(c["t"], c["text"], c["level"]) for r in replay_cues(records) if r.get("truth")
             for c in r["cues"]]
    assert again == said
    assert strict_cue_metrics(replay_cues(records)) == strict


def test_bend_onset_keeps_2m_on_the_true_distance():
    """`adversarial` seed 2 (realistic), the bend's onset: the VIP stops walking to bend while the drone flies at
    1.35 m/s and every source reads 10-60 % far at once (the vest box shrinks, Neo drifts). With the stopping
    envelope braking at 1.5 m/s^2 against a simulated airframe that braked at only 0.8 m/s^2, the true distance
    fell to 1.92-1.95 m. It keeps the 2 m rule with the airframe matched to the firmware's stop sweep and the
    envelope's 1.2 m/s^2, which bounds that sweep (neo_flight/config_timing.py)."""
    runner = SimRunner(RunOptions(scenario="adversarial", seed=2, duration=14.0, errors="realistic", plots=False))
    m = runner.run()
    rep = check_rule(runner.records, 2.0)
    assert rep.true_min_m >= 2.0 and m["follow"]["min_vip_distance_m"] >= 2.0, rep.true_min_m
    assert not rep.violations, rep.violations[:5]


def _bend_flight(seed: int, config=None):
    runner = SimRunner(RunOptions(scenario="adversarial", seed=seed, duration=14.0, errors="realistic",
                                  plots=False, config=config))
    m = runner.run()
    return m, check_rule(runner.records, 2.0)


@pytest.mark.parametrize("seed", [10, 26])
def test_bend_onsets_every_source_reads_far_keep_2m_with_the_stop_witness(seed):
    """`adversarial` seeds 10 and 26 (realistic; outside the acceptance seeds 0-9): the VIP stops to bend while
    the drone flies at 1.2 m/s, and all four sources, Neo too, read 0.3-0.6 m far. The true distance fell to
    1.96-1.99 m until `nearest` counted the stopped-VIP witness (controllers/kalman.py)."""
    m, rep = _bend_flight(seed)
    assert rep.true_min_m >= 2.0 and m["follow"]["min_vip_distance_m"] >= 2.0, rep.true_min_m
    assert not rep.violations, rep.violations[:5]


def test_without_the_stop_witness_a_bend_onset_breaks_the_rule():
    """The same onsets without the witness (Neo counting in doubt instead) and with the heights' far readings in
    doubt fused at the unreliable scale alone (`filter.doubt_variance_scale` 1): the test above can fail. Each
    protection alone kept these two onsets on 2026-12-24 (sixth session): the witness at 2.38 / 2.47 m, the
    doubt's fusion rule at 2.28 / 2.16 m; without both they came within 2.00 / 1.99 m."""
    cfg = FlightConfig()
    cfg = dataclasses.replace(cfg, filter=dataclasses.replace(cfg.filter, stop_witness=False,
                                                              doubt_variance_scale=1.0))
    assert min(_bend_flight(seed, cfg)[1].true_min_m for seed in (10, 26)) < 2.0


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


#: Issue 14 (open): the scenarios that still miss a target under the realistic profile (README table, 2026-12-24).
#: Strict xfails, so the day one meets them this test says so; `obstacles`, (fifth session) `second_vest` and
#: (eighth session, the zones' tracks moving with the VIP's walk: strict precision 0.87 -> 0.90) `adversarial`
#: meet every target and are asserted.
_MEETS = ("obstacles", "second_vest", "adversarial")
_MISSING = pytest.mark.xfail(strict=True, reason="issue 14 is open: under the realistic profile the stack misses the "
                                                 "band here (default, turns: issue 13's envelope) (README table)")


@pytest.mark.long
@pytest.mark.parametrize("scenario", [s if s in _MEETS else pytest.param(s, marks=_MISSING) for s in SCENARIOS])
def test_realistic_acceptance_grid(grid_rows, scenario):
    summary = summarize(_rows(grid_rows, scenario))[0]
    assert not misses(summary), misses(summary)


@pytest.mark.long
def test_cars_parked_beside_the_path_are_cued_in_time(grid_rows):
    """`parked_cars` (seeds 0-9, realistic): a car parallel to the path 1.3 m from it and an angled one whose rear
    corner is 0.9 m from it. Beyond the issue's five scenarios, against the same targets: before a whole car's box
    edge placed it (safety/zone_evidence.py), its imminent episodes were cued in time in 14 of 20."""
    summary = summarize(_rows(grid_rows, "parked_cars"))[0]
    assert not misses(summary), misses(summary)
