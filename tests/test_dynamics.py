"""MulticopterModel: first-order response, limits, ground contact, battery, determinism."""
from __future__ import annotations

import math

import pytest

from neo_flight.errors import InvalidInputError
from sim_sitl.dynamics import GRAVITY, MulticopterModel, VehicleParams


def airborne(alt: float = 5.0, params: VehicleParams | None = None) -> MulticopterModel:
    m = MulticopterModel(params)
    m.arm()
    m.takeoff(alt)
    for _ in range(200):
        m.step(0.05)
    return m


def test_takeoff_hold_land_and_ground_contact():
    m = airborne(3.0)
    assert abs(m.state.altitude - 3.0) < 0.05 and not m.state.on_ground
    m.land()
    for _ in range(200):
        m.step(0.05)
    st = m.state
    assert st.landed and st.altitude == 0.0
    assert st.touchdown_speed == pytest.approx(m.params.land_speed, abs=0.05)
    m.set_velocity_ned(0, 0, 1.0)  # pushing down into the ground does nothing
    m.step(1.0)
    assert m.state.altitude == 0.0 and m.state.velocity == (0.0, 0.0, 0.0)


def test_velocity_response_is_first_order_below_the_limits():
    p = VehicleParams()
    m = airborne(params=p)
    m.set_velocity_ned(0.5, 0.0, 0.0)  # 0.5 / tau is under the acceleration limit
    m.step(p.velocity_tau_s)
    # First-order step response after one time constant: 1 - e^-1 of the target.
    assert m.state.velocity[0] == pytest.approx(0.5 * (1 - math.exp(-1)), rel=0.02)


def test_tilt_speed_and_yaw_rate_limits():
    p = VehicleParams(max_tilt_rad=math.radians(20), max_accel_h=50.0)
    m = airborne(params=p)
    m.set_velocity_body(30.0, 0.0, -10.0, 10.0)
    max_pitch = 0.0
    for _ in range(400):
        st = m.step(0.02)
        max_pitch = max(max_pitch, abs(st.pitch))
    assert max_pitch <= p.max_tilt_rad + 1e-9
    assert math.hypot(*st.velocity[:2]) <= p.max_speed_h + 1e-6
    assert -st.velocity[2] <= p.max_climb + 1e-6
    assert abs(st.yaw_rate) <= p.max_yaw_rate + 1e-9
    # Acceleration bounded by g*tan(tilt): speed after 0.5 s from rest.
    m2 = airborne(params=p)
    m2.set_velocity_ned(30.0, 0, 0)
    m2.step(0.5)
    assert m2.state.velocity[0] <= GRAVITY * math.tan(p.max_tilt_rad) * 0.5 + 1e-6


def test_body_velocity_follows_heading():
    m = airborne()
    m.set_velocity_body(0.0, 0.0, 0.0, math.pi / 4)
    while abs(m.state.yaw - math.pi / 2) > 0.02:
        m.step(0.01)
    m.set_velocity_body(1.0, 0.0, 0.0, 0.0)
    for _ in range(300):
        m.step(0.01)
    vn, ve, _ = m.state.velocity
    assert ve == pytest.approx(1.0, abs=0.05) and abs(vn) < 0.1  # nose east: forward is east


def test_battery_drains_faster_when_moving():
    a, b = airborne(), airborne()
    b.set_velocity_ned(5.0, 0, 0)
    a0, b0 = a.state.battery_pct, b.state.battery_pct
    for _ in range(100):
        a.step(0.1)
        b.step(0.1)
    da, db = a0 - a.state.battery_pct, b0 - b.state.battery_pct
    assert da == pytest.approx(a.params.hover_drain_pct_s * 10.0, rel=0.02)
    assert db > da


def test_wind_drift_matches_the_model():
    p = VehicleParams()
    m = airborne(params=p)
    m.set_velocity_ned(0, 0, 0)
    m.wind = (2.0, 0.0, 0.0)
    for _ in range(200):
        m.step(0.05)
    assert m.state.velocity[0] == pytest.approx(2.0 * p.wind_coupling * p.velocity_tau_s, rel=0.02)


def test_disarmed_in_air_falls_and_deterministic():
    m = airborne(2.0)
    m.disarm()
    for _ in range(100):
        m.step(0.02)
    assert m.state.on_ground and m.state.touchdown_speed == pytest.approx(math.sqrt(2 * GRAVITY * 2.0), rel=0.05)
    s1, s2 = airborne().state, airborne().state
    assert s1 == s2


def test_bad_inputs_rejected():
    m = MulticopterModel()
    with pytest.raises(InvalidInputError):
        m.takeoff(2.0)  # disarmed
    with pytest.raises(InvalidInputError):
        m.set_velocity_ned(math.nan, 0, 0)
    with pytest.raises(InvalidInputError):
        VehicleParams(velocity_tau_s=0.0)
