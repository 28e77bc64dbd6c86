"""The PX4 flavour of the simulated vehicle (v1.16 SITL behaviour; see mavlink_vehicle's docstring)."""
from __future__ import annotations

import math
from typing import Any

from sim_sitl.vehicle_modes import mavlink


class Px4Behaviour:
    """PX4-only handlers and behaviour of `MavlinkVehicle` (its state lives on the vehicle)."""

    def _px4_setpoint_ok(self, msg: Any) -> bool:
        """PX4: count a setpoint into the offboard stream (any mode) unless its frame is one PX4 rejects."""
        if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            self.stats.rejected_frame += 1
            self.stats.ignored_setpoints += 1
            return False
        last = self._last_any_setpoint_t
        if last is None or self._t - last > 0.5:  # slower than 2 Hz: the stream starts over
            self._stream_start_t = self._t
        self._last_any_setpoint_t = self._t
        return True


    def _px4_arm(self) -> int:
        """PX4's arming checks: position estimate, an armable mode, and in OFFBOARD a live setpoint stream."""
        if not self.ready:
            self._text("Arming denied: resolve system health failures")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode not in ("POSCTL", "AUTO.LOITER", "OFFBOARD", "AUTO.TAKEOFF"):
            self._text(f"Arming denied: not possible in {self.mode}")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode == "OFFBOARD" and not self.offboard_stream_ok:
            self._text("Arming denied: resolve system health failures")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self.model.arm()
        self._armed_idle_since = self._t
        self._was_airborne = False
        self._text("Armed by external command", mavlink.MAV_SEVERITY_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def _px4_takeoff(self, alt_amsl: float) -> int:
        """PX4: NAV_TAKEOFF param7 is AMSL (NaN: the default take-off altitude); switches to AUTO.TAKEOFF."""
        st = self.model.state
        if not st.armed:
            self._text("Takeoff denied: disarmed")
            return mavlink.MAV_RESULT_DENIED
        rel = self.px4_takeoff_alt_m if not math.isfinite(alt_amsl) else alt_amsl - self.home_alt_m
        if rel <= st.altitude + 0.1:
            self._text("Takeoff altitude below current altitude")
            return mavlink.MAV_RESULT_DENIED
        if not self._enter_mode("AUTO.TAKEOFF", reason="command"):
            return mavlink.MAV_RESULT_FAILED
        self.model.takeoff(rel)
        return mavlink.MAV_RESULT_ACCEPTED

    def _behave_px4(self) -> None:
        """PX4: offboard loss failsafe, Position mode without sticks, take-off/RTL progress, land disarm."""
        st = self.model.state
        mode = self.mode
        if mode == "OFFBOARD" and st.armed:
            since = self._last_any_setpoint_t if self._last_any_setpoint_t is not None else -math.inf
            since = max(since, self._offboard_since if self._offboard_since is not None else -math.inf)
            if self._t - since > self.offboard_loss_timeout:
                self._text("Failsafe activated: no offboard signal", mavlink.MAV_SEVERITY_CRITICAL)
                self._enter_mode("POSCTL", reason="offboard loss")
                mode = self.mode
            elif self._velocity_ned is not None:
                vn, ve, vd, yr = self._velocity_ned
                if self._yaw_target is not None:
                    yr = 2.0 * ((self._yaw_target - st.yaw + math.pi) % (2 * math.pi) - math.pi)
                self.model.set_velocity_ned(vn, ve, vd, yr)
        if mode == "POSCTL" and st.armed and not st.on_ground and self._posctl_ne is not None:
            # Position mode with centred (absent) sticks: PX4 holds horizontally and sinks; no RC -> descent.
            kp = self.model.params.position_gain
            n0, e0 = self._posctl_ne
            self.model.set_velocity_ned(kp * (n0 - st.position[0]), kp * (e0 - st.position[1]),
                                        self.position_descent_mps, 0.0)
        if mode == "AUTO.TAKEOFF" and st.armed and not st.on_ground and st.control == "hold":
            self._enter_mode("AUTO.LOITER", reason="takeoff complete")  # PX4 loiters after its take-off
        if mode == "AUTO.RTL" and not self._rtl_landing and st.armed:
            if math.hypot(st.position[0] - self.model.home[0], st.position[1] - self.model.home[1]) < 0.5:
                self._rtl_landing = True
                self.model.land()
        if st.armed and not st.on_ground:
            self._was_airborne = True
        # Land detector: disarm shortly after touchdown (COM_DISARM_LAND), or after sitting armed (COM_DISARM_PRFLT).
        if st.armed and st.landed:
            if self._armed_idle_since is None:
                self._armed_idle_since = self._t
            idle = self._t - self._armed_idle_since
            if self._was_airborne and idle > 0.5:
                self.model.disarm()
                self._text("Landing detected, disarmed", mavlink.MAV_SEVERITY_INFO)
            elif not self._was_airborne and self.disarm_delay > 0 and idle > self.disarm_delay:
                self.model.disarm()
                self._text("Disarmed: not taken off", mavlink.MAV_SEVERITY_INFO)
        elif st.armed:
            self._armed_idle_since = None

