"""`neo-flight sitl compare` on the real ArduCopter firmware and on the simulated vehicle tuned to it.

Both are measured live, on their own clocks (the firmware at speedup 5: its physics run on its clock, so
the figures do not depend on the speedup), and the tuned vehicle's dynamics rows must be within 20 % of
the firmware's, the stop sweep's rows included. The stopping envelope's S_stop model (the flight config's
`vehicle` defaults) must bound the firmware's measured stop at every speed of the sweep.
Full-length (about two minutes): long.
"""
from __future__ import annotations

import math

import pytest

from controllers.envelope import stop_distance
from neo_flight.app.commands.sitl_compare import format_table, measure
from neo_flight.config_timing import VehicleConfig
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
    assert [p.speed_mps for p in firmware.stop_sweep] == [p.speed_mps for p in simulated.stop_sweep]
    cfg = VehicleConfig()
    for real, sim in zip(firmware.stop_sweep, simulated.stop_sweep):
        for key in ("step63_s", "stop_s", "distance_m"):
            a, b = getattr(real, key), getattr(sim, key)
            assert abs(b - a) <= 0.2 * a, f"{key} from {real.speed_mps} m/s: simulated {b:.2f}, firmware {a:.2f}"
        model = stop_distance(real.speed_at_stop_mps, cfg.velocity_tau_s, cfg.max_decel_mps2)
        assert model >= real.distance_m, (f"S_stop model {model:.2f} m is shorter than the firmware's stop from "
                                          f"{real.speed_at_stop_mps:.2f} m/s, {real.distance_m:.2f} m")


def test_the_table_and_json_carry_the_stop_sweep():
    from neo_flight.app.commands.sitl_compare import Figures, StopFigure, to_json
    import json

    a = Figures(step63_s=0.8, stop_sweep=[StopFigure(0.5, 0.68, 0.49, 0.82, 0.31), StopFigure(2.0, 0.9, 2.0, 1.8, 1.79)])
    b = Figures(stop_sweep=[StopFigure(2.0, distance_m=1.9)])
    table = format_table({"firmware": a, "sim": b})
    assert "| stop from 0.5 m/s, distance, m | 0.31 | -- |" in table
    assert "| stop from 2 m/s, distance, m | 1.79 | 1.90 |" in table
    assert "| step to 2 m/s, time to 63 %, s | 0.90 | -- |" in table
    data = json.loads(to_json(a))
    assert data["stop_sweep"][1] == {"speed_mps": 2.0, "step63_s": 0.9, "speed_at_stop_mps": 2.0, "stop_s": 1.8,
                                     "distance_m": 1.79}
    assert data["first_position_s"] is None


@pytest.mark.parametrize("bad", ["abc", "0", "1,-1", "9"])
def test_bad_stop_speeds_are_refused_before_connecting(bad, capsys):
    from neo_flight.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["sitl", "compare", "tcp:127.0.0.1:9", "--stop-speeds", bad])
    assert exc.value.code == 2
    assert "speeds" in capsys.readouterr().err
    with pytest.raises(ValueError, match="stop sweep speeds"):
        measure("tcp:127.0.0.1:9", stop_speeds=(float(bad),) if bad.replace(".", "").isdigit() else (-1.0,))
