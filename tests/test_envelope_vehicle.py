"""The stopping envelope's S_stop model (controllers/envelope.py, the flight config's `vehicle` defaults) against
the simulated vehicles the closed-loop tests fly, and the simulated airframe's dead time.

The airframe (sim_sitl/vehicle_tuning.py) was fitted to the real ArduCopter firmware's stop sweep; the firmware
itself is checked against the model in tests/test_sitl_compare.py, measured live. Here: the model's S_stop(v)
is at least the distance the simulated vehicle travels after a zero setpoint, at every speed the follow
controller may fly (up to follow.max_speed), for the tuned airframe and for each response the dead-stop grid
names (drone.velocity_tau_s 0.15, 0.35, 0.8 s). If it were not, the 2 m rule tests would prove nothing.
"""
from __future__ import annotations

import math

import pytest

from controllers.envelope import stop_distance
from neo_flight.config import FollowConfig
from neo_flight.config_timing import PX4_SIH_VEHICLE, VehicleConfig
from sim_sitl.dynamics import MulticopterModel, VehicleParams
from sim_sitl.vehicle_tuning import ARDUCOPTER_SITL_PARAMS, PX4_SIH_PARAMS, with_response

DT = 0.01


def _hovering(params: VehicleParams) -> MulticopterModel:
    m = MulticopterModel(params)
    m.arm()
    m.takeoff(1.8)
    for _ in range(int(20.0 / DT)):  # the PX4 SIH airframe climbs at 0.16 m/s (sim_sitl/vehicle_tuning.py)
        m.step(DT)
        if m.state.altitude > 1.75:
            break
    for _ in range(int(1.0 / DT)):
        m.step(DT)
    assert m.state.altitude > 1.7
    return m


def _stop_distance(params: VehicleParams, v: float) -> float:
    """Distance flown after zero body-velocity setpoints from a steady v m/s (setpoints every 10 ms)."""
    m = _hovering(params)
    for _ in range(int(5.0 / DT)):
        m.set_velocity_body(v, 0.0, 0.0, 0.0)
        m.step(DT)
    assert m.state.velocity[0] == pytest.approx(v, rel=0.01)
    n0 = m.state.position[0]
    for _ in range(int(6.0 / DT)):
        m.set_velocity_body(0.0, 0.0, 0.0, 0.0)
        m.step(DT)
    assert abs(m.state.velocity[0]) < 0.01
    return m.state.position[0] - n0


SPEEDS = [round(0.2 * i, 1) for i in range(1, int(FollowConfig().max_speed / 0.2) + 1)]


@pytest.mark.parametrize("tau", [None, 0.15, 0.35, 0.8], ids=["airframe", "lag0.15", "lag0.35", "lag0.8"])
def test_the_envelope_model_bounds_every_simulated_stop(tau):
    cfg = VehicleConfig()
    params = with_response(ARDUCOPTER_SITL_PARAMS, tau)
    short = []
    for v in SPEEDS:
        measured = _stop_distance(params, v)
        model = stop_distance(v, cfg.velocity_tau_s, cfg.max_decel_mps2)
        if model < measured:
            short.append((v, round(model, 3), round(measured, 3)))
    assert not short, f"S_stop model shorter than the vehicle's stop (v, model, vehicle): {short}"


def test_a_velocity_setpoint_acts_after_the_dead_time():
    params = ARDUCOPTER_SITL_PARAMS
    delay = params.response_delay_s
    assert delay > 0.0
    m = _hovering(params)
    t0 = m.t
    moved_at = None
    while m.t - t0 < 2.0:
        m.set_velocity_body(1.0, 0.0, 0.0, 0.0)
        m.step(DT)
        if moved_at is None and m.state.velocity[0] > 1e-6:
            moved_at = m.t - t0
    assert moved_at is not None and delay - DT <= moved_at <= delay + 2 * DT
    # a stop acts after the same dead time: the vehicle still speeds up towards 1 m/s meanwhile
    v0 = m.state.velocity[0]
    t1 = m.t
    while m.t - t1 < delay - 2 * DT:
        m.set_velocity_body(0.0, 0.0, 0.0, 0.0)
        m.step(DT)
        assert m.state.velocity[0] >= v0 - 1e-9
    # the vertical target and the yaw rate are not delayed
    m.set_velocity_body(0.0, 0.0, -0.5, 0.5)
    for _ in range(10):
        m.step(DT)
    assert m.state.velocity[2] < -0.05 and m.state.yaw_rate > 0.05


def test_a_body_setpoint_is_rotated_by_the_heading_when_it_acts():
    m = _hovering(ARDUCOPTER_SITL_PARAMS)
    m.set_velocity_body(0.0, 0.0, 0.0, math.radians(90.0))  # turn first (yaw rate is not delayed)
    while m.state.yaw < math.radians(89.0):
        m.step(DT)
    for _ in range(int(4.0 / DT)):
        m.set_velocity_body(1.0, 0.0, 0.0, 0.0)
        m.step(DT)
    vn, ve, _ = m.state.velocity
    yaw = m.state.yaw
    assert yaw > math.radians(80.0)
    assert vn == pytest.approx(math.cos(yaw), abs=0.02) and ve == pytest.approx(math.sin(yaw), abs=0.02)


def test_hold_brakes_at_once_and_no_delay_keeps_the_old_response():
    m = _hovering(ARDUCOPTER_SITL_PARAMS)
    for _ in range(int(4.0 / DT)):
        m.set_velocity_body(1.0, 0.0, 0.0, 0.0)
        m.step(DT)
    v0 = m.state.velocity[0]
    m.hold()
    m.step(0.05)
    assert m.state.velocity[0] < v0  # position hold is not a velocity setpoint: no dead time
    quick = _hovering(with_response(ARDUCOPTER_SITL_PARAMS, 0.3))
    quick.set_velocity_body(1.0, 0.0, 0.0, 0.0)
    quick.step(DT)
    assert quick.state.velocity[0] > 0.0


def test_flying_another_autopilot_on_the_arducopter_airframe_is_warned_about(caplog):
    import dataclasses
    import logging

    from neo_flight.app.wiring import make_mission
    from neo_flight.config import FlightConfig
    from neo_flight.config_timing import airframe_warning

    assert airframe_warning(VehicleConfig(), "ardupilot") is None
    assert airframe_warning(VehicleConfig(), None) is None  # a link without an autopilot kind (the Tello)
    assert airframe_warning(VehicleConfig(velocity_tau_s=1.0, max_decel_mps2=0.6), "px4") is None
    text = airframe_warning(VehicleConfig(), "px4")
    assert "sitl compare" in text and "vehicle.max_decel_mps2" in text

    class Px4Link:  # what make_mission reads of a link here: which autopilot it talks to
        autopilot = "px4"

    cfg = FlightConfig()
    with caplog.at_level(logging.WARNING, logger="neo_flight.app.wiring"):
        make_mission(cfg, perception=None, link=Px4Link(), cue_sinks=[])
    assert any("this autopilot is px4" in r.getMessage() for r in caplog.records)
    caplog.clear()
    px4_cfg = dataclasses.replace(cfg, vehicle=VehicleConfig(velocity_tau_s=1.0, max_decel_mps2=0.6))
    with caplog.at_level(logging.WARNING, logger="neo_flight.app.wiring"):
        make_mission(px4_cfg, perception=None, link=Px4Link(), cue_sinks=[])
    assert not caplog.records


def _stop_from_cruise(params: VehicleParams, v: float, cruise_s: float) -> tuple[float, float]:
    """(speed when the stop began, distance flown until < 0.01 m/s) after `cruise_s` of setpoints at v m/s."""
    m = _hovering(params)
    for _ in range(int(cruise_s / DT)):
        m.set_velocity_body(v, 0.0, 0.0, 0.0)
        m.step(DT)
    v0, n0 = m.state.velocity[0], m.state.position[0]
    for _ in range(int(60.0 / DT)):
        m.set_velocity_body(0.0, 0.0, 0.0, 0.0)
        m.step(DT)
        if abs(m.state.velocity[0]) < 0.01:
            break
    assert abs(m.state.velocity[0]) < 0.01
    return v0, m.state.position[0] - n0


def test_px4_sih_airframe_plateaus_then_creeps_on_its_integrator():
    """PX4's velocity PID against SIH's drag: the P term alone settles at P / (P + drag) of a step (1.8 / 2.8),
    the integrator then carries the drag; after a zero setpoint it keeps pushing while it unwinds."""
    p = PX4_SIH_PARAMS
    plateau = (1.0 / p.velocity_tau_s) / (1.0 / p.velocity_tau_s + p.drag_per_s)
    m = _hovering(p)
    speeds = []
    for k in range(int(30.0 / DT)):
        m.set_velocity_body(1.0, 0.0, 0.0, 0.0)
        m.step(DT)
        if k in (int(1.5 / DT), int(30.0 / DT) - 1):
            speeds.append(m.state.velocity[0])
    assert plateau - 0.05 < speeds[0] < plateau + 0.2  # the plateau, the integrator only beginning
    assert speeds[1] > 0.97  # the integrator has carried the drag
    v0, s = _stop_from_cruise(p, 1.0, 30.0)
    assert s > 1.5 * v0 * p.velocity_tau_s * (1.0 + p.velocity_d_gain)  # far beyond the P loop's own lag


@pytest.mark.parametrize("v", [0.4, 0.8, 1.2, 1.6, 2.0])
def test_the_px4_sih_vehicle_section_bounds_its_stops_from_steady_flight(v):
    """README's `vehicle` section for PX4 SIH (config_timing.PX4_SIH_VEHICLE) against the simulated PX4 airframe
    after 30 s at speed (the integrator wound up in full: its longest creep), with 10 % to spare."""
    cfg = PX4_SIH_VEHICLE
    v0, measured = _stop_from_cruise(PX4_SIH_PARAMS, v, 30.0)
    model = stop_distance(v0, cfg.velocity_tau_s, cfg.max_decel_mps2)
    assert model >= 1.1 * measured, f"from {v0:.2f} m/s: model {model:.2f} m, airframe {measured:.2f} m"
    # and the ArduCopter defaults do not: flying PX4 SIH with them would trust a stop it cannot make
    default = VehicleConfig()
    assert stop_distance(v0, default.velocity_tau_s, default.max_decel_mps2) < measured


def test_airframes_by_name():
    """`neo-flight sitl mavlink --airframe NAME`: the tuned airframes, the generic default, a clear error otherwise."""
    from sim_sitl.vehicle_tuning import airframe

    assert airframe("px4-sih")["params"] is PX4_SIH_PARAMS
    assert airframe("arducopter")["params"] is ARDUCOPTER_SITL_PARAMS
    assert airframe("generic") == {}
    assert airframe("px4") == airframe("px4-sih") and airframe("ardupilot") == airframe("arducopter")
    with pytest.raises(ValueError, match="px4-sih"):
        airframe("iris")
