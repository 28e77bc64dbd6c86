"""The ArduCopter flavour's behaviour over time: guided timeout, RTL landing, GCS failsafe, auto-disarm.

Of `MavlinkVehicle` (its state lives on the vehicle); the PX4 flavour's is in mavlink_vehicle_px4.
"""
from __future__ import annotations

import math

from sim_sitl.vehicle_modes import mavlink

__all__ = ["ArduCopterBehaviour"]


class ArduCopterBehaviour:
    """ArduCopter-only behaviour of `MavlinkVehicle`, run once per step before the dynamics."""

    def _behave(self) -> None:
        if self.autopilot == "px4":
            self._behave_px4()
            return
        st = self.model.state
        mode = self.mode
        # Guided timeout: a velocity target older than guided_timeout is dropped and the vehicle stops.
        if mode == "GUIDED" and self._velocity_ned is not None:
            if self._last_setpoint_t is not None and self._t - self._last_setpoint_t > self.guided_timeout:
                self._velocity_ned = None
                self.model.set_velocity_ned(0.0, 0.0, 0.0, 0.0)  # ArduCopter stops where it is
            else:
                vn, ve, vd, yr = self._velocity_ned
                if self._yaw_target is not None:
                    err = (self._yaw_target - st.yaw + math.pi) % (2 * math.pi) - math.pi
                    yr = 2.0 * err
                self.model.set_velocity_ned(vn, ve, vd, yr)
        if mode == "RTL" and not self._rtl_landing and st.armed:
            if math.hypot(st.position[0] - self.model.home[0], st.position[1] - self.model.home[1]) < 0.5:
                self._rtl_landing = True
                self.model.land()
        # GCS failsafe: armed only once a ground station was heard (as ArduCopter).
        if (self.fs_gcs_enable and st.armed and self._gcs_last is not None and not self._gcs_failsafe
                and self._t - self._gcs_last > self.gcs_timeout):
            self._gcs_failsafe = True
            self._text("GCS Failsafe", mavlink.MAV_SEVERITY_CRITICAL)
            if st.landed:
                self.model.disarm()
            elif not self._enter_mode(self.fs_gcs_action, reason="GCS failsafe"):
                self._enter_mode("LAND", reason="GCS failsafe")  # RTL needs a position; LAND does not
        # Disarm after landing, and after sitting armed on the ground (ArduCopter's DISARM_DELAY).
        if st.armed and st.landed and st.control == "idle":
            if mode in ("LAND", "RTL") and (st.touchdown_speed > 0 or self._rtl_landing or mode == "LAND"):
                if self._armed_idle_since is not None and self._t - self._armed_idle_since > self.land_disarm_s:
                    self.model.disarm()
                    self._text("Disarming motors", mavlink.MAV_SEVERITY_INFO)
            elif self.disarm_delay > 0 and self._armed_idle_since is not None \
                    and self._t - self._armed_idle_since > self.disarm_delay:
                self.model.disarm()
                self._text("Disarming motors (auto disarm)", mavlink.MAV_SEVERITY_INFO)
        if st.armed and not st.on_ground:
            self._armed_idle_since = None
        elif st.armed and self._armed_idle_since is None:
            self._armed_idle_since = self._t
