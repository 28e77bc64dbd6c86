"""The 2 m rule under delay, read from the flight log: the real mission flies the simulated vehicle on
`dead_stop` (a 1.4 m/s walk that stops dead) with late perception and a slow vehicle.

In every run no setpoint towards the VIP is sent while the TRUE distance is < 2.0 m, and the true
minimum is >= 2.0 m. The default run flies the grid's corners (latency 0 and 0.4 s x vehicle response
0.15 and 0.8 s, one seed, the first two stops); the whole grid (75 full runs) is `long`.
Also here: perception results reach the mission at capture + latency on the simulated clock, never earlier.
"""
from __future__ import annotations

import dataclasses

import pytest

from sim_sitl.expect import check_expect
from sim_sitl.latency import DelayedPerception, LatencyDraw
from sim_sitl.rule_check import check_rule
from sim_sitl.runner import RunOptions, SimRunner
from sim_sitl.scenario import load_scenario

D_MIN = 2.0  # the rule itself


def _fly(latency: float, tau: float, seed: int = 0, duration: float | None = None, name: str = "dead_stop",
         errors: str | None = None):
    sc = load_scenario(name)
    sc = dataclasses.replace(sc, drone=dataclasses.replace(sc.drone, velocity_tau_s=tau))
    runner = SimRunner(RunOptions(scenario=sc, seed=seed, latency=latency, duration=duration, plots=False,
                                  errors=errors))
    m = runner.run()
    return m, runner.records, sc


def _rule_holds(records, m, sc):
    rep = check_rule(records, D_MIN)
    assert rep.frames_checked > 300
    assert not rep.violations, f"setpoints towards the VIP below {D_MIN} m (t, true d, m/s): {rep.violations[:5]}"
    assert rep.true_min_m >= D_MIN, f"true minimum {rep.true_min_m:.3f} m"
    assert m["follow"]["min_vip_distance_m"] >= D_MIN
    res = check_expect(sc.expect, m)
    assert res.passed, res.failures
    return rep


@pytest.mark.parametrize("latency,tau", [(0.0, 0.15), (0.0, 0.8), (0.4, 0.15), (0.4, 0.8)])
def test_dead_stop_corners_keep_2m_on_the_true_distance(latency, tau):
    m, records, sc = _fly(latency, tau, duration=21.0)  # two dead stops (at 8 s and 18 s)
    _rule_holds(records, m, sc)
    lat = [r["latency"] for r in records if r.get("type") == "frame" and r.get("latency") is not None]
    assert min(lat) >= latency - 4 * sc.perception.latency_jitter_s - 1e-9  # the configured delay was applied


@pytest.mark.long
@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("tau", [0.15, 0.35, 0.8])
@pytest.mark.parametrize("latency", [0.0, 0.1, 0.2, 0.3, 0.4])
def test_dead_stop_grid(latency, tau, seed):
    m, records, sc = _fly(latency, tau, seed)
    _rule_holds(records, m, sc)


_DEFAULT_WALKS: dict = {}


def _default_walk(seed: int):
    """`default` (60 s) at latency 0.2 s, vehicle response 0.8 s, ideal profile; flown once per seed for both
    tests below. The ideal error profile, as the runner's own band tests (tests/test_sim_runner.py): under the
    realistic profile the band is issue 14's acceptance (tests/test_acceptance_realistic.py); see the README."""
    if seed not in _DEFAULT_WALKS:
        _DEFAULT_WALKS[seed] = _fly(0.2, 0.8, seed, name="default", errors="ideal")
    return _DEFAULT_WALKS[seed]


@pytest.mark.long
@pytest.mark.parametrize("seed", range(5))
def test_default_walk_with_real_delays_keeps_the_rule(seed):
    m, records, _ = _default_walk(seed)
    rep = check_rule(records, D_MIN)  # the rule alone: the scenario's expect block also asks for the band
    assert not rep.violations and rep.true_min_m >= D_MIN, (rep.true_min_m, rep.violations[:5])
    assert m["follow"]["min_vip_distance_m"] >= D_MIN


@pytest.mark.long
@pytest.mark.xfail(strict=True, reason="issue 13: at 0.2 s latency the stopping envelope needs about 3.8 m to follow "
                                       "the 1.3 m/s segment, and the drone lags past 4 m each time the VIP sets off "
                                       "from a stop: band 0.88-0.95 over seeds 0-4, one seed of five reaches 0.95 (README)")
def test_default_walk_with_real_delays_stays_in_band():
    bands = {seed: _default_walk(seed)[0]["follow"]["time_in_band_frac"] for seed in range(5)}
    assert min(bands.values()) >= 0.95, bands


def test_results_arrive_at_capture_plus_latency_never_earlier():
    """The flight log alone: result_t = capture_t + latency, the mission acts at command_t >= result_t."""
    m, records, sc = _fly(0.3, 0.35, duration=3.0, name="default")
    frames = [r for r in records if r.get("type") == "frame" and r.get("result_t") is not None]
    assert len(frames) > 100
    for r in frames:
        assert r["result_t"] == pytest.approx(r["capture_t"] + r["latency"])
        assert r["command_t"] >= r["result_t"] - 1e-9
        assert r["command_t"] - r["capture_t"] >= 0.3 - 4 * sc.perception.latency_jitter_s
        assert "vip_distance" in r["truth"] and "guarded" in r
    # the latency the envelope counts covers what was measured
    assert max(r["reaction_s"] for r in frames[-30:]) >= max(r["command_t"] - r["capture_t"] for r in frames[-30:])


def test_a_stale_track_lengthens_the_reaction_the_envelope_counts():
    """Through missed detections the drone flies blind since the newest accepted capture: the reaction time
    the envelope counts is the latency p95 + a frame + the autopilot's setpoint hold, and never below the
    track's age + a frame + that hold (controllers/envelope.py, "stale track")."""
    from neo_flight.app.mission import FollowMission
    from neo_flight.config import FlightConfig
    from neo_flight.types import MonotonicClock, VipTrack

    class _Link:  # no autopilot here: the hold is the configured link.guided_timeout_s
        setpoint_hold_s = None

    cfg = FlightConfig()
    m = FollowMission(cfg, perception=None, link=_Link(), clock=MonotonicClock())
    for _ in range(50):
        m.latency.add(0.2)
    frame, hold = 1.0 / cfg.camera.fps, cfg.link.guided_timeout_s
    base = 0.2 + frame + hold
    assert m.reaction_s() == pytest.approx(base)

    def track(age: float) -> VipTrack:
        return VipTrack(10.0, 3.0, 0.0, 0.01, "tracking" if age < 0.5 else "coasting", age, nearest=2.9, bearing=0.0)

    assert m.reaction_s(track(0.2)) == pytest.approx(base)  # every frame accepted: the latency covers it
    assert m.reaction_s(track(0.6)) == pytest.approx(0.6 + frame + hold)  # 0.4 s of misses on top
    assert m.reaction_s(track(float("inf"))) == pytest.approx(base)  # a lost track holds; no envelope to size
    # and the controller's envelope then allows less forward speed at the same distance
    assert m.controller.stop_envelope(3.5, m.reaction_s(track(0.6))) < m.controller.stop_envelope(3.5, base) - 0.1


class _Inner:
    def process(self, frame):
        from neo_flight.types import SceneEstimate

        return SceneEstimate(t=frame.t, frame_index=frame.index)


def test_delay_queue_is_in_order_and_never_early():
    from neo_flight.types import Frame, SimClock

    clock = SimClock()
    p = DelayedPerception(_Inner(), clock, LatencyDraw(0.1, 0.01, seed=3))
    got = []
    for i in range(300):
        out = p.process(Frame(image=None, t=clock.now(), index=i))
        if out is not None:
            assert clock.now() >= out.t + out.latency - 1e-9  # never earlier than capture + latency
            got.append(out.frame_index)
        clock.advance(1.0 / 30.0)
    assert got == sorted(got) and len(got) > 200
    assert p.delivered + p.dropped <= 300
