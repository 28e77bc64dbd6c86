"""FollowController and the FoV band: geometry, config checks, hard rules, property tests."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import controllers.follow as follow_mod
from controllers import FollowController, offset_band
from neo_flight import geometry
from neo_flight.config import CameraConfig, FollowConfig, VehicleConfig, config_from_mapping
from neo_flight.errors import ConfigError
from neo_flight.geometry import camera_intrinsics
from neo_flight.types import CameraIntrinsics, Telemetry, VipTrack

CAM = camera_intrinsics(CameraConfig())  # Tello: 82.6 deg diagonal at 960x720
VFOV = CAM.vfov_rad
CFG = FollowConfig()
DT = 1.0 / 30.0


def _track(t: float, d: float, status: str = "tracking", rate: float = 0.0, nearest: float | None = None,
           age: float = 0.0) -> VipTrack:
    return VipTrack(t, d, rate, 0.01, status, age, nearest)


def _tel(t: float, alt: float = 1.5, v_fwd: float = 0.0, yaw: float = 0.0) -> Telemetry:
    vel = (v_fwd * math.cos(yaw), v_fwd * math.sin(yaw), 0.0)
    return Telemetry(t, True, "GUIDED", (0.0, 0.0, -alt), alt, vel, (0.0, 0.0, yaw), 80.0, 0.0, True)


def _pinhole_row(d: float, below_camera_m: float, pitch: float, cam: CameraIntrinsics) -> float:
    """Image row of a point d ahead and `below_camera_m` below a camera pitched down by `pitch`."""
    # Rotate the (forward, down) vector into camera axes: z forward along the optical axis, y down.
    z = d * math.cos(pitch) + below_camera_m * math.sin(pitch)
    y = -d * math.sin(pitch) + below_camera_m * math.cos(pitch)
    return cam.cy + cam.fy * y / z


# ---------------------------------------------------------------- geometry


def test_offset_band_is_reexported_not_duplicated():
    assert follow_mod.offset_band is geometry.offset_band


def test_band_numbers_for_tello_match_issue():
    assert offset_band(2.0, VFOV, 0.0, 1.7) == pytest.approx((-1.05, -0.08), abs=0.01)
    assert offset_band(4.0, VFOV, 0.0, 1.7) == pytest.approx((-2.1, 0.98), abs=0.01)


@settings(max_examples=200, deadline=None)
@given(d=st.floats(1.0, 8.0), pitch_deg=st.floats(-10.0, 25.0), vfov_deg=st.floats(35.0, 80.0),
       vip=st.floats(1.2, 2.0), frac=st.floats(0.3, 1.0))
def test_offset_band_against_pinhole_projection(d, pitch_deg, vfov_deg, vip, frac):
    height = 720
    f = 0.5 * height / math.tan(math.radians(vfov_deg) / 2)
    cam = CameraIntrinsics(960, height, f, f, 480.0, 360.0)
    pitch = math.radians(pitch_deg)
    lo, hi = offset_band(d, cam.vfov_rad, pitch, vip, frac)
    # h' = drone height - VIP height: the head is h' below the camera, the fraction point h' + frac*vip.
    assert _pinhole_row(d, lo, pitch, cam) == pytest.approx(0.0, abs=1e-6)  # head on the top edge
    assert _pinhole_row(d, hi + frac * vip, pitch, cam) == pytest.approx(height, abs=1e-6)  # bottom edge
    if lo < hi:
        mid = 0.5 * (lo + hi)
        assert 0.0 < _pinhole_row(d, mid, pitch, cam) < height
        assert 0.0 < _pinhole_row(d, mid + frac * vip, pitch, cam) < height
        eps = 1e-3
        assert _pinhole_row(d, lo - eps, pitch, cam) < 0.0  # head leaves the top
        assert _pinhole_row(d, hi + eps + frac * vip, pitch, cam) > height  # body leaves the bottom


def test_target_offset_follows_line_and_clamps():
    cfg = FollowConfig(h_near=-0.5, h_far=0.3)
    ctrl = FollowController(cfg, vfov_rad=VFOV)
    assert ctrl.target_offset(2.0) == pytest.approx(-0.5)
    assert ctrl.target_offset(4.0) == pytest.approx(0.3)
    assert ctrl.target_offset(3.0) == pytest.approx(-0.1)
    # Beyond d_min the line is extrapolated, then clamped into the (narrower) band.
    lo, hi = ctrl.band(1.5)
    assert ctrl.target_offset(1.5) == pytest.approx(min(max(-0.7, lo), hi))
    assert ctrl.target_altitude(3.0) == pytest.approx(cfg.vip_height_m - 0.1)


def test_default_line_is_paper_flight_height_when_it_fits():
    ctrl = FollowController(vfov_rad=VFOV)
    # 1.5 m flight height for a 1.7 m VIP fits the Tello band at both ends.
    assert ctrl.target_altitude(2.0) == pytest.approx(1.5)
    assert ctrl.target_altitude(4.0) == pytest.approx(1.5)


def test_intrinsics_instead_of_vfov():
    assert FollowController(intrinsics=CAM).vfov_rad == pytest.approx(VFOV)
    with pytest.raises(ConfigError, match="vfov_rad or intrinsics"):
        FollowController()


@pytest.mark.parametrize("kw, needle", [
    ({"d_min": 1.5}, "d_min: got 1.5"),
    ({"d_max": 4.5}, "d_max: got 4.5"),
    ({"d_min": 3.5, "d_max": 3.0, "d_target": 3.2}, "must be below d_max"),
    ({"h_far": 1.7}, "h_far: h' = 1.70 m at d = 4.0 m lies outside the FoV band [-2.11, 0.98]"),
    ({"backoff_speed": 0.8}, "backoff_speed: got 0.8"),
])
def test_bad_follow_config_rejected_with_numbers(kw, needle):
    with pytest.raises(ConfigError) as exc:
        FollowController(FollowConfig(**kw), vfov_rad=VFOV)
    assert needle in str(exc.value)


def test_paper_endpoints_rejected_at_load():
    with pytest.raises(ConfigError, match="outside the FoV band"):
        config_from_mapping({"follow": {"h_near": 1.7, "h_far": 1.7}})


# ---------------------------------------------------------------- behaviour


def test_forward_when_far_backward_when_close_in_band():
    ctrl = FollowController(vfov_rad=VFOV)
    for k in range(60):
        far = ctrl.update(_track(k * DT, 3.8), 0.0, _tel(k * DT))
    assert far.vx > 0.3 and far.reason.startswith("follow")  # the stopping envelope may cap it at 3.8 m
    ctrl.reset()
    # nearer than the reverse deadband (follow.REVERSE_DEADBAND_M inside d_target), still above d_min
    close = CFG.d_target - follow_mod.REVERSE_DEADBAND_M - 0.1
    assert close > CFG.d_min
    for k in range(60):
        near = ctrl.update(_track(k * DT, close), 0.0, _tel(k * DT))
    assert -CFG.backoff_speed <= near.vx < 0.0


def test_feed_forward_matches_vip_speed():
    # A quick airframe (tau 0.15 s, 5 m/s^2): the stopping envelope at 3 m is not what binds here.
    ctrl = FollowController(FollowConfig(kp=0.0, ki=0.0, kd=0.0), vfov_rad=VFOV,
                            vehicle=VehicleConfig(velocity_tau_s=0.15, max_decel_mps2=5.0))
    # Drone flying 1.0 m/s, gap opening at 0.2 m/s: VIP walks 1.2 m/s.
    for k in range(90):
        cmd = ctrl.update(_track(k * DT, 3.0, rate=0.2), 0.0, _tel(k * DT, v_fwd=1.0))
    # the vehicle should fly the VIP's 1.2 m/s; the command adds the lag compensation on the 0.2 m/s shortfall
    lag = min(follow_mod.LAG_GAIN * 0.2, ctrl.vehicle.velocity_tau_s * ctrl.config.max_accel)
    assert cmd.vx == pytest.approx(1.2 + lag, abs=1e-6)
    # without telemetry there is no measured speed to compensate: the command is the VIP's speed itself
    ctrl.reset()
    for k in range(90):
        cmd = ctrl.update(_track(k * DT, 3.0, rate=0.0), 0.0, None)
    assert cmd.vx == pytest.approx(0.0, abs=1e-6)


def test_yaw_towards_bearing_and_limited():
    ctrl = FollowController(vfov_rad=VFOV)
    assert ctrl.update(_track(0.0, 3.0), 0.2, None).yaw_rate > 0.0  # VIP right -> turn right
    assert ctrl.update(_track(DT, 3.0), -0.2, None).yaw_rate < 0.0
    assert ctrl.update(_track(2 * DT, 3.0), 3.0, None).yaw_rate == pytest.approx(CFG.max_yaw_rate)
    assert ctrl.update(_track(3 * DT, 3.0), math.nan, None).yaw_rate == 0.0


def test_altitude_correction_sign_and_none_telemetry():
    ctrl = FollowController(vfov_rad=VFOV)
    low = [ctrl.update(_track(k * DT, 3.0), 0.0, _tel(k * DT, alt=0.8)) for k in range(30)][-1]
    assert low.vz < 0.0  # below target: climb (FRD: negative down)
    ctrl.reset()
    high = [ctrl.update(_track(k * DT, 3.0), 0.0, _tel(k * DT, alt=2.4)) for k in range(30)][-1]
    assert high.vz > 0.0
    ctrl.reset()
    assert all(ctrl.update(_track(k * DT, 3.0), 0.0, None).vz == 0.0 for k in range(10))


def test_acceleration_limit_in_follow():
    ctrl = FollowController(vfov_rad=VFOV)
    prev = 0.0
    for k in range(60):
        cmd = ctrl.update(_track(k * DT, 4.0), 0.0, None)
        assert abs(cmd.vx - prev) <= CFG.max_accel * DT + 1e-9
        prev = cmd.vx
    assert prev > 0.5


def test_below_d_min_never_forward_even_from_full_speed():
    ctrl = FollowController(vfov_rad=VFOV)
    for k in range(120):
        ctrl.update(_track(k * DT, 4.0, rate=1.0), 0.0, _tel(k * DT, v_fwd=1.0))
    cmd = ctrl.update(_track(120 * DT, 3.0, nearest=1.85), 0.0, _tel(120 * DT, v_fwd=1.0))
    assert cmd.vx <= 0.0
    assert cmd.reason == "backoff: nearest 1.85 m < d_min 2.00 m"


def test_braking_envelope_near_d_min():
    ctrl = FollowController(FollowConfig(kp=5.0, feed_forward=1.5), vfov_rad=VFOV)
    for k in range(200):
        # The fused distance says far, the nearest source says 2.3 m: speed stays stoppable.
        cmd = ctrl.update(_track(k * DT, 3.9, rate=1.0, nearest=2.3), 0.0, _tel(k * DT, v_fwd=1.0))
        assert cmd.vx <= math.sqrt(2 * CFG.max_accel * (0.3 - follow_mod.ENVELOPE_MARGIN_M)) + 1e-9


def test_backoff_is_slow_and_bounded_then_holds_and_resets():
    ctrl = FollowController(vfov_rad=VFOV)
    retreat, t, cmds = 0.0, 0.0, []
    prev_vx = 0.0
    for k in range(400):  # 13 s with the VIP too close
        cmd = ctrl.update(_track(t, 1.7), 0.0, _tel(t))
        retreat += max(0.0, -prev_vx) * DT
        cmds.append(cmd)
        prev_vx = cmd.vx
        t += DT
    assert all(-CFG.backoff_speed - 1e-12 <= c.vx <= 0.0 for c in cmds)
    assert retreat <= CFG.backoff_max_m + 1e-6
    assert retreat == pytest.approx(CFG.backoff_max_m, abs=0.02)
    assert cmds[-1].vx == 0.0 and cmds[-1].reason.startswith("backoff limit")
    # Back in band: the budget refills; too close again: backs off again.
    ctrl.update(_track(t, 2.5), 0.0, _tel(t))
    assert ctrl.retreat_m == 0.0
    for k in range(10):
        t += DT
        cmd = ctrl.update(_track(t, 1.8), 0.0, _tel(t))
    assert cmd.vx < 0.0 and cmd.reason.startswith("backoff: nearest 1.80")


def test_empty_band_backs_off_and_holds_altitude():
    ctrl = FollowController(vfov_rad=VFOV)
    lo, hi = ctrl.band(0.9)
    assert lo > hi
    for k in range(30):
        cmd = ctrl.update(_track(k * DT, 0.9), 0.0, _tel(k * DT, alt=0.5))
        assert cmd.vz == 0.0 and cmd.vx <= 0.0
    assert cmd.vx < 0.0 and cmd.reason.startswith("backoff: FoV band empty at 0.90 m")


def test_coasting_grace_then_hold():
    ctrl = FollowController(vfov_rad=VFOV)
    for k in range(60):
        ctrl.update(_track(k * DT, 3.8), 0.0, _tel(k * DT))
    t0 = 60 * DT
    within = ctrl.update(_track(t0, 3.8, status="coasting", age=0.6), 0.2, _tel(t0))
    assert within.reason.startswith("coasting: predict") and within.vx > 0.0
    after = ctrl.update(_track(t0 + CFG.coast_grace_s + 0.05, 3.8, status="coasting", age=1.0), 0.2, _tel(t0))
    assert (after.vx, after.vy, after.vz, after.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    assert after.reason == "coasting: hold"
    # A track again: follows again.
    again = ctrl.update(_track(t0 + 1.0, 3.8), 0.0, _tel(t0 + 1.0))
    assert again.reason.startswith("follow")


def test_lost_holds_and_says_so():
    ctrl = FollowController(vfov_rad=VFOV)
    cmd = ctrl.update(_track(1.0, math.nan, status="lost"), 0.1, _tel(1.0))
    assert (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    assert cmd.reason == "lost: hold" and cmd.t == 1.0


def test_integrator_anti_windup():
    cfg = FollowConfig(ki=0.5, integral_limit=1.0)
    ctrl = FollowController(cfg, vfov_rad=VFOV)
    for k in range(600):  # 20 s far away at max speed: saturated, no wind-up
        ctrl.update(_track(k * DT, 4.0, rate=0.0), 0.0, None)
    assert abs(ctrl._integral) < 0.05
    unsat = FollowController(FollowConfig(ki=0.5, integral_limit=0.2, kp=0.0, kd=0.0, feed_forward=0.0),
                             vfov_rad=VFOV)
    for k in range(600):
        unsat.update(_track(k * DT, 3.1), 0.0, None)
    assert unsat._integral == pytest.approx(0.2)  # clamped at the limit


# ---------------------------------------------------------------- properties

#: Below this distance the band is empty: lo == hi where d * 2 tan(vfov/2) = visible_fraction * vip height.
D_EMPTY = CFG.visible_fraction * CFG.vip_height_m / (2 * math.tan(VFOV / 2))

step = st.tuples(
    st.floats(0.0, 0.2),  # dt
    st.floats(D_EMPTY + 0.01, 6.0),  # fused distance (band non-empty)
    st.sampled_from(["tracking", "tracking", "coasting", "lost"]),
    st.floats(-2.0, 2.0),  # rate
    st.one_of(st.none(), st.floats(0.6, 1.2)),  # nearest as a fraction of distance
    st.floats(-math.pi, math.pi),  # bearing
    st.one_of(st.none(), st.tuples(st.floats(0.0, 5.0), st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi))),
)

gains = st.fixed_dictionaries({
    "kp": st.floats(0.0, 10.0), "ki": st.floats(0.0, 5.0), "kd": st.floats(0.0, 5.0),
    "feed_forward": st.floats(0.0, 1.5), "kp_alt": st.floats(0.0, 10.0), "yaw_kp": st.floats(0.0, 20.0),
})


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(step, min_size=1, max_size=60), g=gains)
def test_commands_within_limits_and_rules(steps, g):
    cfg = FollowConfig(**g)
    ctrl = FollowController(cfg, vfov_rad=VFOV)
    t = 0.0
    for dt, d, status, rate, near_frac, bearing, tel in steps:
        t += dt
        nearest = None if near_frac is None else max(d * near_frac, 0.5)
        track = VipTrack(t, d if status != "lost" else math.nan, rate, 0.02, status, 0.0, nearest)
        telemetry = None if tel is None else _tel(t, alt=tel[0], v_fwd=tel[1], yaw=tel[2])
        cmd = ctrl.update(track, bearing, telemetry)
        assert all(math.isfinite(v) for v in (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate))
        assert -cfg.backoff_speed - 1e-12 <= cmd.vx <= cfg.max_speed + 1e-12
        assert abs(cmd.vz) <= cfg.max_vz + 1e-12
        assert abs(cmd.yaw_rate) <= cfg.max_yaw_rate + 1e-12
        assert cmd.vy == 0.0
        assert cmd.reason
        if status == "lost":
            assert cmd.horizontal_speed == 0.0 and cmd.vz == 0.0
            continue
        gov = track.governing_distance
        if gov < cfg.d_min:
            assert cmd.vx <= 0.0, cmd.reason  # never towards the VIP below d_min
        lo, hi = ctrl.band(gov)
        if lo > hi:  # the nearest source puts the VIP where no height works: back off, hold height
            assert cmd.vx <= 0.0 and cmd.vz == 0.0
            assert "FoV band empty" in cmd.reason or cmd.reason.startswith(("coasting", "backoff limit"))
        else:
            assert lo - 1e-9 <= ctrl.target_offset(gov) <= hi + 1e-9


@settings(max_examples=100, deadline=None)
@given(dts=st.lists(st.floats(0.0, 0.3), min_size=5, max_size=200), d=st.floats(0.3, 1.99),
       v0=st.floats(0.0, 1.5))
def test_retreat_bounded_property(dts, d, v0):
    ctrl = FollowController(vfov_rad=VFOV)
    t = 0.0
    prev = ctrl.update(_track(t, 3.0 + v0), 0.0, None)
    retreat = 0.0
    for dt in dts:
        t += dt
        retreat += max(0.0, -prev.vx) * dt
        prev = ctrl.update(_track(t, d), 0.0, None)
        assert prev.vx <= 0.0
        assert prev.vx >= -CFG.backoff_speed
    # Budget overrun is at most one interval of the last step length ratio (dt varies).
    assert retreat <= CFG.backoff_max_m + CFG.backoff_speed * max(dts) + 1e-9


@settings(max_examples=100, deadline=None)
@given(d=st.floats(0.05, D_EMPTY - 0.01), alt=st.one_of(st.none(), st.floats(0.0, 4.0)),
       bearing=st.floats(-1.0, 1.0), n=st.integers(1, 40))
def test_empty_band_property_backs_off(d, alt, bearing, n):
    ctrl = FollowController(vfov_rad=VFOV)
    lo, hi = ctrl.band(d)
    assert lo > hi
    for k in range(n):
        tel = None if alt is None else _tel(k * DT, alt=alt)
        cmd = ctrl.update(_track(k * DT, d), bearing, tel)
        assert cmd.vx <= 0.0 and cmd.vz == 0.0
        assert "FoV band empty" in cmd.reason
    if n > 1:
        assert cmd.vx < 0.0


def _hold_at(d: float, rate: float, frames: int = 60) -> list[float]:
    ctl = FollowController(CFG, vfov_rad=VFOV)
    out = []
    for k in range(frames):
        t = k * DT
        out.append(ctl.update(_track(t, d, rate=rate), 0.0, _tel(t, alt=ctl.target_altitude(d))).vx)
    return out


def test_no_blind_reverse_inside_the_deadband_while_the_vip_is_not_approaching():
    lo = CFG.d_target - follow_mod.REVERSE_DEADBAND_M
    assert min(_hold_at(lo + 0.05, 0.0)) >= 0.0  # a standing VIP a little near: the drone holds, it does not back
    assert min(_hold_at(CFG.d_target - 0.01, 0.2)) >= 0.0
    assert min(_hold_at(lo - 0.2, 0.0)) < -0.05  # nearer than the deadband: the distance hold backs off as before
    approaching = follow_mod.APPROACH_SPEED_MPS - 0.3  # the VIP walks towards the drone: back off at once
    assert min(_hold_at(CFG.d_target - 0.1, approaching)) < -0.05
