"""The stopping envelope (controllers/envelope.py) against the real simulated vehicle, the guard's last-filter
rules, the filter's pure prediction, the supervisor's stale-estimate hold and takeoff hysteresis."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import VipFilter
from controllers.envelope import LatencyStats, envelope_speed, required_room, stop_distance
from neo_flight.config import FollowConfig, PerceptionConfig, VehicleConfig
from neo_flight.types import Telemetry, VelocityCommand, VipMeasurement, VipTrack
from safety.supervisor import TAKEOFF_HYSTERESIS_M, Supervisor
from sim_sitl.dynamics import MulticopterModel, VehicleParams


def _fly_then_stop(v: float, tau: float, accel: float) -> float:
    """Distance the simulated multicopter travels after a zero setpoint from a steady v (m)."""
    m = MulticopterModel(VehicleParams(velocity_tau_s=tau, max_accel_h=accel, max_tilt_rad=math.radians(45)))
    m.arm()
    m.takeoff(2.0)
    m.step(5.0)
    m.set_velocity_body(v, 0.0, 0.0)
    m.step(12.0 * tau + 3.0)
    assert m.state.velocity[0] == pytest.approx(v, abs=1e-3)
    x0 = m.state.position[0]
    m.set_velocity_body(0.0, 0.0, 0.0)
    m.step(12.0 * tau + 3.0 * v / accel)
    return m.state.position[0] - x0


@pytest.mark.parametrize("tau,accel", [(0.15, 5.0), (0.35, 5.0), (0.8, 1.5), (0.83, 1.5)])
@pytest.mark.parametrize("v", [0.5, 1.0, 1.4, 2.0])
def test_stop_distance_is_what_the_simulated_vehicle_flies(v, tau, accel):
    assert stop_distance(v, tau, accel) == pytest.approx(_fly_then_stop(v, tau, accel), rel=0.02, abs=0.01)


def test_envelope_speed_solves_the_inequality_exactly():
    for room in np.linspace(0.0, 3.0, 31):
        for lat in (0.0, 0.1, 0.4):
            for tau, a in ((0.15, 5.0), (0.83, 1.5), (0.8, 0.5)):
                v = envelope_speed(room, lat, tau, a)
                assert v >= 0.0
                if v > 0.0:
                    assert required_room(v, lat, tau, a) == pytest.approx(room, abs=1e-9)
                    assert required_room(v * 1.01, lat, tau, a) > room
                else:
                    assert room <= required_room(0.0, lat, tau, a) + 1e-12
    assert envelope_speed(math.nan, 0.1, 0.8, 1.5) == 0.0


def test_latency_stats_is_a_running_p95_never_below_the_latest():
    s = LatencyStats(window=100, prior_s=0.05)
    assert s.value == 0.05
    for x in np.linspace(0.2, 0.1, 100):  # the latest is the smallest
        s.add(float(x))
    assert s.value == pytest.approx(np.percentile(np.linspace(0.1, 0.2, 100), 95))
    s.add(0.5)  # one late frame counts at once
    assert s.value == 0.5
    for _ in range(100):
        s.add(0.1)
    assert s.value == pytest.approx(0.1)
    s.add(math.nan)
    assert s.count == 100


def test_filter_predicts_to_the_command_time_without_changing_its_state():
    f = VipFilter()
    for k in range(30):
        t = k / 30.0
        f.update_measurements(t, [VipMeasurement(t, 4.0 - 1.2 * t, "regression", 0.0)])
    t_meas = f.time
    x_before = f._kf.x.copy()
    now = f.track(t_meas)
    later = f.track(t_meas + 0.3)
    assert f.time == t_meas and np.array_equal(f._kf.x, x_before)
    assert later.distance == pytest.approx(now.distance + 0.3 * now.rate, abs=1e-9)
    assert later.variance > now.variance and later.age == pytest.approx(now.age + 0.3)
    assert later.rate == pytest.approx(-1.2, abs=0.1)


def _track(d: float, nearest: float | None = None, bearing: float = 0.0) -> VipTrack:
    return VipTrack(0.0, d, 0.0, 0.01, "tracking", 0.0, nearest, bearing)


def test_guard_zeroes_on_no_track_or_nan_distance_whatever_the_controller_sent():
    sup = Supervisor()
    cmd = VelocityCommand(1.0, 0.2, -0.1, 0.3, t=1.0, reason="a buggy controller")
    for tr in (None, _track(math.nan), _track(3.0, nearest=math.nan), _track(3.0, bearing=math.nan)):
        out = sup.guard(cmd, "follow", tr)
        assert (out.vx, out.vy, out.vz, out.yaw_rate) == (0.0, 0.0, 0.0, 0.0), tr


def test_guard_caps_the_towards_vip_component_at_the_envelope():
    sup = Supervisor()
    out = sup.guard(VelocityCommand(1.5, 0.0, 0.0, 0.0, t=1.0), "follow", _track(3.0), forward_limit=0.6)
    assert out.vx == pytest.approx(0.6) and "stopping envelope" in out.reason
    # moving away is never limited by it, and below d_min nothing towards the VIP passes
    assert sup.guard(VelocityCommand(-0.3, 0.0, 0.0, 0.0), "follow", _track(3.0), forward_limit=0.0).vx == -0.3
    assert sup.guard(VelocityCommand(0.4, 0.0, 0.0, 0.0), "follow", _track(3.0, nearest=1.9)).vx <= 0.0


def _tel(t: float, alt: float = 0.0, armed: bool = False) -> Telemetry:
    return Telemetry(t, armed, "GUIDED", (0.0, 0.0, -alt), alt, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 90.0, 0.0, True)


def _airborne_follow(sup: Supervisor) -> float:
    t = 0.0
    while sup.state != "follow" and t < 30.0:
        airborne = sup.state in ("takeoff", "acquire") and t > 3.0
        sup.update(t, track=_track(3.0), telemetry=_tel(t, 1.5 if airborne else 0.0, armed=airborne))
        t += 0.1
    assert sup.state == "follow"
    return t


def test_an_estimate_older_than_max_latency_is_not_acted_on():
    sup = Supervisor(perception=PerceptionConfig(max_latency_s=0.5))
    t = _airborne_follow(sup)
    d = sup.update(t, track=_track(3.0), telemetry=_tel(t, 1.5, True), estimate_age=0.3)
    assert d.state == "follow" and d.action == "follow"
    d = sup.update(t + 0.1, track=_track(3.0), telemetry=_tel(t, 1.5, True), estimate_age=0.6)
    assert d.state == "hold" and d.action == "hold" and d.reason.startswith("vip_stale")
    d = sup.update(t + 0.2, track=_track(3.0), telemetry=_tel(t, 1.5, True), estimate_age=0.1)
    assert d.state == "follow"


def test_takeoff_does_not_flap_with_the_vip_near_d_min():
    sup = Supervisor()
    states = []
    near = [1.95, 2.15]  # a VIP standing at about 2 m, readings either side of it
    for k in range(100):
        states.append(sup.update(k * 0.1, track=_track(near[k % 2]), telemetry=_tel(k * 0.1)).state)
    assert "takeoff" not in states  # below d_min + hysteresis: no takeoff cue at all
    sup, states = Supervisor(), []
    for k in range(100):  # one clear reading, then readings either side of 2.0: one cue, one call-off
        d = 2.0 + TAKEOFF_HYSTERESIS_M + 0.1 if k < 3 else near[k % 2]
        states.append(sup.update(10 + k * 0.1, track=_track(d), telemetry=_tel(10 + k * 0.1)).state)
    entries = sum(1 for a, b in zip(states, states[1:]) if a == "preflight" and b == "takeoff")
    assert entries == 0 and states[0] == "takeoff" and "preflight" in states
