"""The simulated vehicle's telemetry: what it streams and at which rates (MAVLink common messages)."""
from __future__ import annotations

import math

from sim_sitl.firmware_battery import V_FULL, volts
from sim_sitl.vehicle_modes import mavlink

#: Default telemetry rates before anybody asks, Hz (ArduPilot's SRx defaults are a few Hz).
DEFAULT_RATES = {
    "ATTITUDE": 4.0, "LOCAL_POSITION_NED": 4.0, "GLOBAL_POSITION_INT": 4.0, "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
}
#: Fully charged pack voltage at SIM_BATT_VOLTAGE's default, V: 12.6 V, ArduPilot SITL's default, a 3S pack at
#: 4.2 V a cell. The pack is the 3S model of sim_sitl/firmware_battery.py (one model for both vehicles).
FULL_PACK_V = V_FULL
#: Cells of that pack: BATTERY_STATUS reports each (ArduPilot's form when the monitor measures cells).
PACK_CELLS = 3
#: SYS_STATUS sensors the simulated vehicle has and uses (MAV_SYS_STATUS_SENSOR), as ArduCopter reports them.
_SENSORS = sum(getattr(mavlink, "MAV_SYS_STATUS_" + name) for name in ("SENSOR_3D_GYRO", "SENSOR_3D_ACCEL", "SENSOR_3D_MAG", "SENSOR_ABSOLUTE_PRESSURE", "SENSOR_GPS",
              "SENSOR_ANGULAR_RATE_CONTROL", "SENSOR_ATTITUDE_STABILIZATION", "SENSOR_YAW_POSITION",
              "SENSOR_Z_ALTITUDE_CONTROL", "SENSOR_XY_POSITION_CONTROL", "SENSOR_MOTOR_OUTPUTS", "AHRS",
              "SENSOR_BATTERY", "PREARM_CHECK"))  # distinct bits: the sum is their OR
#: WGS-84 equatorial radius, m (flat-earth conversion of NED offsets to latitude/longitude).
_EARTH_R = 6378137.0


class VehicleTelemetry:
    """Telemetry senders of `MavlinkVehicle` (its state lives on the vehicle)."""

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self) -> None:
        if self._t >= self._next_hb:
            self._next_hb = self._t + self.heartbeat_period
            st = self.model.state
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
            autopilot = mavlink.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            self._send("heartbeat_send", mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, status)
        for name, rate in self._rates.items():
            if rate <= 0:
                continue
            due = self._next_due.get(name, self._t)
            if self._t + 1e-9 >= due:
                self._next_due[name] = max(due + 1.0 / rate, self._t)
                if name == "LOCAL_POSITION_NED" and not self.ready:
                    continue  # no EKF origin yet
                if name == "GLOBAL_POSITION_INT" and not self._position_known():
                    continue  # the firmware-like boot: no position at all before the origin
                getattr(self, "_send_" + name.lower())()

    def _ms(self) -> int:
        return int(self._t * 1000) & 0xFFFFFFFF

    def _send_attitude(self) -> None:
        st = self.model.state
        self._send("attitude_send", self._ms(), st.roll, st.pitch, st.yaw, 0.0, 0.0, st.yaw_rate)

    def _send_local_position_ned(self) -> None:
        st = self.model.state
        p, v = st.position, st.velocity
        h = self.model.home
        self._send("local_position_ned_send", self._ms(), p[0] - h[0], p[1] - h[1], p[2] - h[2], v[0], v[1], v[2])

    def _send_global_position_int(self) -> None:
        st = self.model.state
        p, v = st.position, st.velocity
        lat = self.home_lat + math.degrees(p[0] / _EARTH_R)
        lon = self.home_lon + math.degrees(p[1] / (_EARTH_R * math.cos(math.radians(self.home_lat))))
        hdg = int(math.degrees(st.yaw) % 360 * 100)
        self._send("global_position_int_send", self._ms(), int(lat * 1e7), int(lon * 1e7),
                   int((self.home_alt_m + st.altitude) * 1000), int(st.altitude * 1000),
                   int(v[0] * 100), int(v[1] * 100), int(v[2] * 100), hdg)

    def _battery(self) -> tuple[int, int]:
        """(percent, pack mV): the 3S model V(p) = 10.5 V + 2.1 V * p / 100 of firmware_battery.py, scaled to
        SIM_BATT_VOLTAGE (the full-charge voltage here). This vehicle's monitor reads the charge from the voltage,
        so a `battery_sag` (dynamics.sag_battery, a cold pack under load) lowers the percentage and the voltage
        together; the firmware's current-counting monitor sees a sag only in the voltage (firmware_battery.py)."""
        pct = self.model.state.battery_pct
        full = self.sim_batt_voltage / FULL_PACK_V  # 1.0 at the default
        mv = int(round(volts(pct) * full * 1000))
        return int(round(pct)), max(1, min(mv, 65534))  # 0 and UINT16_MAX would read "no battery" / "not sent"

    def _send_sys_status(self) -> None:
        pct, mv = self._battery()
        # the prearm bit is healthy once armable; the geofence bit healthy = not breached (no fence is present)
        health = _SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE | (mavlink.MAV_SYS_STATUS_PREARM_CHECK if self.ready else 0)
        self._send("sys_status_send", _SENSORS, _SENSORS, health, 0, mv, 1000 if self.model.state.armed else 50,
                   pct, 0, 0, 0, 0, 0, 0)

    def _send_battery_status(self) -> None:
        pct, mv = self._battery()
        cells = [mv // PACK_CELLS] * PACK_CELLS + [65535] * (10 - PACK_CELLS)
        self._send("battery_status_send", 0, 0, 0, 32767, cells, -1, -1, -1, pct)

    def _send_extended_sys_state(self) -> None:
        st = self.model.state
        if st.landed:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif st.control == "takeoff":
            landed = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif st.control == "land":
            landed = mavlink.MAV_LANDED_STATE_LANDING
        else:
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
        self._send("extended_sys_state_send", 0, landed)
