"""A simulated multicopter speaking MAVLink 2 on a UDP or TCP port: ArduCopter-like (GUIDED) by default,
PX4-like (OFFBOARD) with `autopilot="px4"`.

PX4 flavour (as seen on v1.16 SITL): HEARTBEAT autopilot MAV_AUTOPILOT_PX4 with custom_mode
main << 16 | sub << 24; OFFBOARD is accepted without a setpoint stream but arming in it is refused until
`offboard_arm_stream_s` of >= 2 Hz setpoints have flowed; velocity in LOCAL_NED and BODY_NED only;
setpoints stopping for `offboard_loss_timeout` in OFFBOARD fail safe to Position, which with no RC sticks
holds position while descending; NAV_TAKEOFF param7 is AMSL (NaN: `px4_takeoff_alt_m`); auto-disarm after
landing. PX4's data-link-loss action (NAV_DLL_ACT) defaults to off, so no GCS failsafe in that flavour.

Lockstep: call `step(dt)` (reads every waiting packet, steps the dynamics, sends what is due).
Real time: `start()` runs the same step from a thread at `rate_hz`. Times inside (time-to-ready,
guided timeout, GCS failsafe) are simulated seconds, counted by `step`, and every one is a parameter.
"""
from __future__ import annotations

import logging
import math
import random
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from sim_sitl.vehicle_modes import ARDUCOPTER_MODES, PX4_MODES, mavlink, mavutil, mode_name, px4_canon  # noqa: E402
from sim_sitl.vehicle_modes import signing_key as signing_key_bytes  # noqa: E402
from neo_flight.errors import InvalidInputError, LinkError  # noqa: E402
from neo_flight.types import Clock, MonotonicClock  # noqa: E402
from sim_sitl.dynamics import MulticopterModel, VehicleParams  # noqa: E402
from sim_sitl.mavlink_vehicle_px4 import Px4Behaviour  # noqa: E402
from sim_sitl.mavlink_vehicle_telemetry import VehicleTelemetry  # noqa: E402
from sim_sitl.vehicle_boot import FirmwareBoot  # noqa: E402

__all__ = ["MavlinkVehicle", "VehicleStats", "SUPPORTED_MODES", "PX4_SUPPORTED_MODES"]

log = logging.getLogger(__name__)

#: Modes this vehicle implements (ArduCopter numbers).
SUPPORTED_MODES = {name: ARDUCOPTER_MODES[name] for name in ("STABILIZE", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")}
_NEEDS_POSITION = {"GUIDED", "LOITER", "RTL", "BRAKE"}
#: Modes the PX4 flavour implements (HEARTBEAT custom_mode, sim_sitl/vehicle_modes.py).
PX4_SUPPORTED_MODES = {name: PX4_MODES[name] for name in (
    "POSCTL", "OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.RTL")}
_PX4_NEEDS_POSITION = set(PX4_SUPPORTED_MODES)
#: What each role is called per flavour (the velocity mode, landing, return).
_ROLE_NAMES = {"ardupilot": {"velocity": "GUIDED", "land": "LAND", "rtl": "RTL"},
               "px4": {"velocity": "OFFBOARD", "land": "AUTO.LAND", "rtl": "AUTO.RTL"}}
#: Default telemetry rates before anybody asks, Hz (ArduPilot's SRx defaults are a few Hz).
_DEFAULT_RATES = {
    "ATTITUDE": 4.0, "LOCAL_POSITION_NED": 4.0, "GLOBAL_POSITION_INT": 4.0, "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
}


@dataclass
class VehicleStats:
    received: int = 0
    sent: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    not_for_us: int = 0
    setpoints: int = 0
    dropped_loss: int = 0
    ignored_setpoints: int = 0
    #: PX4 flavour: setpoints in a frame PX4 rejects (BODY_OFFSET_NED, ...).
    rejected_frame: int = 0
    dropped_blackout: int = 0
    commands: dict[str, int] = field(default_factory=dict)


class MavlinkVehicle(Px4Behaviour, VehicleTelemetry, FirmwareBoot):
    """ArduCopter-in-GUIDED look-alike over a real socket, with `MulticopterModel` dynamics."""

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:0",
        *,
        params: VehicleParams | None = None,
        time_to_ready: float = 2.0,
        firmware_boot: bool = False,
        boot_end_s: float = 2.0,
        guided_timeout: float = 3.0,
        gcs_timeout: float = 5.0,
        fs_gcs_enable: bool = True,
        gcs_sysid: int = 255,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: str | bytes | None = None,
        clock: Clock | None = None,
        realtime: bool = False,
        rate_hz: float = 50.0,
        home_lat: float = 47.397742,
        home_lon: float = 8.545594,
        home_alt_m: float = 488.0,
        rtl_alt_m: float = 10.0,
        disarm_delay: float = 10.0,
        land_disarm_s: float = 0.5,
        heartbeat_hz: float = 1.0,
        autopilot: str = "ardupilot",
        offboard_loss_timeout: float = 1.0,
        offboard_arm_stream_s: float = 1.0,
        px4_takeoff_alt_m: float = 2.5,
        position_descent_mps: float = 0.5,
    ) -> None:
        if not 1 <= system_id <= 255 or not 1 <= gcs_sysid <= 255:
            raise InvalidInputError(f"system ids must be in 1..255, got {system_id} and {gcs_sysid}")
        if autopilot not in ("ardupilot", "px4"):
            raise InvalidInputError(f"autopilot must be 'ardupilot' or 'px4', got {autopilot!r}")
        for pname, pval in (("offboard_loss_timeout", offboard_loss_timeout),
                            ("offboard_arm_stream_s", offboard_arm_stream_s),
                            ("px4_takeoff_alt_m", px4_takeoff_alt_m), ("position_descent_mps", position_descent_mps)):
            if not (isinstance(pval, (int, float)) and math.isfinite(pval) and pval >= 0):
                raise InvalidInputError(f"{pname} must be a non-negative number, got {pval!r}")
        self.autopilot = autopilot
        self._modes = PX4_SUPPORTED_MODES if autopilot == "px4" else SUPPORTED_MODES
        self._needs_position = _PX4_NEEDS_POSITION if autopilot == "px4" else _NEEDS_POSITION
        self._roles = _ROLE_NAMES[autopilot]
        self.offboard_loss_timeout = float(offboard_loss_timeout)
        self.offboard_arm_stream_s = float(offboard_arm_stream_s)
        self.px4_takeoff_alt_m = float(px4_takeoff_alt_m)
        self.position_descent_mps = float(position_descent_mps)
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.time_to_ready = float(time_to_ready)
        self.firmware_boot, self.boot_end_s, self._boot_reset_done = bool(firmware_boot), float(boot_end_s), False
        self.guided_timeout = float(guided_timeout)
        self.gcs_timeout = float(gcs_timeout)
        self.fs_gcs_enable = bool(fs_gcs_enable)
        self.gcs_sysid = int(gcs_sysid)
        self.home_lat, self.home_lon, self.home_alt_m = float(home_lat), float(home_lon), float(home_alt_m)
        self.rtl_alt_m = float(rtl_alt_m)
        self.disarm_delay = float(disarm_delay)
        self.land_disarm_s = float(land_disarm_s)
        self.rate_hz = float(rate_hz)
        self.heartbeat_period = 1.0 / float(heartbeat_hz)
        self.model = MulticopterModel(params)  # generic by default; ARDUCOPTER_SITL_PARAMS: the firmware's response
        self.stats = VehicleStats()
        self._clock = clock or MonotonicClock()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._t = 0.0
        # PX4 boots in Hold with no RC; ArduCopter in STABILIZE.
        initial = "AUTO.LOITER" if autopilot == "px4" else "STABILIZE"
        self.custom_mode = self._modes[initial]
        # PX4 setpoint stream bookkeeping: when the current >= 2 Hz stream began, when OFFBOARD was entered.
        self._stream_start_t: float | None = None
        self._offboard_since: float | None = None
        self._posctl_ne: tuple[float, float] | None = None
        self._was_airborne = False
        self._last_setpoint_t: float | None = None
        self._last_any_setpoint_t: float | None = None
        self._yaw_target: float | None = None
        self._velocity_ned: tuple[float, float, float, float] | None = None
        self._gcs_last: float | None = None
        self._gcs_failsafe = False
        self._armed_idle_since: float | None = None
        self._rtl_landing = False
        self._blackout_until = -math.inf
        self._loss: tuple[float, float, str, random.Random] | None = None
        self._rates: dict[str, float] = dict(_DEFAULT_RATES)
        self._next_due: dict[str, float] = {}
        self._next_hb = 0.0
        self.status_texts: list[str] = []
        self.mode_history: list[tuple[float, str]] = [(0.0, initial)]
        try:
            self._conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=component_id)
        except Exception as exc:  # pymavlink raises OSError/ValueError for bad strings or busy ports
            raise LinkError(f"simulated vehicle cannot open {url!r}: {exc}") from exc
        self._conn.robust_parsing = True
        self._conn.mav.robust_parsing = True
        if signing_key is not None:
            self._conn.setup_signing(signing_key_bytes(signing_key), sign_outgoing=True)
        self._conn.mav.set_send_callback(self._on_sent)
        if realtime:
            self.start()

    # ------------------------------------------------------------------ properties
    @property
    def port(self) -> int:
        """The local port (ephemeral when the url asked for port 0)."""
        sock = getattr(self._conn, "listen", None) or getattr(self._conn, "port", None)
        return int(sock.getsockname()[1])

    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    @property
    def t(self) -> float:
        return self._t

    @property
    def ready(self) -> bool:
        return self._t >= self.time_to_ready

    @property
    def state(self):  # -> VehicleState
        return self.model.state

    # ------------------------------------------------------------------ test hooks
    def set_mode(self, name: str) -> None:
        """Change mode as a pilot's mode switch would (no MAVLink involved)."""
        with self._lock:
            self._enter_mode(self._canon(name), reason="RC")

    def _canon(self, name: str) -> str:
        """Canonical mode name for this flavour (PX4 aliases such as HOLD or POSITION resolved)."""
        if self.autopilot == "px4":
            return px4_canon(name)
        return str(name).upper()

    @property
    def offboard_stream_ok(self) -> bool:
        """PX4: setpoints have flowed at >= 2 Hz for offboard_arm_stream_s and are still flowing."""
        return (self._stream_start_t is not None and self._last_any_setpoint_t is not None
                and self._t - self._last_any_setpoint_t <= 0.5
                and self._t - self._stream_start_t >= self.offboard_arm_stream_s)

    def inject_fault(self, kind: str, duration: float = 1.0, *, rate: float = 0.0,
                     direction: str = "both", seed: int = 0) -> None:
        """Faults: "blackout" drops every packet in and out for `duration` simulated seconds;
        "packet_loss" drops each datagram with probability `rate` (seeded) in `direction`."""
        with self._lock:
            if kind == "blackout":
                self._blackout_until = self._t + float(duration)
            elif kind == "packet_loss":
                if not 0.0 <= rate <= 1.0 or direction not in ("uplink", "downlink", "both"):
                    raise InvalidInputError(f"packet_loss needs rate in [0, 1] and a direction, got {rate}, {direction!r}")
                self._loss = (self._t + float(duration), float(rate), direction, random.Random(seed))
            else:
                raise InvalidInputError(f"unknown fault {kind!r}; known: blackout, packet_loss")

    def _lost(self, way: str) -> bool:
        """True when the packet-loss fault drops this datagram (way: uplink = to the vehicle)."""
        if self._loss is None:
            return False
        until, rate, direction, rng = self._loss
        if self._t >= until:
            self._loss = None
            return False
        return direction in (way, "both") and rng.random() < rate

    # ------------------------------------------------------------------ I/O
    def _on_sent(self, msg: Any) -> None:
        self.stats.sent += 1

    def _send(self, fn: str, *args: Any) -> None:
        if self._t < self._blackout_until or self._closed:
            return
        if self._lost("downlink"):
            self.stats.dropped_loss += 1
            return
        try:
            getattr(self._conn.mav, fn)(*args)
        except OSError as exc:  # the client went away: keep flying
            log.debug("vehicle send failed: %s", exc)

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self.status_texts.append(text)
        self._send("statustext_send", severity, text.encode()[:50])

    def _ack(self, msg: Any, result: int) -> None:
        self._send("command_ack_send", msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def _read(self) -> None:
        while True:
            try:
                msg = self._conn.recv_msg()
            except Exception as exc:  # noqa: BLE001 - garbage must never stop the vehicle
                self.stats.bad_data += 1
                log.debug("vehicle receive error: %s", exc)
                return
            if msg is None:
                return
            if self._t < self._blackout_until:
                self.stats.dropped_blackout += 1
                continue
            if self._lost("uplink"):
                self.stats.dropped_loss += 1
                continue
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")):
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
                continue
            self.stats.received += 1
            handler = getattr(self, "_on_" + mtype, None)
            if handler is not None:
                try:
                    handler(msg)
                except (AttributeError, TypeError, ValueError, InvalidInputError) as exc:
                    self.stats.bad_data += 1
                    log.debug("vehicle dropped malformed %s: %s", mtype, exc)

    def _for_us(self, msg: Any) -> bool:
        ts, tc = msg.target_system, getattr(msg, "target_component", 0)
        ok = ts in (0, self.system_id) and tc in (0, self.component_id)
        if not ok:
            self.stats.not_for_us += 1
        return ok

    # ------------------------------------------------------------------ handlers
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
            self._rates[name] = _DEFAULT_RATES[name]
        else:
            self._rates[name] = 1e6 / interval_us
        self._next_due.pop(name, None)
        return mavlink.MAV_RESULT_ACCEPTED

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
            else:
                self._enter_mode("LAND", reason="GCS failsafe")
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

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> None:
        """One lockstep tick: read packets, apply behaviour, step dynamics by dt, send due telemetry."""
        if dt < 0 or not math.isfinite(dt):
            raise InvalidInputError(f"dt must be a non-negative number, got {dt}")
        with self._lock:
            if self._closed:
                return
            self._read()
            self._boot_step()
            self._behave()
            self.model.step(dt)
            self._t += dt
            self._telemetry()

    def start(self) -> None:
        """Run `step` in real time from a background thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-vehicle", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        last = self._clock.now()
        self.step(0.0)
        while not self._stop.wait(period):
            now = self._clock.now()
            self.step(min(now - last, 0.5))  # a stalled thread must not teleport the vehicle
            last = now

    def serve_forever(self) -> None:
        """Run in real time on the calling thread until close() or KeyboardInterrupt."""
        self.start()
        try:
            while self._thread is not None and self._thread.is_alive():
                time.sleep(0.2)
        finally:
            self.close()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        with self._lock:
            if not self._closed:
                self._closed = True
                try:
                    self._conn.close()
                except OSError:
                    pass

    def __enter__(self) -> "MavlinkVehicle":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
