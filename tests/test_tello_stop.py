"""S_stop (controllers/envelope.py) against the Tello emulator, flown through TelloLink over real loopback UDP.

The Tello SDK 2.0 guide documents the speed range (`speed x`, 10-100 cm/s; the `rc` sticks span -100..100,
which TelloLink scales to that 1 m/s ceiling) and `stop` ("hovers in the air"), but no velocity time
constant or braking limit. The emulator's airframe (`TELLO_PARAMS`: velocity_tau_s 0.3 s, max_accel_h
4 m/s^2) is therefore a stated assumption of the emulator, not an SDK figure. So this test checks two things:

1. the envelope's model form: from the emulator's own airframe figures, S_stop(v) predicts the stop measured
   through the link, within one stream period of transport (v * period) and 15 %;
2. the configured default airframe (vehicle.velocity_tau_s 0.83 s, vehicle.max_decel_mps2 1.2 m/s^2, from the
   real ArduCopter firmware) is on the safe side for the Tello: its S_stop is at least the measured stop.
"""
from __future__ import annotations

import math
import time

import pytest

from controllers.envelope import stop_distance
from neo_flight.config_timing import VehicleConfig
from neo_flight.types import VelocityCommand
from sitl_rig import TELLO_FAST as FAST, tello_on_loopback, wait

#: FAST (tests/sitl_rig.py): quicker take-offs for the test; the horizontal response is the emulator's own.
#: Full forward stick: TelloLink's rc scale maps it to the SDK's 1 m/s ceiling.
FULL_SPEED_MPS = 1.0


def _forward(veh: TelloVehicle) -> tuple[float, float]:
    """(forward position, forward speed) of the emulator's truth, along its heading."""
    st = veh.state
    c, s = math.cos(st.yaw), math.sin(st.yaw)
    return st.position[0] * c + st.position[1] * s, st.velocity[0] * c + st.velocity[1] * s


@pytest.fixture
def flying():
    veh, link = tello_on_loopback(evidence_s=1.0)
    try:
        link.connect(timeout=5)
        link.arm()
        link.takeoff(1.0)
        yield veh, link
    finally:
        link.close()
        veh.close()


def test_stop_from_the_tello_ceiling_matches_the_envelope_model(flying):
    veh, link = flying
    # Full stick until the speed has settled (5 time constants).
    end = time.monotonic() + 5 * FAST.velocity_tau_s + 0.5
    while time.monotonic() < end:
        link.send_velocity(VelocityCommand(FULL_SPEED_MPS, 0.0, 0.0, 0.0))
        time.sleep(0.02)
    x0, v0 = _forward(veh)
    assert v0 == pytest.approx(FULL_SPEED_MPS, abs=0.05)
    # The zero setpoint, handed to the link as the mission would; the stop is measured from here.
    for _ in range(3):
        link.send_velocity(VelocityCommand.zero())
    assert wait(lambda: abs(_forward(veh)[1]) < 0.01, timeout=3.0, period=0.01)
    stop_m = _forward(veh)[0] - x0

    model_m = stop_distance(v0, FAST.velocity_tau_s, FAST.max_accel_h)
    transport_m = v0 * link.stream_period
    assert 0.85 * model_m <= stop_m <= model_m + transport_m + 0.15 * model_m, (stop_m, model_m)

    default = VehicleConfig()
    assert stop_distance(v0, default.velocity_tau_s, default.max_decel_mps2) >= stop_m, (
        f"the default airframe's S_stop({v0:.2f}) under-states the Tello's measured {stop_m:.2f} m stop")
