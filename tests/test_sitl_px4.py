"""MavlinkLink against the real PX4 v1.16 firmware (SITL with SIH, ../shared/sitl; skipped where absent).

PX4 SITL runs at speedup 1 (real time). One instance serves the module; instance 5 is system 6, so the
link must bind the id it is given, not the first talker. Full-length flights are marked long.
"""
from __future__ import annotations

import math
import time

import pytest

from drivers.mavlink import MavlinkLink
from drivers.mavlink_params import PX4_MIN_HOLD_S
from neo_flight.types import VelocityCommand
from sitl_rig import Px4Sitl, need_px4, wait as _wait


def wait(pred, timeout: float) -> bool:
    return _wait(pred, timeout, period=0.05)


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    need_px4()
    sitl = Px4Sitl(tmp_path_factory.mktemp("px4"))
    link = None
    try:
        sitl.start()
        link = MavlinkLink(sitl.url, target_system=sitl.system_id)
        link.connect(timeout=30.0)
        yield sitl, link
    finally:
        if link is not None:
            link.close()
        sitl.stop()


def _modes_seen(link: MavlinkLink, seconds: float, cmd: VelocityCommand | None = None) -> set[str]:
    seen = set()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if cmd is not None:
            link.send_velocity(cmd)
        seen.add(link.telemetry().mode)
        time.sleep(0.05)
    return seen


def test_px4_binds_its_system_id_and_learns_px4(px4):
    sitl, link = px4
    assert link.autopilot == "px4" and link.target_system == sitl.system_id == 6
    assert link.telemetry().link_ok and not link.telemetry().armed
    assert link._keeper.peer is not None  # udpin: replies go to PX4's address only
    # The link set PX4's offboard-loss timeout (drivers/mavlink_params.py: at least 0.5 s on PX4, whose
    # expiry is a failsafe) and PX4 confirmed it; the stopping envelope counts that value.
    assert wait(lambda: link.setpoint_hold_s is not None, 10.0), link._hold_state
    assert link.setpoint_hold_s == pytest.approx(PX4_MIN_HOLD_S, abs=1e-3)
    assert link.read_param("COM_OF_LOSS_T") == pytest.approx(PX4_MIN_HOLD_S, abs=1e-3)


@pytest.mark.long
def test_px4_takeoff_offboard_velocity_and_hold_never_lapses(px4):
    sitl, link = px4
    link.arm(timeout=60.0)  # the setpoint stream starts first: PX4 refuses OFFBOARD arming without it
    assert link.telemetry().armed
    link.takeoff(2.5)
    assert wait(lambda: link.telemetry().altitude > 2.2 and link.telemetry().mode == "AUTO.LOITER", 30.0)
    seen = _modes_seen(link, 4.0, VelocityCommand(1.0, 0.0, 0.0, 0.0))
    v = link.telemetry().velocity
    assert link.telemetry().mode == "OFFBOARD" and math.hypot(v[0], v[1]) > 0.4  # README: 0.5-0.8 m/s
    link.hold()
    seen |= _modes_seen(link, 3.0)
    tel = link.telemetry()
    # hold() switched to Hold before the stream ended: PX4's offboard-loss failsafe (Position) never fired.
    assert tel.mode == "AUTO.LOITER" and "POSCTL" not in seen and not tel.pilot_override
    assert tel.altitude > 1.5


@pytest.mark.long
def test_px4_offboard_loss_is_the_firmwares_failsafe(px4):
    """The companion dies in OFFBOARD: PX4 leaves OFFBOARD by itself within its timeout (COM_OF_LOSS_T, which
    the link set to 0.5 s; PX4's default is 1 s) plus margin."""
    sitl, link = px4
    if not link.telemetry().armed:
        link.arm(timeout=60.0)
        link.takeoff(2.5)
        assert wait(lambda: link.telemetry().altitude > 2.2, 30.0)
    _modes_seen(link, 2.0, VelocityCommand(0.5, 0.0, 0.0, 0.0))
    assert link.telemetry().mode == "OFFBOARD"
    link.close()  # the companion process is gone: no zero setpoint, no Hold
    watcher = MavlinkLink(sitl.url, target_system=sitl.system_id)
    try:
        watcher.connect(timeout=10.0)
        assert wait(lambda: watcher.telemetry().mode not in ("OFFBOARD", "UNKNOWN"), 5.0)
        assert watcher.telemetry().mode in ("POSCTL", "AUTO.LAND", "AUTO.LOITER", "AUTO.RTL", "ALTCTL")
        watcher.land()  # land() with disarm on the real firmware
        assert wait(lambda: not watcher.telemetry().armed, 60.0)
        assert watcher.telemetry().landed
    finally:
        watcher.close()


# ---------------------------------------------------------------- `sitl compare` on PX4
# PX4 flies SET_POSITION_TARGET_LOCAL_NED only in OFFBOARD (mavlink_receiver publishes the trajectory setpoint
# only when nav_state is OFFBOARD); after AUTO.TAKEOFF it loiters, so the compare's step must enter OFFBOARD
# first, or PX4 never reaches 0.63 m/s.

class _FakePx4Link:
    """Enough of a link for sitl_compare._velocity_mode: OFFBOARD once >= 1 s of streamed setpoints arrived."""

    autopilot = "px4"

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.mode = "AUTO.LOITER"
        self.streamed: list[float] = []
        self.once = 0

    @property
    def autopilot_time_s(self) -> float:
        return time.monotonic() - self.t0

    def telemetry(self):
        from types import SimpleNamespace
        return SimpleNamespace(mode=self.mode, velocity=(0.0, 0.0, 0.0), position=(0.0, 0.0, 0.0))

    def send_velocity(self, cmd: VelocityCommand) -> None:
        self.streamed.append(self.autopilot_time_s)
        if self.streamed[-1] - self.streamed[0] >= 1.0:
            self.mode = "OFFBOARD"

    def send_setpoint_once(self, cmd: VelocityCommand) -> None:
        self.once += 1


def test_compare_enters_offboard_before_a_px4_step():
    from neo_flight.app.commands.sitl_compare import _Probe, _velocity_mode

    link = _FakePx4Link()
    _velocity_mode(_Probe(link, wall_limit_s=10.0))
    assert link.mode == "OFFBOARD"
    gaps = [b - a for a, b in zip(link.streamed, link.streamed[1:])]
    assert gaps and max(gaps) < 0.5  # a >= 2 Hz stream, as PX4 needs before it accepts OFFBOARD
    assert link.once >= 5  # then about 1 s of zero hover in OFFBOARD before the step is timed
    link.autopilot = "ardupilot"  # GUIDED flies setpoints as they come: nothing to do
    link.mode, n = "GUIDED", len(link.streamed)
    _velocity_mode(_Probe(link, wall_limit_s=1.0))
    assert len(link.streamed) == n and link.mode == "GUIDED"


@pytest.mark.long
def test_compare_flies_its_step_on_the_simulated_px4():
    """MavlinkVehicle(autopilot="px4") ignores setpoints outside OFFBOARD, as PX4 does: the step row is finite."""
    from neo_flight.app.commands.sitl_compare import measure
    from sim_sitl.mavlink_vehicle import MavlinkVehicle

    veh = MavlinkVehicle("tcpin:127.0.0.1:0", autopilot="px4", time_to_ready=2.0)
    veh.start()
    try:
        f = measure(f"tcp:127.0.0.1:{veh.port}", autopilot="px4", wall_limit_s=60.0, stop_speeds=(1.0,))
    finally:
        veh.close()
    assert 0.0 < f.step63_s < 2.0 and math.isfinite(f.stop_s) and math.isfinite(f.guided_timeout_s)
    assert len(f.stop_sweep) == 1 and 0.0 < f.stop_sweep[0].step63_s < 2.0
    assert math.isfinite(f.land_to_disarm_s)


@pytest.mark.long
def test_compare_flies_its_step_on_px4_sih(tmp_path):
    """The real firmware: before the fix the step never reached 0.63 m/s (PX4 stayed in AUTO.LOITER)."""
    from neo_flight.app.commands.sitl_compare import measure

    need_px4()
    sitl = Px4Sitl(tmp_path, instance=7)
    try:
        sitl.start()
        f = measure(sitl.url, autopilot="px4", wall_limit_s=90.0, stop_speeds=(),
                    link_factory=lambda url, **kw: MavlinkLink(url, target_system=sitl.system_id, **kw))
    finally:
        sitl.stop()
    # Measured 1.02 s (2026-12-24): SIH's linear drag (SIH_KDV 1 N/(m/s), SIH_MASS 1 kg) against PX4's velocity
    # loop (MPC_XY_VEL_P_ACC 1.8) leaves 1.8/2.8 = 0.64 m/s before the integrator: 63 % is reached, slowly.
    assert 0.0 < f.step63_s < 3.0
    assert math.isfinite(f.stop_s) and math.isfinite(f.takeoff_s)


@pytest.mark.long
def test_the_px4_sih_airframe_against_the_firmware(tmp_path):
    """`MavlinkVehicle(autopilot="px4")` with the px4-sih airframe (PX4's velocity PID against SIH's drag, from the
    firmware's parameters) against a fresh SIH, both measured live by `sitl compare`: the step and the speed a
    step reaches match, and no simulated stop is much shorter than SIH's (the 2 m rule's side). SIH varies from boot
    to boot: its stop from 0.5 m/s took 1.16 s and 1.32 s on two boots, where the model takes 1.12 s."""
    from neo_flight.app.commands.sitl_compare import format_table, measure
    from sim_sitl.mavlink_vehicle import MavlinkVehicle
    from sim_sitl.vehicle_tuning import airframe

    need_px4()
    speeds = (0.5, 1.0, 1.4, 2.0)
    sitl = Px4Sitl(tmp_path, instance=6)
    try:
        sitl.start()
        real = measure(sitl.url, autopilot="px4", wall_limit_s=150.0, stop_speeds=speeds,
                       link_factory=lambda url, **kw: MavlinkLink(url, target_system=sitl.system_id, **kw))
    finally:
        sitl.stop()
    veh = MavlinkVehicle("tcpin:127.0.0.1:0", autopilot="px4", time_to_ready=2.0, **airframe("px4-sih"))
    veh.start()
    try:
        sim = measure(f"tcp:127.0.0.1:{veh.port}", autopilot="px4", wall_limit_s=150.0, stop_speeds=speeds)
    finally:
        veh.close()
    print(format_table({"PX4 SIH": real, "MavlinkVehicle px4-sih": sim}))
    assert abs(sim.step63_s - real.step63_s) <= 0.25 * real.step63_s
    for r, s in zip(real.stop_sweep, sim.stop_sweep):
        assert abs(s.speed_at_stop_mps - r.speed_at_stop_mps) <= 0.1 * r.speed_at_stop_mps, (r, s)
        assert s.stop_s >= 0.75 * r.stop_s, (r, s)
