"""The whole mission on the real ArduCopter firmware (`sim --vehicle external`; SITL from ../shared/sitl,
skipped where absent), scored from the simulator's truth.

Each run boots its own SITL instance (about 42 s to an EKF origin at speedup 1), flies one scenario with
simulated perception on the autopilot's clock and kills the process group at the end. The runner fails a
run whose frames fell behind the autopilot's clock (sim_sitl/external_vehicle.py), so figures from an
overloaded machine are never reported as this experiment's. The speedup is 1: on this shared 2-core
machine the stack keeps up with one autopilot second per wall second, not with five
(NEOFLIGHT_SITL_SPEEDUP overrides it, e.g. 0.5 on a busier machine).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from sim_sitl.expect import check_expect
from sim_sitl.runner import RunOptions, SimRunner
from sim_sitl.scenario import load_scenario
from sitl_rig import ArduCopterSitl, need_arducopter

SPEEDUP = float(os.environ.get("NEOFLIGHT_SITL_SPEEDUP", "1.0"))
D_MIN_M = 2.0


def fly_on_firmware(tmp_path: Path, scenario: str, seed: int, duration: float | None = None) -> dict:
    """One scenario flown on a fresh ArduCopter SITL; the run's metrics."""
    need_arducopter()
    sitl = ArduCopterSitl(tmp_path / "sitl", speedup=SPEEDUP)
    try:
        sitl.start()
        runner = SimRunner(RunOptions(scenario=scenario, seed=seed, out_dir=tmp_path / "run", plots=False,
                                      vehicle="external", link_url=sitl.url(0), perception="sim", errors="ideal",
                                      duration=duration))
        return runner.run()
    finally:
        sitl.stop()


def _safe(m: dict) -> None:
    """The rules every run keeps, from truth: 2 m, no collision, on the ground and disarmed at the end."""
    assert m["failsafe"]["outcome"] == "landed_disarmed", m["failsafe"]["events"][-4:]
    assert m["collisions"] == 0
    assert m["follow"]["min_vip_distance_m"] >= D_MIN_M, m["follow"]
    assert m["vehicle"] == "external" and m["autopilot_clock"]["late_frames"] <= 0.05 * m["frames"]


def test_default_short_mission_on_the_firmware(tmp_path):
    m = fly_on_firmware(tmp_path, "default", 0, duration=20.0)
    _safe(m)
    assert m["follow"]["acquired_at_s"] is not None
    assert m["follow"]["time_in_band_frac"] >= 0.9  # the check on the firmware
    assert 0.5 < m["autopilot_clock"]["rate"] < 2.0 * SPEEDUP


@pytest.mark.long
def test_link_loss_on_the_firmware_keeps_2_m_and_lands(tmp_path):
    """Safety finding of round 2: the firmware flew our last setpoint through the blackout for its 3 s
    GUID_TIMEOUT and came within 1.37 m. Now the link sets GUID_TIMEOUT and the envelope counts it."""
    m = fly_on_firmware(tmp_path, "link_loss", 0)
    _safe(m)
    res = check_expect(load_scenario("link_loss").expect, m)
    assert res.passed, res.failures


@pytest.mark.long
def test_low_battery_on_the_firmware_its_failsafe_lands_and_we_do_not_fight(tmp_path):
    """The sag goes through SIM_BATT_VOLTAGE (sim_sitl/firmware_battery.py): the firmware's low-voltage
    failsafe lands; the link reports the mode change and the mission stops commanding."""
    m = fly_on_firmware(tmp_path, "low_battery", 0)
    _safe(m)
    fb = m["autopilot_clock"]["firmware_battery"]
    assert fb["sim_batt_voltage_echoed"] == pytest.approx(fb["sim_batt_voltage_sent"], abs=1e-3)
    assert fb["sim_batt_voltage_sent"] < fb["low_volt_failsafe_v"]
    res = check_expect(load_scenario("low_battery").expect, m)
    assert res.passed, res.failures


@pytest.mark.long
@pytest.mark.parametrize("scenario,seed", [("default", 0), ("default", 1), ("obstacles", 0), ("obstacles", 1),
                                           ("vip_lost", 0)])
def test_acceptance_on_the_firmware(tmp_path, scenario, seed):
    m = fly_on_firmware(tmp_path, scenario, seed)
    _safe(m)
    res = check_expect(load_scenario(scenario).expect, m)
    assert res.passed, res.failures
    if scenario != "vip_lost":
        assert m["follow"]["time_in_band_frac"] >= 0.95
