"""sim_sitl.expect: the expected outcomes (completed, landed) against the run outcomes and the landing cause.

The metrics here are built the way sim_sitl.metrics builds them (events = state changes with their
reasons); the flown versions are in test_sim_runner.py and test_dead_stop.py.
"""
from __future__ import annotations

from sim_sitl.expect import check_expect, landing_event
from sim_sitl.scenario import Expectation, list_scenarios, load_scenario

ACQUIRE = [{"t": 0.1, "state": "takeoff", "reason": "ready: VIP 2.9 m ahead"},
           {"t": 6.4, "state": "acquire", "reason": "airborne: altitude 1.35 m reached"},
           {"t": 6.5, "state": "follow", "reason": "vip_acquired: VIP at 2.8 m"}]


def _metrics(events, outcome="landed_disarmed", band=1.0, recal=0, followed=None):
    return {"failsafe": {"events": events, "outcome": outcome}, "follow": {"time_in_band_frac": band},
            "recalibrations": recal, "identity": {"frames_checked": 100, "followed": followed or {}}}


def _end(cause_reason, t=40.0):
    return [{"t": t, "state": "land", "reason": cause_reason}, {"t": t + 5, "state": "landed", "reason": "touchdown"}]


def test_completed_means_followed_to_the_end_then_the_runners_landing():
    m = _metrics(ACQUIRE + _end("operator_stop: stop requested; landing"))
    assert check_expect(Expectation(outcome="completed"), m).passed
    # cut while still following (no landing at all) also completes
    assert check_expect(Expectation(outcome="completed"), _metrics(ACQUIRE, outcome="ended_in_follow")).passed
    # ... but not a landing that did not finish
    r = check_expect(Expectation(outcome="completed"), _metrics(ACQUIRE + _end("operator_stop: x")[:1],
                                                                outcome="ended_in_land"))
    assert not r.passed and "ended_in_land" in r.failures[0]


def test_a_failsafe_landing_is_not_completed_and_is_landed():
    m = _metrics(ACQUIRE + _end("link_lost: silent 8.0 s > 8 s; landing"))
    r = check_expect(Expectation(outcome="completed"), m)
    assert not r.passed and "link_lost" in r.failures[0]
    assert check_expect(Expectation(outcome="landed", failsafe="link"), m).passed
    r = check_expect(Expectation(outcome="landed", failsafe="battery"), m)
    assert not r.passed and "battery" in r.failures[0]


def test_landed_needs_a_failsafe_not_the_end_of_run_stop():
    m = _metrics(ACQUIRE + _end("operator_stop: stop requested; landing"))
    r = check_expect(Expectation(outcome="landed", failsafe="vip_lost"), m)
    assert not r.passed and "end-of-run stop" in r.failures[0]


def test_never_acquired_fails_either_outcome():
    events = [{"t": 0.1, "state": "preflight", "reason": "not_ready: VIP not seen"},
              {"t": 60.0, "state": "landed", "reason": "operator_stop: stop requested before takeoff"}]
    for outcome in ("completed", "landed"):
        r = check_expect(Expectation(outcome=outcome), _metrics(events))
        assert not r.passed and "never acquired" in r.failures[0]


def test_the_other_keys():
    exp = Expectation(outcome="completed", min_time_in_band_frac=0.95, min_recalibrations=1,
                      never_follow=["vest_person"])
    ok = _metrics(ACQUIRE + _end("operator_stop: x"), band=0.97, recal=2)
    assert check_expect(exp, ok).passed
    bad = _metrics(ACQUIRE + _end("operator_stop: x"), band=0.9, recal=0, followed={"vest_person": 3})
    r = check_expect(exp, bad)
    assert len(r.failures) == 3
    assert any("0.9" in f for f in r.failures) and any("vest_person in 3" in f for f in r.failures)
    # a completed run may name a failsafe it survived (a hold)
    held = ACQUIRE + [{"t": 19.6, "state": "hold", "reason": "link_lost: silent 1.5 s"},
                      {"t": 20.1, "state": "follow", "reason": "resumed"}] + _end("operator_stop: x")
    assert check_expect(Expectation(outcome="completed", failsafe="link"), _metrics(held)).passed


def test_landing_event_is_the_first_after_acquisition():
    events = [{"t": 1.0, "state": "preflight", "reason": "not_ready"}] + ACQUIRE + _end("battery_low: 19%")
    assert landing_event(events)["reason"].startswith("battery_low")
    assert landing_event(ACQUIRE) is None


def test_every_shipped_scenario_has_a_checkable_expect_block():
    for name in list_scenarios():
        exp = load_scenario(name).expect
        assert exp.outcome in ("completed", "landed")
        if exp.outcome == "landed":
            assert exp.failsafe, f"{name}: a landed expectation names the failsafe"
