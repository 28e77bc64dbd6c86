"""The simulated vehicle's firmware-like boot, flown by the link as the real ArduCopter firmware is
(tests/test_sitl_arducopter.py): no position before the EKF origin, the boot-end mode reset, PreArm refusals."""
from __future__ import annotations

import math

from drivers.mavlink import MavlinkLink
from neo_flight.types import SimClock
from sim_sitl.mavlink_vehicle import MavlinkVehicle


def test_firmware_like_boot_is_one_option_away():
    clock = SimClock()
    veh = MavlinkVehicle("udpin:127.0.0.1:0", firmware_boot=True, time_to_ready=4.0, boot_end_s=1.0,
                         heartbeat_hz=5.0)

    def idle(dt: float) -> None:
        veh.step(dt)
        clock.advance(dt)

    link = MavlinkLink(f"udpout:127.0.0.1:{veh.port}", clock=clock, lockstep=True, idle=idle, startup_grace=3.0,
                       command_timeout=0.3, mode_timeout=2.0, arm_retry_interval=0.2)
    try:
        link.connect(timeout=3.0)
        link._wait_until(lambda: False, 0.5)
        tel = link.telemetry()
        assert math.isnan(tel.position[0]) and math.isnan(tel.altitude), "no position before the origin"
        link.arm(timeout=10.0)
        assert link.telemetry().armed and veh.t >= 4.0
        assert link.stats.mode_reasks >= 1, "GUIDED asked again after the boot-end reset to STABILIZE"
        assert [m for _, m in veh.mode_history][:3] == ["STABILIZE", "GUIDED", "STABILIZE"]
        assert any(t.startswith("PreArm:") for t in veh.status_texts)
        assert math.isfinite(link.telemetry().position[0])
    finally:
        link.close()
        veh.close()


def test_default_boot_stays_short():
    veh = MavlinkVehicle("udpin:127.0.0.1:0")
    try:
        assert not veh.firmware_boot and veh.time_to_ready == 2.0
    finally:
        veh.close()
