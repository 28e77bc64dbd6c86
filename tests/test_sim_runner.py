"""Closed-loop SITL: the real mission flies the simulated vehicle over loopback MAVLink in lockstep.

Short versions of the shipped scenarios run by default; the full-length ones are marked `long`
(`python -m pytest -m long`). Faults are the scenario files' own, moved earlier where a short
run needs them sooner.
"""
from __future__ import annotations

import dataclasses
import json

import pytest

from neo_flight.recorder import read_log
from sim_sitl.expect import check_expect
from sim_sitl.runner import RunOptions, SimRunner, run_scenario
from sim_sitl.scenario import Fault, list_scenarios, load_scenario

WALL_FIELDS = ("wall_seconds", "realtime_factor")


def _without_wall(m: dict) -> dict:
    return {k: v for k, v in m.items() if k not in WALL_FIELDS}


def _fly(scenario, tmp_path, **kw):
    runner = SimRunner(RunOptions(scenario=scenario, out_dir=tmp_path, plots=False, **kw))
    return runner.run(), runner


def _expect_met(scenario, m):
    """The scenario's own `expect` block (sim_sitl/expect.py) holds for this run."""
    sc = scenario if not isinstance(scenario, str) else load_scenario(scenario)
    res = check_expect(sc.expect, m)
    assert res.passed, res.failures


def _shifted(name: str, duration: float, faults: list[Fault]):
    return dataclasses.replace(load_scenario(name), duration_s=duration, faults=faults)


def test_default_short_flight_meets_the_follow_targets(tmp_path):
    # at the default perception delay (0.23 s; tests/test_dead_stop.py and the README's delay table have
    # the rest of the delay grid)
    # errors ideal: these are the ideal profile's figures (the realistic default's are in
    # tests/test_acceptance_realistic.py)
    m, runner = _fly("default", tmp_path, duration=20.0, errors="ideal")
    f = m["follow"]
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    _expect_met("default", m)
    assert f["time_in_band_frac"] >= 0.95
    assert f["min_vip_distance_m"] >= 2.0
    assert m["collisions"] == 0
    assert m["vip_distance_error_m"]["filtered"]["median_abs"] <= 0.15
    assert m["setpoint_rate_hz"] >= 10.0 and m["setpoint_rate_min_hz"] >= 10.0
    assert m["cues"]["false_alarms_per_min"] <= 1.0
    # every output named by the issue is there
    for name in ("metrics.json", "report.md", "flight.jsonl", "flight.tlog"):
        assert (tmp_path / name).stat().st_size > 0, name
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("scenario", "seed", "sim_seconds", "wall_seconds", "realtime_factor", "follow",
                "vip_distance_error_m", "obstacle_distance_error_m", "cues", "failsafe", "collisions",
                "setpoint_rate_hz"):
        assert key in on_disk
    for method in ("regression", "neo", "geometric", "filtered"):
        assert set(on_disk["vip_distance_error_m"][method]) >= {"median_abs", "p95_abs", "median_signed"}


def test_same_seed_gives_identical_metrics(tmp_path):
    a, _ = _fly("default", tmp_path / "a", duration=6.0, seed=3)
    b, _ = _fly("default", tmp_path / "b", duration=6.0, seed=3)
    assert _without_wall(a) == _without_wall(b)
    c, _ = _fly("default", tmp_path / "c", duration=6.0, seed=4)
    assert _without_wall(c) != _without_wall(a)


def test_short_link_blackout_survived_long_one_lands(tmp_path):
    sc = _shifted("link_loss", 30.0, [Fault(kind="link_blackout", start_s=3.0, duration_s=1.0),
                                      Fault(kind="link_blackout", start_s=8.0, duration_s=12.0)])
    m, runner = _fly(sc, tmp_path)
    states = [(e["state"], e["reason"]) for e in m["failsafe"]["events"]]
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    land = [r for s, r in states if s == "land"]
    assert land and land[0].startswith("link_lost"), states
    # the first, short blackout is survived: following resumes before the long one
    follows = [i for i, (s, _) in enumerate(states) if s == "follow"]
    assert len(follows) >= 1
    _expect_met(sc, m)
    _log_is_complete(tmp_path)


def test_vip_occlusion_holds_then_lands(tmp_path):
    sc = _shifted("vip_lost", 30.0, [Fault(kind="vip_occlusion", start_s=3.0, duration_s=20.0)])
    m, _ = _fly(sc, tmp_path)
    states = [(e["state"], e["reason"]) for e in m["failsafe"]["events"]]
    i_hold = next(i for i, (s, _) in enumerate(states) if s == "hold")
    i_land = next(i for i, (s, _) in enumerate(states) if s == "land")
    assert i_hold < i_land
    assert states[i_land][1].startswith("vip_lost"), states
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    _expect_met(sc, m)
    _log_is_complete(tmp_path)


def test_low_battery_lands(tmp_path):
    sc = _shifted("low_battery", 20.0, [Fault(kind="battery_sag", start_s=4.0, drop_pct=25.0, duration_s=1.0)])
    m, _ = _fly(sc, tmp_path, errors="ideal")  # the expect block's band is the ideal profile's (issue 14 notes)
    land = [e["reason"] for e in m["failsafe"]["events"] if e["state"] == "land"]
    assert land and land[0].startswith("battery_low"), m["failsafe"]["events"]
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    _expect_met(sc, m)
    _log_is_complete(tmp_path)


def test_second_vest_crossing_never_followed(tmp_path):
    m, runner = _fly("second_vest", tmp_path, duration=20.0, errors="ideal")  # default delay, as above
    assert m["collisions"] == 0
    _expect_met("second_vest", m)  # never_follow: neither vest person was followed
    assert m["identity"]["frames_checked"] > 300
    # the drone kept its own VIP: in the band around the true VIP and the track agrees with the truth
    assert m["follow"]["time_in_band_frac"] >= 0.95
    assert m["vip_distance_error_m"]["filtered"]["p95_abs"] <= 0.5
    frames = [r for r in read_log(tmp_path / "flight.jsonl") if r.get("type") == "frame"]
    for r in frames:
        if r.get("state") == "follow" and r.get("track") and r["track"]["status"] == "tracking":
            assert abs(r["track"]["distance"] - r["truth"]["vip_distance"]) < 1.0, r["t"]


def _log_is_complete(out):
    recs = list(read_log(out / "flight.jsonl"))
    assert recs[0]["type"] == "header"
    frames = [r for r in recs if r.get("type") == "frame"]
    assert frames[-1]["state"] == "landed"
    idx = [r["frame"] for r in frames]
    assert idx == list(range(idx[0], idx[0] + len(idx))), "a frame record is missing"


def test_tlog_of_the_flight_reads_back(tmp_path):
    from pymavlink import mavutil

    _fly("default", tmp_path, duration=3.0)
    mlog = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    types = set()
    while True:
        msg = mlog.recv_match()
        if msg is None:
            break
        types.add(msg.get_type())
    assert {"HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"} <= types


#: Full-length runs flown once for the tests below that share them: (scenario, seed or None, errors) -> metrics.
_RUNS: dict = {}

#: Issue 13 (blocked): at the scenarios' default perception delay (0.23 s mean) the stopping envelope, with the
#: firmware-matched airframe, needs about 3.8 m to follow a 1.3 m/s walk, and the drone lags past 4 m when the
#: VIP sets off from a stop. Ideal profile, 2026-12-24 (fourth session): `default` seeds 0-4 0.92, 0.88, 0.84,
#: 0.94, 0.91; `lighting` 0.93; `low_battery` 0.83 (README, "Delays and the 2 m rule"). `turns` (0.94 then)
#: read 0.9501 in the fifth session and was asserted; in the sixth it reads 0.941, out of the band for 2.1 s on
#: its 1.2 m/s leg (scenario 24-30 s), where 18 of the 20 seeds 0-9 of both profiles leave it: the same
#: envelope, so it is back on this list. The band checks of these runs are strict xfails, so they say so the
#: day the band is met; every other check of the same runs is asserted.
BAND_ISSUE_13 = pytest.mark.xfail(strict=True, reason="issue 13: band below 0.95 at the default perception "
                                                     "delay with the firmware-matched airframe (README)")
_BAND_SHORT_SCENARIOS = ("default", "lighting", "low_battery", "turns")


def _run(name: str, seed: int | None, errors: str, tmp_path) -> dict:
    key = (name, seed, errors)
    if key not in _RUNS:
        kw = {} if seed is None else {"seed": seed}
        _RUNS[key] = run_scenario(name, out_dir=tmp_path, plots=False, errors=errors, **kw)
    return _RUNS[key]


@pytest.mark.long
@pytest.mark.parametrize("seed", range(5))
def test_default_full_length_acceptance(tmp_path, seed):
    m = _run("default", seed, "ideal", tmp_path)  # ideal figures; the band: the test below
    assert m["follow"]["min_vip_distance_m"] >= 2.0
    assert m["collisions"] == 0
    assert m["vip_distance_error_m"]["filtered"]["median_abs"] <= 0.15
    assert m["cues"]["recall"] >= 0.95 and m["cues"]["false_alarms_per_min"] <= 1.0
    assert m["setpoint_rate_min_hz"] >= 10.0


@pytest.mark.long
@BAND_ISSUE_13
def test_default_full_length_band(tmp_path):
    bands = {seed: _run("default", seed, "ideal", tmp_path)["follow"]["time_in_band_frac"] for seed in range(5)}
    assert all(b >= 0.95 for b in bands.values()), bands


@pytest.mark.long
@pytest.mark.parametrize("name", ["link_loss", "vip_lost", "low_battery"])
def test_failsafe_scenarios_full_length(tmp_path, name):
    sc = load_scenario(name)
    m = run_scenario(name, out_dir=tmp_path, plots=False)
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    land = [e["reason"] for e in m["failsafe"]["events"] if e["state"] == "land"]
    assert land and sc.expect.failsafe in land[0]


@pytest.mark.long
def test_lighting_change_is_recalibrated_and_neo_improves(tmp_path):
    m = run_scenario("lighting", out_dir=tmp_path, plots=False)
    rc = m["recalibration"]
    assert rc["recalibrations_after_change"] >= 1
    for who in ("vip", "obstacles"):
        assert rc[who]["recalibrated"]["median_abs"] < rc[who]["uncorrected"]["median_abs"], who


@pytest.mark.long
@pytest.mark.parametrize("errors", ["ideal", "realistic"])
@pytest.mark.parametrize("name", [n for n in list_scenarios()])
def test_every_shipped_scenario_flies_and_lands(tmp_path, name, errors):
    m = _run(name, None, errors, tmp_path)
    # the safety rules hold under both error profiles
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    assert m["collisions"] == 0
    assert m["follow"]["min_vip_distance_m"] >= 2.0
    if errors == "ideal":
        # The file's own expect block, full length. Under the realistic profile the stack does not meet the
        # band targets yet (issue 14, open): tests/test_acceptance_realistic.py holds that gap as a strict xfail.
        # Where issue 13 keeps the band short, the band key is the strict xfail below and the rest is asserted.
        res = check_expect(load_scenario(name).expect, m)
        failures = [f for f in res.failures
                    if not (name in _BAND_SHORT_SCENARIOS and f.startswith("min_time_in_band_frac"))]
        assert not failures, failures


@pytest.mark.long
@BAND_ISSUE_13
@pytest.mark.parametrize("name", _BAND_SHORT_SCENARIOS)
def test_delay_bound_scenarios_meet_their_band(tmp_path, name):
    _expect_met(name, _run(name, None, "ideal", tmp_path))


def test_sim_command_line_writes_every_output(tmp_path):
    """`neo-flight sim` as a user runs it (short): metrics, report, log, tlog and the PNG plots."""
    import subprocess
    import sys

    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "neo_flight.cli", "sim", "--duration", "4", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "realtime factor" in proc.stdout and "outcome: landed_disarmed" in proc.stdout
    for name in ("metrics.json", "report.md", "flight.jsonl", "flight.tlog", "distance.png", "height.png",
                 "trajectory.png", "timeline.png"):
        assert (out / name).stat().st_size > 0, name
    listing = subprocess.run([sys.executable, "-m", "neo_flight.cli", "sim", "--list"],
                             capture_output=True, text=True, timeout=60)
    for name in ("default", "obstacles", "lighting", "adversarial", "turns", "vip_lost", "link_loss",
                 "low_battery", "second_vest"):
        assert name in listing.stdout


def test_sim_video_is_an_annotated_mp4(tmp_path):
    import cv2

    m, _ = _fly("default", tmp_path, duration=2.0, video=True)
    cap = cv2.VideoCapture(str(tmp_path / "camera.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, img = cap.read()
    cap.release()
    assert ok and img.shape[:2] == (720, 960)
    assert n == m["frames"]


def test_external_vehicle_mode_flies_a_standalone_autopilot_over_tcp(tmp_path):
    """`--vehicle external`: the pose comes from an autopilot's telemetry (here our own simulated
    vehicle run standalone on tcpin, as ArduPilot SITL's port 5760 would be), in real time."""
    from sim_sitl.mavlink_vehicle import MavlinkVehicle

    veh = MavlinkVehicle("tcpin:127.0.0.1:0", time_to_ready=0.5)
    veh.start()
    try:
        m, _ = _fly("default", tmp_path, vehicle="external", link_url=f"tcp:127.0.0.1:{veh.port}", duration=3.0)
    finally:
        veh.close()
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    assert any(e["state"] == "follow" for e in m["failsafe"]["events"])
    assert m["follow"]["min_vip_distance_m"] >= 2.0
    assert m["setpoint_rate_hz"] >= 10.0


def test_ctrl_c_lands_the_drone_before_the_run_ends(tmp_path):
    """A Ctrl-C (KeyboardInterrupt raised inside the loop, as SIGINT would) lands first, then ends."""
    fired = []

    def progress(p):
        if p.state == "follow" and p.scenario_t > 2.0 and not fired:
            fired.append(p.sim_t)
            raise KeyboardInterrupt

    m, _ = _fly("default", tmp_path, duration=30.0, progress=progress)
    assert fired
    assert m["failsafe"]["outcome"] == "landed_disarmed"
    land = [e for e in m["failsafe"]["events"] if e["state"] == "land"]
    assert land and land[0]["reason"].startswith("operator_stop")
    assert land[0]["t"] - fired[0] < 1.0  # landing began at the interrupt, not at the scenario's end
    assert m["sim_seconds"] < fired[0] + 20.0  # it did not fly on to the scenario's end
