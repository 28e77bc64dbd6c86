"""`neo-flight sitl compare` on the real ArduCopter firmware and on the simulated vehicle tuned to it.

Both are measured live, on their own clocks (the firmware at speedup 5: its physics run on its clock, so
the figures do not depend on the speedup), and the tuned vehicle's dynamics rows must be within 20 % of
the firmware's. Full-length (about a minute): long.
"""
from __future__ import annotations

import math

import pytest

from neo_flight.app.commands.sitl_compare import format_table, measure
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from sim_sitl.vehicle_tuning import ARDUCOPTER_LAND_DISARM_S, ARDUCOPTER_SITL_PARAMS
from sitl_rig import ArduCopterSitl, need_arducopter

DYNAMICS_ROWS = ("takeoff_s", "step63_s", "stop_s", "stop_distance_m", "guided_timeout_s", "land_to_disarm_s")


@pytest.mark.long
def test_tuned_vehicle_within_20_percent_of_the_firmware(tmp_path):
    need_arducopter()
    sitl = ArduCopterSitl(tmp_path / "fw", speedup=5.0)
    try:
        sitl.start()
        firmware = measure(sitl.url(0))
    finally:
        sitl.stop()
    veh = MavlinkVehicle("tcpin:127.0.0.1:0", params=ARDUCOPTER_SITL_PARAMS, land_disarm_s=ARDUCOPTER_LAND_DISARM_S,
                         time_to_ready=2.0)
    veh.start()
    try:
        simulated = measure(f"tcp:127.0.0.1:{veh.port}")
    finally:
        veh.close()
    print(format_table({"real ArduCopter (speedup 5)": firmware, "MavlinkVehicle (arducopter)": simulated}))
    for key in DYNAMICS_ROWS:
        real, sim = getattr(firmware, key), getattr(simulated, key)
        assert math.isfinite(real) and math.isfinite(sim)
        assert abs(sim - real) <= 0.2 * real, f"{key}: simulated {sim:.2f} against the firmware's {real:.2f}"
