"""What the simulated vehicle does with what it is sent: modes, arming, take-off, setpoints, stream rates.

Handlers of `MavlinkVehicle` (its state lives on the vehicle; see mavlink_vehicle's docstring for the
ArduCopter and PX4 flavours). Mode numbers come from the vehicle's own tables (vehicle_modes).
"""
from __future__ import annotations

import logging
import math
from typing import Any

from sim_sitl.mavlink_vehicle_telemetry import DEFAULT_RATES
from sim_sitl.vehicle_modes import mavlink, mode_name

__all__ = ["VehicleCommands"]

log = logging.getLogger("sim_sitl.mavlink_vehicle")


class VehicleCommands:
    """MAVLink command and setpoint handlers of `MavlinkVehicle`."""

    def _on_HEARTBEAT(self, msg: Any) -> None:
        if msg.get_srcSystem() == self.gcs_sysid:
            self._gcs_last = self._t
            if self._gcs_failsafe:
                self._gcs_failsafe = False
                self._text("GCS Failsafe Cleared", mavlink.MAV_SEVERITY_INFO)

    def _on_SET_MODE(self, msg: Any) -> None:
        if msg.target_system not in (0, self.system_id):
            self.stats.not_for_us += 1
            return
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._request_mode(int(msg.custom_mode))  # SET_MODE gets no COMMAND_ACK

    def _on_COMMAND_LONG(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        cmd = msg.command
        name = mavlink.enums["MAV_CMD"][cmd].name if cmd in mavlink.enums["MAV_CMD"] else str(cmd)
        self.stats.commands[name] = self.stats.commands.get(name, 0) + 1
        R = mavlink
        if cmd == R.MAV_CMD_DO_SET_MODE:
            number = int(msg.param2)
            if self.autopilot == "px4":  # PX4: param2 main mode, param3 sub mode
                number = (int(msg.param2) & 0xFF) << 16 | (int(msg.param3) & 0xFF) << 24
            ok = self._request_mode(number) if int(msg.param1) & 1 else False
            self._ack(msg, R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_FAILED)
        elif cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(msg, self._arm_disarm(msg.param1 >= 0.5, force=abs(msg.param2 - 21196) < 0.5))
        elif cmd == R.MAV_CMD_NAV_TAKEOFF:
            self._ack(msg, self._takeoff(msg.param7))
        elif cmd == R.MAV_CMD_NAV_LAND:
            self._enter_mode(self._roles["land"], reason="command")
            self._ack(msg, R.MAV_RESULT_ACCEPTED)
        elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self._enter_mode(self._roles["rtl"], reason="command")
            self._ack(msg, R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_FAILED)
        elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, self._set_interval(int(msg.param1), msg.param2))
        elif cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     R.MAV_CMD_GET_HOME_POSITION, R.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            self._request_message(msg)  # acknowledges, then sends (mavlink_vehicle_gcs)
        else:
            self._ack(msg, R.MAV_RESULT_UNSUPPORTED)

    def _on_REQUEST_DATA_STREAM(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for name in self._rates:
            self._rates[name] = rate
            self._next_due.pop(name, None)

    def _on_SET_POSITION_TARGET_LOCAL_NED(self, msg: Any) -> None:
        if not self._for_us(msg):
            return
        if self.autopilot == "px4" and not self._px4_setpoint_ok(msg):
            return
        if self.mode != self._roles["velocity"] or not self.model.state.armed:
            self.stats.ignored_setpoints += 1  # ArduCopter ignores targets outside GUIDED
            return
        mask, frame = msg.type_mask, msg.coordinate_frame
        pos_used = (mask & 0x7) != 0x7
        vel_used = (mask & 0x38) != 0x38
        yaw_used, rate_used = not mask & 0x400, not mask & 0x800
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
                         mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED) or not (pos_used or vel_used):
            self.stats.ignored_setpoints += 1
            return
        st = self.model.state
        body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
        c, s = math.cos(st.yaw), math.sin(st.yaw)

        def to_ned(x: float, y: float) -> tuple[float, float]:
            return (c * x - s * y, s * x + c * y) if body else (x, y)

        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate)
        if not all(math.isfinite(v) for v in vals):
            self.stats.ignored_setpoints += 1
            return
        self.stats.setpoints += 1
        yaw_rate = msg.yaw_rate if rate_used else 0.0
        self._yaw_target = (st.yaw + msg.yaw if body else msg.yaw) if yaw_used else None
        if pos_used:
            dn, de = to_ned(msg.x, msg.y)
            if frame == mavlink.MAV_FRAME_LOCAL_NED:
                n, e, d = dn, de, msg.z
            else:  # offsets from where the vehicle is
                n, e, d = st.position[0] + dn, st.position[1] + de, st.position[2] + msg.z
            self._velocity_ned = None
            self._last_setpoint_t = None  # position targets do not time out
            self.model.set_position_target(n, e, d, self._yaw_target)
            return
        vn, ve = to_ned(msg.vx, msg.vy)
        if self.autopilot == "ardupilot" and not yaw_used and not rate_used and math.hypot(vn, ve) > 0.3:
            self._yaw_target = math.atan2(ve, vn)  # ArduCopter faces the direction of travel
        self._velocity_ned = (vn, ve, msg.vz, yaw_rate)
        self._last_setpoint_t = self._t

    # ------------------------------------------------------------------ behaviour
    def _request_mode(self, number: int) -> bool:
        names = [n for n, v in self._modes.items() if v == number]
        if not names:
            self._text(f"Mode change to {mode_name(self.autopilot, number)} failed: unsupported")
            return False
        return self._enter_mode(names[0], reason="GCS")

    def _enter_mode(self, name: str, reason: str) -> bool:
        if name not in self._modes:
            self._text(f"Mode change to {name} failed: unsupported")
            return False
        if name in self._needs_position and not self.ready and not self._booting():
            self._text(f"Mode change to {name} failed: requires position")
            return False
        if self.custom_mode != self._modes[name]:
            self.mode_history.append((self._t, name))
        self.custom_mode = self._modes[name]
        self._offboard_since = self._t if name == "OFFBOARD" else None
        self._posctl_ne = None
        self._velocity_ned = None
        self._last_setpoint_t = None
        self._yaw_target = None
        self._rtl_landing = False
        st = self.model.state
        if name in ("LAND", "AUTO.LAND"):
            self.model.land()
        elif name in ("GUIDED", "LOITER", "BRAKE", "STABILIZE", "OFFBOARD", "AUTO.LOITER"):
            self.model.hold()
        elif name == "POSCTL":
            self.model.hold()
            self._posctl_ne = (st.position[0], st.position[1])
        elif name == "AUTO.TAKEOFF":
            if st.armed and st.on_ground:
                self.model.takeoff(self.px4_takeoff_alt_m)
            else:
                self.model.hold()
        elif name in ("RTL", "AUTO.RTL"):
            alt = max(st.altitude, self.rtl_alt_m)
            self.model.set_position_target(self.model.home[0], self.model.home[1], self.model.home[2] - alt)
        log.info("vehicle mode %s (%s)", name, reason)
        return True

    def _arm_disarm(self, arm: bool, force: bool = False) -> int:
        st = self.model.state
        if not arm:
            if not st.landed and not force:
                self._text("Disarm: not landed")
                return mavlink.MAV_RESULT_FAILED
            self.model.disarm()
            return mavlink.MAV_RESULT_ACCEPTED
        if st.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if self.autopilot == "px4":
            return self._px4_arm()
        if not self.ready:
            self._text("PreArm: Need Position Estimate")
            return mavlink.MAV_RESULT_FAILED
        if self.mode not in ("GUIDED", "LOITER"):
            self._text("Arm: Mode not armable")
            return mavlink.MAV_RESULT_FAILED
        self.model.arm()
        self._armed_idle_since = self._t
        self._text("Arming motors", mavlink.MAV_SEVERITY_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def _takeoff(self, alt: float) -> int:
        if self.autopilot == "px4":
            return self._px4_takeoff(alt)
        st = self.model.state
        if self.mode != "GUIDED" or not st.armed:
            self._text("Takeoff: needs GUIDED and armed")
            return mavlink.MAV_RESULT_FAILED
        if not math.isfinite(alt) or alt <= 0 or not st.on_ground:
            return mavlink.MAV_RESULT_FAILED
        self.model.takeoff(alt)
        self._velocity_ned = None
        self._last_setpoint_t = None
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        if name not in self._rates:
            return mavlink.MAV_RESULT_UNSUPPORTED if name != "HEARTBEAT" else mavlink.MAV_RESULT_ACCEPTED
        if interval_us < 0:
            self._rates[name] = 0.0
        elif interval_us == 0:
            self._rates[name] = DEFAULT_RATES[name]
        else:
            self._rates[name] = 1e6 / interval_us
        self._next_due.pop(name, None)
        return mavlink.MAV_RESULT_ACCEPTED
