"""Battery faults on an external ArduPilot SITL: the firmware's own battery simulation, so that its
failsafes and NeoFlight's meet as they would in flight.

What the real firmware does (ArduCopter SITL, measured on ../shared/sitl's build): the battery monitor
(BATT_MONITOR 4, voltage and current) reports the state of charge by counting the current drawn against
BATT_CAPACITY (3300 mAh), so a voltage sag does not change the percentage NeoFlight's supervisor reads;
the voltage (SIM_BATT_VOLTAGE, 12.6 V by default) feeds the firmware's low-voltage failsafe (BATT_LOW_VOLT
10.5 V, BATT_LOW_TIMER 10 s, action BATT_FS_LOW_ACT, 0 = warn only by default).

How a scenario maps onto it (a stated model, not a measurement):
* the pack is a 3S LiPo with a linear charge-voltage curve, V(p) = 10.5 V + 2.1 V * p / 100 (12.6 V full,
  10.5 V empty);
* `drone.battery_pct`: MAV_CMD_BATTERY_RESET sets the firmware's state of charge to it, and
  SIM_BATT_VOLTAGE to V(p);
* the firmware's low-voltage failsafe is armed at our reserve: BATT_LOW_VOLT = V(supervisor reserve) and
  BATT_FS_LOW_ACT = 1 (LAND), as a flight set-up would have it;
* `battery_sag` (a cold cell sagging under load): the voltage follows V(firmware's charge - sag so far),
  sent with PARAM_SET and verified by the PARAM_VALUE echo. The firmware's percentage does not sag; the
  link reports the sagging voltage, which the supervisor's voltage rule reads when `battery_cells` is set
  (issue 12; its 3.5 V a cell is V(0 %) here, so the firmware's failsafe at V(reserve) acts first).
"""
from __future__ import annotations

import logging
import math
from typing import Any

from neo_flight.errors import ScenarioError

__all__ = ["FirmwareBattery", "volts", "V_EMPTY", "V_FULL"]

log = logging.getLogger(__name__)

V_EMPTY, V_FULL = 10.5, 12.6
#: MAV_CMD_BATTERY_RESET (ArduPilot: param1 battery mask, param2 state of charge in %).
MAV_CMD_BATTERY_RESET = 42651
#: A new SIM_BATT_VOLTAGE is sent when it differs by more than this from the last one, V.
_STEP_V = 0.01


def volts(pct: float) -> float:
    """V(p) of the stated linear 3S model."""
    return V_EMPTY + (V_FULL - V_EMPTY) * min(100.0, max(0.0, pct)) / 100.0


class FirmwareBattery:
    """Drives one ArduPilot SITL's battery from the scenario (see the module docstring)."""

    def __init__(self, link: Any, start_pct: float, reserve_pct: float) -> None:
        self.link = link
        self.start_pct = float(start_pct)
        self.reserve_pct = float(reserve_pct)
        self.sag_pct = 0.0
        self._sent_v: float | None = None
        self.set_count = 0

    def start(self) -> None:
        """State of charge, voltage and the firmware's low-voltage failsafe, each verified."""
        self.link.command(MAV_CMD_BATTERY_RESET, 1, self.start_pct)
        for name, value in (("BATT_LOW_VOLT", volts(self.reserve_pct)), ("BATT_FS_LOW_ACT", 1.0),
                            ("SIM_BATT_VOLTAGE", volts(self.start_pct))):
            got = self.link.set_param(name, value)
            if got is None or not math.isclose(got, value, abs_tol=1e-3):
                raise ScenarioError(f"the autopilot did not take {name} = {value:.3f} (answered {got}): battery "
                                    "faults need ArduPilot SITL's parameters (SIM_BATT_VOLTAGE, BATT_*)")
        self._sent_v = volts(self.start_pct)
        log.info("firmware battery: %.0f %%, %.2f V, low-voltage failsafe LAND at %.2f V (reserve %.0f %%)",
                 self.start_pct, self._sent_v, volts(self.reserve_pct), self.reserve_pct)

    def sag(self, drop_pct: float) -> None:
        """`drop_pct` more percentage points of sag (the voltage follows at the next `service`)."""
        self.sag_pct += max(0.0, float(drop_pct))
        self.service()

    def service(self) -> None:
        """Keep SIM_BATT_VOLTAGE at V(firmware's charge - sag); non-blocking (the echo is checked by the link)."""
        if self._sent_v is None:
            return
        charge = self.link.telemetry().battery
        if not math.isfinite(charge):
            return
        v = volts(charge - self.sag_pct)
        if abs(v - self._sent_v) > _STEP_V:
            self.link.send_param("SIM_BATT_VOLTAGE", v)
            self._sent_v = v
            self.set_count += 1

    def report(self) -> dict:
        """What the firmware was given, for the run's metrics."""
        echoed = self.link.param("SIM_BATT_VOLTAGE")
        return {"start_pct": self.start_pct, "sag_pct": round(self.sag_pct, 2), "sim_batt_voltage_sent": self._sent_v,
                "sim_batt_voltage_echoed": None if echoed is None else round(echoed, 3), "voltage_updates": self.set_count,
                "low_volt_failsafe_v": round(volts(self.reserve_pct), 3)}
