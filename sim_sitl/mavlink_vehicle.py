"""A simulated ArduCopter-like multicopter speaking MAVLink 2 (GUIDED semantics) on a UDP or TCP port.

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
from drivers.mavlink import ARDUCOPTER_MODES, decode_mode, mavlink, mavutil, signing_key_bytes  # noqa: E402
from neo_flight.errors import InvalidInputError, LinkError  # noqa: E402
from neo_flight.types import Clock, MonotonicClock  # noqa: E402
from sim_sitl.dynamics import MulticopterModel, VehicleParams  # noqa: E402

__all__ = ["MavlinkVehicle", "VehicleStats", "SUPPORTED_MODES"]

log = logging.getLogger(__name__)

#: Modes this vehicle implements (ArduCopter numbers).
SUPPORTED_MODES = {name: ARDUCOPTER_MODES[name] for name in ("STABILIZE", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE")}
_NEEDS_POSITION = {"GUIDED", "LOITER", "RTL", "BRAKE"}
_EARTH_R = 6378137.0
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
    dropped_blackout: int = 0
    commands: dict[str, int] = field(default_factory=dict)


class MavlinkVehicle:
    """ArduCopter-in-GUIDED look-alike over a real socket, with `MulticopterModel` dynamics."""

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:0",
        *,
        params: VehicleParams | None = None,
        time_to_ready: float = 2.0,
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
        heartbeat_hz: float = 1.0,
    ) -> None:
        if not 1 <= system_id <= 255 or not 1 <= gcs_sysid <= 255:
            raise InvalidInputError(f"system ids must be in 1..255, got {system_id} and {gcs_sysid}")
        self.url = url
        self.system_id = system_id
        self.component_id = component_id
        self.time_to_ready = float(time_to_ready)
        self.guided_timeout = float(guided_timeout)
        self.gcs_timeout = float(gcs_timeout)
        self.fs_gcs_enable = bool(fs_gcs_enable)
        self.gcs_sysid = int(gcs_sysid)
        self.home_lat, self.home_lon, self.home_alt_m = float(home_lat), float(home_lon), float(home_alt_m)
        self.rtl_alt_m = float(rtl_alt_m)
        self.disarm_delay = float(disarm_delay)
        self.rate_hz = float(rate_hz)
        self.heartbeat_period = 1.0 / float(heartbeat_hz)
        self.model = MulticopterModel(params)
        self.stats = VehicleStats()
        self._clock = clock or MonotonicClock()
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._t = 0.0
        self.custom_mode = ARDUCOPTER_MODES["STABILIZE"]
        self._last_setpoint_t: float | None = None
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
        self.mode_history: list[tuple[float, str]] = [(0.0, "STABILIZE")]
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
        return decode_mode("ardupilot", self.custom_mode)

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
            self._enter_mode(name.upper(), reason="RC")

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
            ok = self._request_mode(int(msg.param2)) if int(msg.param1) & 1 else False
            self._ack(msg, R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_FAILED)
        elif cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            self._ack(msg, self._arm_disarm(msg.param1 >= 0.5, force=abs(msg.param2 - 21196) < 0.5))
        elif cmd == R.MAV_CMD_NAV_TAKEOFF:
            self._ack(msg, self._takeoff(msg.param7))
        elif cmd == R.MAV_CMD_NAV_LAND:
            self._enter_mode("LAND", reason="command")
            self._ack(msg, R.MAV_RESULT_ACCEPTED)
        elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(msg, R.MAV_RESULT_ACCEPTED if self._enter_mode("RTL", reason="command") else R.MAV_RESULT_FAILED)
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
        if self.mode != "GUIDED" or not self.model.state.armed:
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
        if not yaw_used and not rate_used and math.hypot(vn, ve) > 0.3:
            self._yaw_target = math.atan2(ve, vn)  # ArduCopter faces the direction of travel
        self._velocity_ned = (vn, ve, msg.vz, yaw_rate)
        self._last_setpoint_t = self._t

    # ------------------------------------------------------------------ behaviour
    def _request_mode(self, number: int) -> bool:
        names = [n for n, v in SUPPORTED_MODES.items() if v == number]
        if not names:
            self._text(f"Mode change to {decode_mode('ardupilot', number)} failed: unsupported")
            return False
        return self._enter_mode(names[0], reason="GCS")

    def _enter_mode(self, name: str, reason: str) -> bool:
        if name not in SUPPORTED_MODES:
            self._text(f"Mode change to {name} failed: unsupported")
            return False
        if name in _NEEDS_POSITION and not self.ready:
            self._text(f"Mode change to {name} failed: requires position")
            return False
        if self.custom_mode != SUPPORTED_MODES[name]:
            self.mode_history.append((self._t, name))
        self.custom_mode = SUPPORTED_MODES[name]
        self._velocity_ned = None
        self._last_setpoint_t = None
        self._yaw_target = None
        self._rtl_landing = False
        st = self.model.state
        if name == "LAND":
            self.model.land()
        elif name in ("GUIDED", "LOITER", "BRAKE", "STABILIZE"):
            self.model.hold()
        elif name == "RTL":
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
                if self._armed_idle_since is None or self._t - self._armed_idle_since > 0.5:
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

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self) -> None:
        if self._t >= self._next_hb:
            self._next_hb = self._t + self.heartbeat_period
            st = self.model.state
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
            self._send("heartbeat_send", mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                       base, self.custom_mode, status)
        for name, rate in self._rates.items():
            if rate <= 0:
                continue
            due = self._next_due.get(name, self._t)
            if self._t + 1e-9 >= due:
                self._next_due[name] = max(due + 1.0 / rate, self._t)
                if name == "LOCAL_POSITION_NED" and not self.ready:
                    continue  # no EKF origin yet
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
        pct = self.model.state.battery_pct
        return int(round(pct)), int((3.5 + 0.7 * pct / 100.0) * 4 * 1000)  # 4S pack voltage, mV

    def _send_sys_status(self) -> None:
        pct, mv = self._battery()
        self._send("sys_status_send", 0, 0, 0, 0, mv, 1000 if self.model.state.armed else 50, pct, 0, 0, 0, 0, 0, 0)

    def _send_battery_status(self) -> None:
        pct, mv = self._battery()
        cells = [mv // 4] * 4 + [65535] * 6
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

    # ------------------------------------------------------------------ stepping
    def step(self, dt: float) -> None:
        """One lockstep tick: read packets, apply behaviour, step dynamics by dt, send due telemetry."""
        if dt < 0 or not math.isfinite(dt):
            raise InvalidInputError(f"dt must be a non-negative number, got {dt}")
        with self._lock:
            if self._closed:
                return
            self._read()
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
