"""Strict cue scoring (sim_sitl.strict_cues): hand-built logs whose result follows from the rules,
the footprint geometry, and one real simulated flight."""
import math

import pytest

from sim_sitl.strict_cues import footprint_distance, strict_cue_metrics
from sim_sitl.world import Body

DT = 1 / 30
BOX = (400.0, 300.0, 500.0, 500.0)  # the true object's box in every frame
OTHER = (50.0, 300.0, 120.0, 420.0)  # a box that overlaps no true object


def _log(distance_at, cues_at=(), n=300, state="follow", box=BOX, ahead=1.0):
    """Frames at 30 fps with one true car whose footprint distance is `distance_at(t)`; `cues_at`:
    (t, level, hazard box) cues, each hazard named in its own frame's `hazards[]`."""
    recs = [{"type": "header"}]
    pending = sorted(cues_at)
    for i in range(n):
        t = i * DT
        d = distance_at(t)
        obj = {"id": "car1", "class": "car", "box": box, "is_vip": False, "footprint_distance_to_vip": d,
               "distance_to_vip": d + 1.0, "ahead": ahead}
        r = {"type": "frame", "t": t, "state": state, "hazards": [], "cues": [], "truth": {"objects": [obj]}}
        while pending and pending[0][0] <= t + 1e-9:
            tc, level, hbox = pending.pop(0)
            hid = 10 + len(r["cues"])
            r["hazards"].append({"id": hid, "track_id": hid, "class_name": "bicycle", "level": level, "box": hbox})
            r["cues"].append({"t": t, "kind": "hazard", "level": level, "hazard_id": hid, "text": "x"})
        recs.append(r)
    return recs


def approach(t):  # 8 m away at t=0, 1 m/s closer: caution (5.5 m) from 2.5 s, imminent (1.5 m) from 6.5 s
    return max(0.2, 8.0 - t)


def test_timely_imminent_cue_counts_and_latency_is_measured():
    m = strict_cue_metrics(_log(approach, [(2.6, "caution", BOX), (6.8, "imminent", BOX)]))
    imm, cau = m["by_level"]["imminent"], m["by_level"]["caution"]
    assert imm["episodes"] == 1 and imm["timely_recall"] == 1.0
    assert imm["latency_s_p95"] == pytest.approx(0.3, abs=DT)
    assert cau["episodes"] == 1 and cau["timely_recall"] == 1.0
    assert m["precision"] == 1.0 and m["false_alarms_per_min"] == 0.0


def test_a_caution_cue_before_an_imminent_episode_is_not_a_timely_imminent_cue():
    m = strict_cue_metrics(_log(approach, [(2.6, "caution", BOX), (6.3, "caution", BOX)]))
    imm = m["by_level"]["imminent"]
    assert imm["episodes"] == 1 and imm["cued"] == 0 and imm["timely_recall"] == 0.0
    assert m["by_level"]["caution"]["timely_recall"] == 1.0
    assert any(e["level"] == "imminent" for e in m["missed"])


def test_an_imminent_cue_also_serves_the_caution_episode_but_late_cues_are_not_timely():
    m = strict_cue_metrics(_log(approach, [(5.0, "caution", BOX), (6.6, "imminent", BOX)]))
    cau = m["by_level"]["caution"]
    assert cau["cued"] == 1 and cau["timely_recall"] == 0.0  # 2.5 s late, though inside the episode
    assert cau["latency_s_p95"] == pytest.approx(2.5, abs=DT)
    assert m["by_level"]["imminent"]["timely_recall"] == 1.0


def test_a_cue_for_another_box_does_not_cue_the_episode_and_is_a_false_alarm():
    m = strict_cue_metrics(_log(approach, [(6.6, "imminent", OTHER)]))
    assert m["by_level"]["imminent"]["cued"] == 0
    assert m["wrong_cues"] == 1 and m["precision"] == 0.0
    assert m["false_alarms_per_min"] == pytest.approx(1 / m["follow_minutes"])


def test_cues_outside_their_band_plus_margin_are_wrong():
    # t=1.0: truly 7.0 m -> caution wrong (> 5.5 + 0.5); t=2.2: 5.8 m -> caution within the margin;
    # t=6.0: truly 2.0 m -> imminent wrong (> 1.5 + 0.3); t=6.3: 1.7 m -> imminent within the margin.
    cues = [(1.0, "caution", BOX), (2.2, "caution", BOX), (6.0, "imminent", BOX), (6.3, "imminent", BOX)]
    m = strict_cue_metrics(_log(approach, cues))
    assert m["by_level"]["caution"]["wrong_cues"] == 1 and m["by_level"]["imminent"]["wrong_cues"] == 1
    assert m["precision"] == 0.5
    # an under-call: "caution" for an object truly 0.8 m away (below 1.5 - 0.5)
    m = strict_cue_metrics(_log(approach, [(7.2, "caution", BOX)]))
    assert m["by_level"]["caution"]["wrong_cues"] == 1


def test_episodes_need_half_a_second_following_visible_and_ahead():
    brief = lambda t: 1.0 if 3.0 <= t < 3.4 else 9.0  # noqa: E731 - 0.4 s inside: no episode
    assert strict_cue_metrics(_log(brief))["episodes"] == 0
    assert strict_cue_metrics(_log(lambda t: 1.0, state="hold"))["episodes"] == 0
    assert strict_cue_metrics(_log(lambda t: 1.0, box=None))["episodes"] == 0
    assert strict_cue_metrics(_log(lambda t: 1.0, ahead=-0.5))["episodes"] == 0
    m = strict_cue_metrics(_log(lambda t: 1.0))
    assert m["by_level"]["imminent"]["episodes"] == 1 and m["by_level"]["caution"]["episodes"] == 1
    assert m["recall"] == 0.0 and m["precision"] is None


def test_footprint_distance_is_to_the_nearest_point_of_the_rotated_rectangle():
    car = Body("c", "car", "car", False, (10.0, 0.0), 0.0, 4.0, 2.0, 1.5, "car", (0, 0, 0))
    assert footprint_distance((0.0, 0.0), car) == pytest.approx(8.0)  # to the rear bumper
    assert footprint_distance((10.0, 3.0), car) == pytest.approx(2.0)  # to the side
    assert footprint_distance((13.0, 2.0), car) == pytest.approx(math.hypot(1.0, 1.0))  # a corner
    assert footprint_distance((10.5, 0.5), car) == 0.0
    turned = Body("c", "car", "car", False, (10.0, 0.0), math.pi / 2, 4.0, 2.0, 1.5, "car", (0, 0, 0))
    assert footprint_distance((0.0, 0.0), turned) == pytest.approx(9.0)


def test_a_real_flight_logs_what_the_strict_scorer_needs():
    from sim_sitl.runner import run_scenario

    runner_metrics = run_scenario("obstacles", duration=20.0, plots=False)
    strict = runner_metrics["cues"]["strict"]
    assert set(strict["by_level"]) == {"imminent", "caution"}
    for k in ("recall", "timely_recall", "precision", "false_alarms_per_min", "latency_s_p95"):
        assert k in strict and k in strict["by_level"]["imminent"]
    assert strict["episodes"] >= 2  # bystander1 passes at 1.2 m in the first 20 s
    assert strict["cues"] > 0 and strict["precision"] is not None
    assert "hazards_true" in runner_metrics["cues"]  # the lenient keys stay
