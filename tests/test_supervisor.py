"""Supervisor: every transition and failsafe path, combinations, and `guard` below d_min."""
import math
from dataclasses import dataclass, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neo_flight.config import FollowConfig, SupervisorConfig
from neo_flight.types import Hazard, Telemetry, VelocityCommand, VipTrack
from safety.cues import CuePolicy
from safety.supervisor import ACTIONS, STATES, Supervisor

DT = 0.1


@dataclass
class Vehicle:
    """A minimal vehicle that carries out the supervisor's actions (enough to close the loop)."""

    armed: bool = False
    mode: str = "STABILIZE"
    altitude: float = 0.0
    speed: float = 0.0
    battery: float = 90.0
    link_ok: bool = True
    heartbeat_age: float = 0.1
    pilot_override: bool = False
    north: float = 0.0
    landing: bool = False

    def apply(self, action):
        if action == "arm_takeoff" and not self.armed:
            self.armed, self.mode = True, "GUIDED"
        if self.armed and not self.landing and self.altitude < 1.5:
            self.altitude = min(1.5, self.altitude + 0.5 * DT * 10)
        if action in ("hold", "land", "backoff"):
            self.speed = max(0.0, self.speed - 1.0)  # brakes within a couple of frames
        if action == "land" and not self.landing:
            self.landing, self.mode = True, "LAND"
        if self.landing:
            self.altitude = max(0.0, self.altitude - 0.5)
            if self.altitude == 0.0:
                self.armed = False

    def telemetry(self, t):
        return Telemetry(
            t=t, armed=self.armed, mode=self.mode, position=(self.north, 0.0, -self.altitude),
            altitude=self.altitude, velocity=(self.speed, 0.0, 0.0), attitude=(0.0, 0.0, 0.0),
            battery=self.battery, heartbeat_age=self.heartbeat_age, link_ok=self.link_ok,
            pilot_override=self.pilot_override, landed=self.altitude == 0.0,
        )


def track(d=3.0, status="tracking", age=0.0, nearest=None, bearing=0.0, t=0.0):
    return VipTrack(t=t, distance=d, rate=0.0, variance=0.01, status=status, age=age, nearest=nearest, bearing=bearing)


class Mission:
    """Steps a supervisor and a vehicle together at 10 Hz."""

    def __init__(self, config=None, follow=None, **vehicle):
        self.sup = Supervisor(config or SupervisorConfig(cue_lead_s=0.5), follow or FollowConfig())
        self.veh = Vehicle(**vehicle)
        self.t = 0.0
        self.log = []

    def step(self, tr=..., telemetry=..., **kw):
        tr = track(t=self.t) if tr is ... else tr
        tel = self.veh.telemetry(self.t) if telemetry is ... else telemetry
        d = self.sup.update(self.t, track=tr, telemetry=tel, **kw)
        assert d.action in ACTIONS and d.state in STATES and d.reason and d.t == self.t
        self.veh.apply(d.action)
        self.log.append(d)
        self.t = round(self.t + DT, 6)
        return d

    def run(self, seconds, **kw):
        d = None
        for _ in range(int(round(seconds / DT))):
            d = self.step(**kw)
        return d

    def until(self, state, limit=60.0, **kw):
        for _ in range(int(limit / DT)):
            d = self.step(**kw)
            if d.state == state:
                return d
        raise AssertionError(f"never reached {state}; last: {self.log[-1]}")

    def to_follow(self):
        self.until("follow")
        self.veh.speed = 1.0
        return self


def states(m):
    return [tr.state for tr in m.sup.transitions]


# ---------------------------------------------------------------------- the nominal mission

def test_nominal_mission_every_transition_has_reason_and_time():
    m = Mission().to_follow()
    m.run(1.0)
    d = m.until("land", stop_requested=True)
    assert d.cause == "operator_stop"
    m.until("landed")
    assert states(m) == ["takeoff", "acquire", "follow", "land", "landed"]
    for tr in m.sup.transitions:
        assert tr.reason and tr.cause and math.isfinite(tr.t)
    causes = [tr.cause for tr in m.sup.transitions]
    assert causes == ["ready", "airborne", "vip_acquired", "operator_stop", "touchdown"]


def test_takeoff_only_after_the_cue_lead_and_with_the_vip_ahead():
    m = Mission(SupervisorConfig(cue_lead_s=1.0))
    d = m.step()
    assert d.state == "takeoff" and d.changed and d.action == "none"
    first_arm = next(x for x in (m.step() for _ in range(30)) if x.action == "arm_takeoff")
    assert first_arm.t - d.t >= 1.0


@pytest.mark.parametrize(
    "kw, why",
    [
        (dict(tr=track(1.6)), "needs >= 2"),
        (dict(tr=track(3.0, nearest=1.9)), "needs >= 2"),  # the nearest source governs
        (dict(tr=None), "VIP not seen"),
        (dict(tr=track(3.0, status="coasting", age=0.6)), "VIP not seen"),
        (dict(identity_ambiguous=True), "vest candidates"),
        (dict(hazards=[Hazard(1, "car", "imminent", 1.0, "ahead", 0.0, 0.0)]), "imminent car"),
        (dict(telemetry=None), "no telemetry"),
        (dict(stop_requested=False, home=(500.0, 0.0, 0.0)), "from home"),
    ],
)
def test_takeoff_interlocks(kw, why):
    m = Mission()
    for _ in range(20):
        d = m.step(**kw)
        assert d.state == "preflight" and d.action == "none"
    assert d.cause == "not_ready" and why in d.reason


def test_takeoff_refused_on_low_battery_and_on_a_flagged_override():
    assert Mission(battery=15.0).run(2.0).state == "preflight"
    assert Mission(pilot_override=True).run(2.0).state == "preflight"


def test_takeoff_aborted_during_the_cue_lead_when_the_vip_comes_close():
    m = Mission(SupervisorConfig(cue_lead_s=1.0))
    assert m.step().state == "takeoff"
    d = m.step(tr=track(1.5))
    assert d.state == "preflight" and d.changed and "needs >= 2" in d.reason
    assert not m.veh.armed


def test_stop_before_takeoff_aborts_without_flying():
    m = Mission()
    d = m.step(stop_requested=True)
    assert d.state == "landed" and d.cause == "operator_stop" and not m.veh.armed


def test_takeoff_timeout_when_the_vehicle_never_arms():
    m = Mission(SupervisorConfig(cue_lead_s=0.2, takeoff_timeout_s=2.0))
    m.step()
    m.veh.apply = lambda action: None  # the vehicle ignores everything
    d = m.until("landed", limit=5.0)
    assert d.cause == "takeoff_failed"


def test_acquire_waits_for_the_vip_then_times_out_to_land():
    m = Mission(SupervisorConfig(cue_lead_s=0.2, acquire_timeout_s=3.0))
    m.until("acquire")
    d = m.run(1.0, tr=None)
    assert d.state == "acquire" and d.action == "hold"
    d = m.until("land", tr=None)
    assert d.cause == "acquire_timeout"


# ---------------------------------------------------------------------- VIP failsafes

def test_vip_coasting_within_grace_keeps_following_then_holds():
    m = Mission().to_follow()
    d = m.step(tr=track(3.0, status="coasting", age=0.2))
    assert d.state == "follow" and d.action == "follow"
    d = m.step(tr=track(3.0, status="coasting", age=0.5))
    assert d.state == "hold" and d.cause == "vip_coasting" and d.action == "hold"
    d = m.step()
    assert d.state == "follow" and d.cause == "resumed"


def test_vip_lost_holds_then_lands_after_the_timeout():
    cfg = SupervisorConfig(cue_lead_s=0.5, vip_lost_land_s=3.0)
    m = Mission(cfg).to_follow()
    t_lost = m.t
    d = m.step(tr=track(3.0, status="lost", age=4.0))
    assert d.state == "hold" and d.cause == "vip_lost"
    d = m.until("land", tr=None)
    assert d.cause == "vip_lost" and d.t - t_lost >= 3.0 - 1e-9
    assert CuePolicy().on_state(d.t, d.state, d.reason)[0].text == "guidance lost, landing"


def test_identity_ambiguous_two_vest_candidates_holds_then_lands():
    cfg = SupervisorConfig(cue_lead_s=0.5, vip_lost_land_s=2.0)
    m = Mission(cfg).to_follow()
    d = m.step(identity_ambiguous=True)
    assert d.state == "hold" and d.cause == "identity_ambiguous"
    assert CuePolicy().on_state(d.t, d.state, d.reason)[0].text == "guidance lost, please stop"
    d = m.until("land", identity_ambiguous=True)
    assert d.cause == "identity_ambiguous"


def test_too_close_backs_off_in_follow_and_hold():
    m = Mission().to_follow()
    d = m.step(tr=track(1.8))
    assert d.state == "follow" and d.action == "backoff" and d.cause == "too_close"
    d = m.step(tr=track(1.8), identity_ambiguous=True)
    assert d.state == "hold" and d.action == "backoff"
    d = m.step(tr=track(2.5))
    assert d.state == "follow" and d.action == "follow"


# ---------------------------------------------------------------------- link, battery, geofence

def test_link_silent_holds_then_lands():
    m = Mission().to_follow()
    m.veh.heartbeat_age = 2.0
    d = m.step()
    assert d.state == "hold" and d.cause == "link_lost"
    assert CuePolicy().on_state(d.t, d.state, d.reason)[0].text == "link lost, please stop"
    m.veh.heartbeat_age = 9.0
    d = m.step()
    assert d.state == "land" and d.cause == "link_lost"


def test_no_telemetry_at_all_counts_as_link_silence():
    m = Mission().to_follow()
    last_heartbeat = m.log[-1].t - m.veh.heartbeat_age  # the last telemetry we had
    d = m.until("hold", telemetry=None)
    assert d.cause == "link_lost" and d.t - last_heartbeat > 1.5 >= d.t - DT - last_heartbeat - 1e-9
    d = m.until("land", telemetry=None)
    assert d.cause == "link_lost" and d.t - last_heartbeat > 8.0 >= d.t - DT - last_heartbeat - 1e-9


def test_link_recovers_before_the_land_timeout_resumes_following():
    m = Mission().to_follow()
    m.veh.link_ok = False
    d = m.run(3.0)
    assert d.state == "hold"
    m.veh.link_ok = True
    assert m.step().state == "follow"


def test_link_lost_while_vip_lost_lands_on_the_earlier_timeout():
    cfg = SupervisorConfig(cue_lead_s=0.5, link_hold_s=1.0, link_land_s=4.0, vip_lost_land_s=6.0)
    m = Mission(cfg).to_follow()
    last_heartbeat = m.log[-1].t - m.veh.heartbeat_age
    m.veh.link_ok = False
    d = m.step(tr=None)
    assert d.state == "hold"
    d = m.until("land", tr=None)
    assert d.cause == "link_lost" and d.t - last_heartbeat > 4.0 >= d.t - DT - last_heartbeat - 1e-9
    # ... and the other way round: the VIP timeout comes first.
    cfg = SupervisorConfig(cue_lead_s=0.5, link_hold_s=1.0, link_land_s=8.0, vip_lost_land_s=3.0)
    m = Mission(cfg).to_follow()
    m.veh.link_ok = False
    assert m.until("land", tr=None).cause == "vip_lost"


def test_battery_low_lands_from_follow():
    m = Mission().to_follow()
    m.veh.battery = 19.0
    d = m.step()
    assert d.state == "land" and d.cause == "battery_low"
    assert CuePolicy().on_state(d.t, d.state, d.reason)[0].text == "battery low, landing"


def test_battery_low_during_hold_lands():
    m = Mission().to_follow()
    assert m.step(tr=None).state == "hold"
    m.veh.battery = 10.0
    d = m.step(tr=None)
    assert d.previous_state == "hold" and d.state == "land" and d.cause == "battery_low"
    m.until("landed", tr=None)


def test_geofence_radius_holds_returns_or_lands():
    cfg = SupervisorConfig(cue_lead_s=0.5, geofence_radius_m=20.0, geofence_land_s=2.0)
    m = Mission(cfg).to_follow()
    m.veh.north = 25.0
    d = m.step()
    assert d.state == "hold" and d.cause == "geofence" and "radius" in d.reason
    m.veh.north = 15.0  # drifted back inside
    assert m.step().state == "follow"
    m.veh.north = 25.0
    d = m.until("land")
    assert d.cause == "geofence"


def test_geofence_altitude_and_home_offset():
    m = Mission(SupervisorConfig(cue_lead_s=0.5, geofence_alt_m=5.0)).to_follow()
    m.veh.altitude = 6.0
    d = m.step()
    assert d.state == "hold" and "altitude" in d.reason
    m = Mission(SupervisorConfig(cue_lead_s=0.5, geofence_radius_m=20.0)).to_follow()
    m.veh.north = 25.0
    assert m.step(home=(10.0, 0.0, 0.0)).state == "follow"  # 15 m from this home


# ---------------------------------------------------------------------- pilot override, disarm, stop

def test_pilot_override_during_follow_releases_and_never_switches_back():
    m = Mission().to_follow()
    m.veh.pilot_override, m.veh.mode = True, "LOITER"
    d = m.step()
    assert d.state == "emergency" and d.action == "release" and d.cause == "pilot_override"
    m.veh.pilot_override, m.veh.mode = False, "GUIDED"  # even if everything looks fine again
    for _ in range(30):
        d = m.step()
        assert d.state == "emergency" and d.action == "release"
    cmd = m.sup.guard(VelocityCommand(1.0, 0.0, 0.0, 0.3))
    assert (cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    m.veh.altitude, m.veh.armed = 0.0, False  # the pilot lands
    d = m.step()
    assert d.state == "landed" and d.action == "none"


def test_mode_change_without_the_flag_is_an_override_too():
    m = Mission().to_follow()
    m.veh.mode = "STABILIZE"
    d = m.step()
    assert d.state == "emergency" and "STABILIZE" in d.reason


def test_mode_check_ignores_links_whose_modes_we_never_saw():
    # A Tello-like link reports its own mode names: never ours, so never an "override".
    m = Mission(SupervisorConfig(cue_lead_s=0.5, commanded_modes=["GUIDED"]))
    m.veh.apply_orig = m.veh.apply
    m.veh.mode = "sdk"

    def apply(action, veh=m.veh):
        veh.apply_orig(action)
        veh.mode = "sdk"

    m.veh.apply = apply
    assert m.until("follow").state == "follow"
    assert m.run(1.0).state == "follow"


def test_pilot_override_during_land_releases():
    m = Mission().to_follow()
    m.step(stop_requested=True)
    m.veh.pilot_override = True
    assert m.step().state == "emergency"


def test_disarmed_in_flight_ends_the_mission():
    m = Mission().to_follow()
    m.veh.armed = False
    d = m.step()
    assert d.state == "landed" and d.cause == "disarmed" and d.action == "none"


def test_operator_stop_is_latched():
    m = Mission().to_follow()
    assert m.step(stop_requested=True).state == "land"
    m.run(2.0, stop_requested=False)
    assert m.sup.state in ("land", "landed")


# ---------------------------------------------------------------------- landing

def test_land_cues_first_waits_to_stop_then_lands():
    m = Mission(SupervisorConfig(cue_lead_s=1.0, stopped_speed_mps=0.3)).to_follow()
    m.veh.speed = 5.0  # needs several frames to brake
    d_enter = m.step(stop_requested=True)
    assert d_enter.state == "land" and d_enter.changed and d_enter.action == "hold"
    first_land = None
    for _ in range(50):
        d = m.step()
        if d.action == "land":
            first_land = d
            break
        assert d.action == "hold"
    assert first_land is not None
    assert first_land.t - d_enter.t >= 1.0 - 1e-9
    assert m.log[-2].action == "hold"  # stopped (hold) right before landing


def test_land_backs_off_until_the_vip_is_far_enough():
    m = Mission().to_follow()
    m.step(stop_requested=True)
    for _ in range(30):
        d = m.step(tr=track(1.5))
        assert d.action == "backoff"
    d = m.run(1.0, tr=track(2.5))
    assert d.action in ("land", "none") or d.state == "landed"
    assert any(x.action == "land" for x in m.log)


def test_land_waits_at_most_land_wait_max_s():
    m = Mission(SupervisorConfig(cue_lead_s=0.5, land_wait_max_s=3.0)).to_follow()
    m.step(stop_requested=True)
    t0 = m.t
    d = None
    for _ in range(60):
        d = m.step(tr=track(1.5))
        if d.action == "land":
            break
    assert d.action == "land" and "forced" in d.reason and d.t - t0 >= 3.0 - DT - 1e-9


def test_landed_disarms_when_still_armed():
    m = Mission().to_follow()
    m.step(stop_requested=True)

    def apply(action, veh=m.veh):  # touches down but stays armed
        if action == "land":
            veh.landing, veh.altitude, veh.speed = True, 0.0, 0.0

    m.veh.apply = apply
    d = m.until("landed")
    assert d.action == "disarm"


# ---------------------------------------------------------------------- guard

def test_guard_zeroes_in_non_flying_states_and_clamps_in_follow():
    sup = Supervisor()
    cmd = VelocityCommand(3.0, 0.0, 2.0, 5.0, t=1.0, reason="ctl")
    for state in ("preflight", "takeoff", "hold", "land", "landed", "emergency"):
        out = sup.guard(cmd, state)
        assert (out.vx, out.vy, out.vz, out.yaw_rate) == (0, 0, 0, 0) and "guard" in out.reason
    f = FollowConfig()
    out = sup.guard(cmd, "follow", track(3.0))
    assert out.horizontal_speed == pytest.approx(f.max_speed)
    assert out.vz == f.max_vz and out.yaw_rate == f.max_yaw_rate and out.t == 1.0
    ok = VelocityCommand(0.5, 0.0, 0.0, 0.1)
    assert sup.guard(ok, "follow", track(3.0)) is ok
    out = sup.guard(cmd, "acquire", track(3.0))
    assert (out.vx, out.vy, out.vz) == (0, 0, 0) and out.yaw_rate == f.max_yaw_rate


def test_guard_below_d_min_removes_the_towards_vip_component():
    sup = Supervisor()
    out = sup.guard(VelocityCommand(1.0, 0.0, 0.0, 0.0), "follow", track(1.9))
    assert out.vx <= 0.0 and "d_min" in out.reason
    back = sup.guard(VelocityCommand(-2.0, 0.0, 0.0, 0.0), "follow", track(1.9))
    assert back.vx == pytest.approx(-FollowConfig().backoff_speed)
    # VIP off to the right: moving right is towards them too.
    out = sup.guard(VelocityCommand(0.0, 1.0, 0.0, 0.0), "follow", track(1.9, bearing=0.5))
    assert out.vx * math.cos(0.5) + out.vy * math.sin(0.5) <= 1e-12


_STATES_FOR_GUARD = st.sampled_from(STATES)
_SPEED = st.floats(-20, 20, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    vx=_SPEED, vy=_SPEED, vz=_SPEED, yr=_SPEED,
    d=st.floats(0.0, 1.999, allow_nan=False),
    nearest=st.one_of(st.none(), st.floats(0.0, 10.0)),
    bearing=st.floats(-0.8, 0.8),
    state=_STATES_FOR_GUARD,
    last_action=st.sampled_from(ACTIONS),
)
def test_guard_never_lets_a_towards_vip_command_through_below_d_min(vx, vy, vz, yr, d, nearest, bearing, state,
                                                                     last_action):
    sup = Supervisor()
    # Put the supervisor in any state/last action, as an upstream bug could find it.
    sup._state = state
    sup._last = replace(Supervisor().update(0.0, track=None, telemetry=None), action=last_action, state=state)
    tr = track(d if nearest is None else max(d, nearest), nearest=None if nearest is None else min(d, nearest),
               bearing=bearing)
    assert tr.governing_distance < 2.0
    out = sup.guard(VelocityCommand(vx, vy, vz, yr), state, tr)
    towards = out.vx * math.cos(bearing) + out.vy * math.sin(bearing)
    assert towards <= 1e-9
    assert out.horizontal_speed <= FollowConfig().backoff_speed + 1e-9
    assert out.vz <= 0.0  # never descending onto the person
    assert abs(out.yaw_rate) <= FollowConfig().max_yaw_rate + 1e-12
