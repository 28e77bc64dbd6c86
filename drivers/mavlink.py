"""MAVLink 2 flight link (pymavlink) for ArduPilot (GUIDED) and PX4 (OFFBOARD).

Ids: the companion announces itself as MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID with
system id `system_id` (default 1, the vehicle's own, as a companion computer on the vehicle does) and
component 191 (MAV_COMP_ID_ONBOARD_COMPUTER). Never give it the ground station's system id (ArduPilot's
SYSID_MYGCS, 255 by default): ArduPilot's GCS failsafe watches heartbeats from that id, and a companion
sending them would mask the loss of the real ground station.

Threading: by default a background I/O thread reads every message, sends the 1 Hz heartbeat and runs the
setpoint streamer. With `lockstep=True` there is no thread: the caller pumps `service(now)` and blocking
calls pump it themselves, calling `idle(dt)` (e.g. advance a SimClock and step a simulated vehicle)
between polls, so a simulation drives link and vehicle deterministically.
"""
from __future__ import annotations

import hashlib
import logging
import math
import os
import select
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")  # must be set before pymavlink picks its dialect
from pymavlink import mavutil  # noqa: E402

from drivers.link import SEVERITIES  # noqa: E402
from neo_flight.config import LinkConfig  # noqa: E402
from neo_flight.errors import CommandRejected, InvalidInputError, LinkError, LinkTimeout, NotConnected  # noqa: E402
from neo_flight.types import Clock, MonotonicClock, SimClock, Telemetry, VelocityCommand  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink

__all__ = [
    "MavlinkLink",
    "LinkStats",
    "ARDUCOPTER_MODES",
    "PX4_MODES",
    "VELOCITY_TYPE_MASK",
    "POSITION_TYPE_MASK",
    "encode_mode",
    "decode_mode",
    "signing_key_bytes",
]

log = logging.getLogger(__name__)

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity + yaw rate, ignore position, accel, yaw.
VELOCITY_TYPE_MASK = 0x05C7
#: type_mask: use position only (ignore velocity, accel, yaw, yaw rate).
POSITION_TYPE_MASK = 0x0DF8

#: ArduCopter custom modes (HEARTBEAT custom_mode).
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16,
    "BRAKE": 17, "THROW": 18, "SMART_RTL": 21,
}
#: PX4 modes as (main_mode, sub_mode); custom_mode = main << 16 | sub << 24.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "AUTO.FOLLOW_TARGET": (4, 8), "AUTO.PRECLAND": (4, 9), "ACRO": (5, 0),
    "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
_PX4_ALIASES = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
                "POSITION": "POSCTL", "TAKEOFF": "AUTO.TAKEOFF", "MISSION": "AUTO.MISSION"}
#: What each role maps to per autopilot: the velocity mode, hold, land, return.
_ROLES = {
    "ardupilot": {"velocity": "GUIDED", "hold": "GUIDED", "land": "LAND", "rtl": "RTL", "takeoff": "GUIDED"},
    "px4": {"velocity": "OFFBOARD", "hold": "AUTO.LOITER", "land": "AUTO.LAND", "rtl": "AUTO.RTL",
            "takeoff": "AUTO.TAKEOFF"},
}
#: Modes the autopilot moves to by itself after one we asked for (not a pilot override).
_FOLLOW_UPS = {
    "AUTO.TAKEOFF": {"AUTO.LOITER"},
    "AUTO.RTL": {"AUTO.LAND", "AUTO.LOITER"},
    "AUTO.LAND": {"AUTO.LOITER"},
}
_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                 5: "IN_PROGRESS", 6: "CANCELLED"}
#: Telemetry messages requested by SET_MESSAGE_INTERVAL.
_STREAMED = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS",
             "EXTENDED_SYS_STATE")


def encode_mode(autopilot: str, name: str) -> tuple[str, int, int, int]:
    """(canonical name, DO_SET_MODE param2, param3, HEARTBEAT custom_mode) for a mode name."""
    key = str(name).strip().upper()
    if autopilot == "px4":
        key = _PX4_ALIASES.get(key, key)
        if key not in PX4_MODES:
            raise InvalidInputError(f"unknown PX4 mode {name!r}; known: {', '.join(sorted(PX4_MODES))}")
        main, sub = PX4_MODES[key]
        return key, main, sub, (main << 16) | (sub << 24)
    if key not in ARDUCOPTER_MODES:
        raise InvalidInputError(f"unknown ArduCopter mode {name!r}; known: {', '.join(ARDUCOPTER_MODES)}")
    num = ARDUCOPTER_MODES[key]
    return key, num, 0, num


def decode_mode(autopilot: str, custom_mode: int) -> str:
    """Mode name of a HEARTBEAT custom_mode."""
    if autopilot == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (m != 4 and s == 0)):
                return name
        return f"PX4_{main}_{sub}"
    for name, num in ARDUCOPTER_MODES.items():
        if num == custom_mode:
            return name
    return f"MODE_{custom_mode}"


def signing_key_bytes(key: str | bytes) -> bytes:
    """A 32-byte signing key: bytes as is, 64 hex digits decoded, else SHA-256 of a passphrase (as MAVProxy)."""
    if isinstance(key, (bytes, bytearray)):
        if len(key) != 32:
            raise InvalidInputError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        return bytes(key)
    text = str(key)
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise InvalidInputError("empty MAVLink signing key: give 64 hex digits or a passphrase")
    return hashlib.sha256(text.encode()).digest()


@dataclass
class LinkStats:
    """Counters of what the link survived and did."""

    received: int = 0
    sent: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    unknown_messages: int = 0
    foreign_packets: int = 0
    seq_gaps: int = 0
    lost_packets: int = 0
    command_retries: int = 0
    setpoints_sent: int = 0
    expired_commands: int = 0
    dropped_velocity: int = 0
    heartbeats_sent: int = 0
    mode_fallbacks: int = 0
    by_type: dict[str, int] = field(default_factory=dict)


class _Tlog:
    """Telemetry log: every message as an 8-byte big-endian usec timestamp + its raw bytes, flushed."""

    def __init__(self, path: str) -> None:
        try:
            self._f = open(path, "ab")
        except OSError as exc:
            raise LinkError(f"cannot open the telemetry log {path!r}: {exc}; check the folder exists") from exc
        self._lock = threading.Lock()

    def write(self, buf: bytes) -> None:
        usec = int(time.time() * 1e6)
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", usec) + bytes(buf))
            self._f.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()


class MavlinkLink:
    """A `FlightLink` over MAVLink 2 to one autopilot (ArduPilot GUIDED or PX4 OFFBOARD)."""

    def __init__(
        self,
        url: str,
        *,
        autopilot: str = "auto",
        system_id: int = 1,
        component_id: int = 191,
        target_system: int | None = None,
        heartbeat_timeout: float = 3.0,
        command_expiry: float = 0.5,
        stream_hz: float = 10.0,
        telemetry_hz: float = 10.0,
        signing_key: str | bytes | None = None,
        tlog: str | None = None,
        clock: Clock | None = None,
        lockstep: bool = False,
        idle: Callable[[float], None] | None = None,
        lockstep_step: float = 0.01,
        command_timeout: float = 1.0,
        command_retries: int = 3,
        mode_timeout: float = 3.0,
        arm_retry_interval: float = 1.0,
        px4_prestream_s: float = 1.0,
        startup_grace: float = 5.0,
    ) -> None:
        if autopilot not in ("auto", "ardupilot", "px4"):
            raise InvalidInputError(f"autopilot must be auto, ardupilot or px4, got {autopilot!r}")
        for name, lo, v in (("system_id", 1, system_id), ("component_id", 1, component_id)):
            if not lo <= int(v) <= 255:
                raise InvalidInputError(f"{name} must be in 1..255, got {v}")
        if stream_hz < 10.0:
            raise InvalidInputError(f"stream_hz must be >= 10 (autopilot timeouts), got {stream_hz}")
        for name, v in (("heartbeat_timeout", heartbeat_timeout), ("command_expiry", command_expiry),
                        ("command_timeout", command_timeout), ("mode_timeout", mode_timeout)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"{name} must be a positive number of seconds, got {v!r}")
        self._clock: Clock = clock or MonotonicClock()
        if isinstance(self._clock, SimClock) and not lockstep:
            raise InvalidInputError("a SimClock needs lockstep=True: no thread can wait on simulated time")
        if system_id == 255:
            log.warning("companion system id 255 is the usual ground-station id: it can mask the GCS failsafe")
        self.url = url
        self.autopilot_setting = autopilot
        self.autopilot = "ardupilot" if autopilot == "auto" else autopilot
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        self.target_system = target_system
        self.target_component = 1
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.command_expiry = float(command_expiry)
        self.stream_period = 1.0 / float(stream_hz)
        self.telemetry_hz = float(telemetry_hz)
        self.command_timeout = float(command_timeout)
        self.command_retries = int(command_retries)
        self.mode_timeout = float(mode_timeout)
        self.arm_retry_interval = float(arm_retry_interval)
        self.px4_prestream_s = float(px4_prestream_s)
        self.startup_grace = float(startup_grace)
        self.lockstep = bool(lockstep)
        self._idle = idle or self._clock.sleep
        self._lockstep_step = float(lockstep_step)
        self.stats = LinkStats()

        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._connected = False
        self._last_seq: dict[tuple[int, int], int] = {}
        # Latest telemetry pieces.
        self._hb_t: float | None = None
        self._mode: str = "UNKNOWN"
        self._armed = False
        self._pos = (math.nan, math.nan, math.nan)
        self._vel = (math.nan, math.nan, math.nan)
        self._att = (math.nan, math.nan, math.nan)
        self._rel_alt: float | None = None
        self._home_amsl: float | None = None  # GLOBAL_POSITION_INT alt - relative_alt, m
        self._battery = math.nan
        self._landed_state: int | None = None
        self._status_text = ""
        self._status_seq = 0
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, generation)
        self._ack_gen = 0
        self._msg_counts: dict[str, int] = {}
        # Mode bookkeeping.
        self._requested: set[str] = set()
        self._override = False
        self._override_mode = ""
        self._desired_mode: str | None = None
        self._startup_until = math.inf
        self._reask_at: float | None = None
        # Streamer.
        self._stream_cmd: VelocityCommand | None = None
        self._stream_expires = -math.inf
        self._stream_next = 0.0
        self._expired_pending = False
        self._px4_offboard_wanted_at: float | None = None
        self._px4_offboard_last_ask = -math.inf
        self._next_hb = 0.0

        self._tlog = _Tlog(tlog) if tlog else None
        try:
            self._conn = mavutil.mavlink_connection(
                url, source_system=self.system_id, source_component=self.component_id
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/SerialException
            if self._tlog:
                self._tlog.close()
            raise LinkError(
                f"cannot open MAVLink connection {url!r}: {exc}; use a mavutil string such as "
                "udpin:0.0.0.0:14540, udpout:127.0.0.1:14550, tcp:127.0.0.1:5760 or /dev/ttyACM0,57600"
            ) from exc
        self._conn.robust_parsing = True
        self._conn.mav.robust_parsing = True
        if signing_key is not None:
            self._conn.setup_signing(signing_key_bytes(signing_key), sign_outgoing=True,
                                     allow_unsigned_callback=None)
        self._conn.mav.set_send_callback(self._on_sent)

    @classmethod
    def from_config(cls, cfg: LinkConfig | None = None, **overrides: Any) -> "MavlinkLink":
        """A link from the `link:` config section (keyword overrides win)."""
        cfg = cfg or LinkConfig()
        url = overrides.pop("url", cfg.url)
        kw: dict[str, Any] = dict(
            autopilot=cfg.autopilot, system_id=cfg.system_id, component_id=cfg.component_id,
            target_system=cfg.target_system, heartbeat_timeout=cfg.heartbeat_timeout_s,
            command_expiry=cfg.command_expiry_s, stream_hz=cfg.stream_hz, signing_key=cfg.signing_key,
            tlog=cfg.tlog,
        )
        kw.update(overrides)
        return cls(url, **kw)

    # ------------------------------------------------------------------ properties
    @property
    def local_address(self) -> tuple[str, int] | None:
        """The socket address this link listens on (udpin/udpout/tcpin), for tests and relays."""
        for attr in ("port", "listen"):
            sock = getattr(self._conn, attr, None)
            if sock is not None and hasattr(sock, "getsockname"):
                try:
                    return sock.getsockname()
                except OSError:
                    return None
        return None

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def mode(self) -> str:
        return self._mode

    # ------------------------------------------------------------------ I/O
    def _on_sent(self, msg: Any) -> None:
        self.stats.sent += 1
        if self._tlog:
            self._tlog.write(msg.get_msgbuf())

    def _send(self, fn: str, *args: Any) -> None:
        if self._closed:
            raise NotConnected("the MAVLink link is closed: make a new MavlinkLink")
        with self._send_lock:
            try:
                getattr(self._conn.mav, fn)(*args)
            except OSError as exc:  # a dead serial port or TCP peer: the heartbeat watchdog reports it
                log.warning("MAVLink send %s failed: %s", fn, exc)

    def poll(self) -> int:
        """Read and handle every message waiting on the connection (non-blocking); returns how many."""
        n = 0
        while not self._closed:
            try:
                msg = self._conn.recv_msg()
            except Exception as exc:  # noqa: BLE001
                # pymavlink raises assorted types on garbage or a dropped socket: count it, never die.
                with self._lock:
                    self.stats.bad_data += 1
                log.debug("MAVLink receive error: %s", exc)
                break
            if msg is None:
                break
            n += 1
            self._handle(msg)
        return n

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        now = self._clock.now()
        with self._cond:
            if mtype == "BAD_DATA":
                reason = str(getattr(msg, "reason", ""))
                if "signature" in reason:
                    self.stats.bad_signature += 1
                else:
                    self.stats.bad_data += 1
                return
            self.stats.received += 1
            if self._tlog:
                self._tlog.write(msg.get_msgbuf())
            if mtype.startswith("UNKNOWN_"):
                self.stats.unknown_messages += 1
                return
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            last = self._last_seq.get(src)
            seq = msg.get_seq()
            if last is not None and seq != (last + 1) % 256:
                self.stats.seq_gaps += 1
                self.stats.lost_packets += (seq - last - 1) % 256
            self._last_seq[src] = seq
            if self.target_system is None:
                if mtype == "HEARTBEAT" and self._is_vehicle_heartbeat(msg):
                    self._learn(msg)
                else:
                    return
            if src[0] != self.target_system:
                self.stats.foreign_packets += 1
                return
            self.stats.by_type[mtype] = self.stats.by_type.get(mtype, 0) + 1
            handler = getattr(self, "_on_" + mtype, None)
            if handler is not None:
                try:
                    handler(msg, now)
                except (AttributeError, TypeError, ValueError) as exc:  # malformed field values
                    self.stats.bad_data += 1
                    log.debug("malformed %s: %s", mtype, exc)
            self._cond.notify_all()

    @staticmethod
    def _is_vehicle_heartbeat(msg: Any) -> bool:
        return (
            msg.type not in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB,
                             mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
            and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
        )

    def _learn(self, msg: Any) -> None:
        self.target_system = msg.get_srcSystem()
        self.target_component = msg.get_srcComponent()
        found = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mavlink.MAV_AUTOPILOT_PX4: "px4"}.get(
            msg.autopilot, "ardupilot")
        if self.autopilot_setting == "auto":
            self.autopilot = found
        elif found != self.autopilot_setting:
            log.warning("configured autopilot %s but the heartbeat says %s; using %s",
                        self.autopilot_setting, found, self.autopilot_setting)
        log.info("MAVLink: talking to system %d component %d (%s)", self.target_system,
                 self.target_component, self.autopilot)

    def _on_HEARTBEAT(self, msg: Any, now: float) -> None:
        if msg.get_srcComponent() != self.target_component or not self._is_vehicle_heartbeat(msg):
            return
        self._hb_t = now
        self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        mode = decode_mode(self.autopilot, msg.custom_mode)
        if (now < self._startup_until and self._desired_mode is not None and mode != self._desired_mode
                and mode not in self._requested):
            # Still starting (ArduCopter SITL falls back to its initial mode at boot end): ask again.
            if self._reask_at is None:
                self._reask_at = now
        elif mode != self._mode and self._mode != "UNKNOWN" and self._connected and mode not in self._requested:
            self._override = True
            self._override_mode = mode
            self._stream_cmd = None  # never fight: stop steering the vehicle
            log.warning("mode changed to %s without our request (pilot or failsafe): not fighting it", mode)
        self._mode = mode

    def _on_ATTITUDE(self, msg: Any, now: float) -> None:
        self._att = (msg.roll, msg.pitch, msg.yaw)

    def _on_LOCAL_POSITION_NED(self, msg: Any, now: float) -> None:
        self._pos = (msg.x, msg.y, msg.z)
        self._vel = (msg.vx, msg.vy, msg.vz)

    def _on_GLOBAL_POSITION_INT(self, msg: Any, now: float) -> None:
        self._rel_alt = msg.relative_alt / 1000.0
        self._home_amsl = (msg.alt - msg.relative_alt) / 1000.0
        if math.isnan(self._vel[0]):
            self._vel = (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)

    def _on_SYS_STATUS(self, msg: Any, now: float) -> None:
        if msg.battery_remaining >= 0:
            self._battery = float(msg.battery_remaining)

    def _on_BATTERY_STATUS(self, msg: Any, now: float) -> None:
        if msg.battery_remaining >= 0:
            self._battery = float(msg.battery_remaining)

    def _on_EXTENDED_SYS_STATE(self, msg: Any, now: float) -> None:
        self._landed_state = msg.landed_state

    def _on_STATUSTEXT(self, msg: Any, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
        self._status_text = text.rstrip("\x00")
        self._status_seq += 1
        log.info("autopilot: %s", self._status_text)

    def _on_COMMAND_ACK(self, msg: Any, now: float) -> None:
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return  # an ack for somebody else's command
        self._ack_gen += 1
        self._acks[msg.command] = (msg.result, self._ack_gen)

    # ------------------------------------------------------------------ periodic work
    def service(self, now: float | None = None) -> None:
        """Read pending messages, send the heartbeat when due and run the setpoint streamer."""
        if self._closed:
            return
        self.poll()
        now = self._clock.now() if now is None else now
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self._send("heartbeat_send", mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                       0, 0, mavlink.MAV_STATE_ACTIVE)
            self.stats.heartbeats_sent += 1
        if self._reask_at is not None and now >= self._reask_at and self._desired_mode is not None:
            self._reask_at = None
            if now < self._startup_until and self._mode != self._desired_mode:
                log.info("mode fell back to %s while starting: asking for %s again", self._mode, self._desired_mode)
                self._request_mode_nowait(self._desired_mode)
        self._stream(now)

    def _stream(self, now: float) -> None:
        with self._lock:
            cmd = self._stream_cmd
            if cmd is None or now < self._stream_next:
                return
            self._stream_next = now + self.stream_period
            if now > self._stream_expires:
                # The mission stopped refreshing: one zero setpoint, then hold. Not re-sending the
                # stale command keeps the autopilot's own timeout meaningful.
                self.stats.expired_commands += 1
                zero = VelocityCommand.zero(t=now, reason="expired")
                if self.autopilot == "px4" and self._mode == "OFFBOARD":
                    # PX4 must not lose its OFFBOARD stream by accident: stream zero until Hold shows.
                    self._stream_cmd = zero
                    self._stream_expires = now + 2.0
                    self._px4_offboard_wanted_at = None
                    self._request_mode_nowait("AUTO.LOITER")
                else:
                    self._stream_cmd = None
                self._send_setpoint(zero)
                return
            if self.autopilot == "px4" and self._mode == "AUTO.LOITER" and self._stream_cmd is not None \
                    and self._stream_cmd.reason == "expired":
                self._stream_cmd = None  # Hold reached: the zero stream may end now
                return
            self._send_setpoint(cmd)
            self._maybe_enter_offboard(now)

    def _maybe_enter_offboard(self, now: float) -> None:
        """PX4: once setpoints flow, switch from a hold we own to OFFBOARD (asked at most once a second)."""
        if self.autopilot != "px4" or self._mode == "OFFBOARD" or self._override:
            return
        if self._px4_offboard_wanted_at is None or now < self._px4_offboard_wanted_at:
            return
        if now - self._px4_offboard_last_ask >= 1.0:
            self._px4_offboard_last_ask = now
            self._request_mode_nowait("OFFBOARD")

    def _send_setpoint(self, cmd: VelocityCommand) -> None:
        self._send(
            "set_position_target_local_ned_send", self._time_boot_ms(), self.target_system or 0,
            self.target_component, mavlink.MAV_FRAME_BODY_NED, VELOCITY_TYPE_MASK,
            0.0, 0.0, 0.0, cmd.vx, cmd.vy, cmd.vz, 0.0, 0.0, 0.0, 0.0, cmd.yaw_rate,
        )
        self.stats.setpoints_sent += 1

    def _time_boot_ms(self) -> int:
        return int(self._clock.now() * 1000) & 0xFFFFFFFF

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.service()
                fd = getattr(self._conn, "fd", None)
                if fd is not None:
                    select.select([fd], [], [], min(self.stream_period / 2, 0.02))
                else:
                    time.sleep(0.01)
            except (OSError, ValueError) as exc:  # socket closed under us or select on a dead fd
                if self._stop.is_set():
                    return
                log.warning("MAVLink I/O error: %s", exc)
                time.sleep(0.05)

    # ------------------------------------------------------------------ waiting
    def _wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = self._clock.now() + timeout
        while True:
            if self._closed:
                raise NotConnected("the MAVLink link was closed while waiting")
            if self.lockstep:
                self.service()
            with self._cond:
                if predicate():
                    return True
                left = deadline - self._clock.now()
                if left <= 0:
                    return False
                if not self.lockstep:
                    self._cond.wait(min(0.05, left))
            if self.lockstep:
                self._idle(min(self._lockstep_step, max(left, 1e-4)))

    def _require(self) -> None:
        if self._closed:
            raise NotConnected("the MAVLink link is closed: make a new MavlinkLink")
        if not self._connected:
            raise NotConnected("not connected: call connect() first")

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float, timeout: float | None = None,
                retries: int | None = None, accept_in_progress: bool = False) -> int:
        """COMMAND_LONG with COMMAND_ACK checked; retries on silence; raises on refusal or timeout."""
        self._require()
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        timeout = self.command_timeout if timeout is None else timeout
        retries = self.command_retries if retries is None else retries
        for attempt in range(retries + 1):
            with self._lock:
                gen0 = self._ack_gen
            if attempt:
                self.stats.command_retries += 1
            self._send("command_long_send", self.target_system, self.target_component, command, attempt, *p)

            def acked() -> bool:
                a = self._acks.get(command)
                return a is not None and a[1] > gen0 and (a[0] != mavlink.MAV_RESULT_IN_PROGRESS
                                                           or accept_in_progress)

            if self._wait_until(acked, timeout):
                result = self._acks[command][0]
                if result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
                    return result
                raise CommandRejected(
                    f"{_cmd_name(command)} refused by the autopilot: {_RESULT_NAMES.get(result, result)}"
                    + (f" ({self._status_text})" if self._status_text else ""), result)
        raise LinkTimeout(
            f"no COMMAND_ACK for {_cmd_name(command)} after {retries + 1} tries of {timeout:.1f} s: "
            "check the link quality and that the autopilot is the one we talk to")

    def _request_mode_nowait(self, name: str) -> None:
        canon, p2, p3, _ = encode_mode(self.autopilot, name)
        with self._lock:
            self._requested = {canon} | _FOLLOW_UPS.get(canon, set())
            self._desired_mode = canon
        self._send("command_long_send", self.target_system, self.target_component,
                   mavlink.MAV_CMD_DO_SET_MODE, 0, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                   float(p2), float(p3), 0.0, 0.0, 0.0, 0.0)

    def set_mode(self, name: str, timeout: float | None = None) -> None:
        """Switch to a mode by name, verified by the heartbeat; re-asked within `timeout`."""
        self._require()
        canon, p2, p3, custom = encode_mode(self.autopilot, name)
        timeout = self.mode_timeout if timeout is None else timeout
        with self._lock:
            self._requested = {canon} | _FOLLOW_UPS.get(canon, set())
            self._desired_mode = canon
        deadline = self._clock.now() + timeout
        use_set_mode = False
        while True:
            if use_set_mode:
                # Deprecated SET_MODE: no COMMAND_ACK, only the heartbeat tells.
                self._send("set_mode_send", self.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)
            else:
                try:
                    self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, p2, p3,
                                 timeout=min(self.command_timeout, max(0.05, deadline - self._clock.now())),
                                 retries=1)
                except CommandRejected as exc:
                    if exc.result == mavlink.MAV_RESULT_UNSUPPORTED:
                        use_set_mode = True
                        self.stats.mode_fallbacks += 1
                        continue
                    raise CommandRejected(f"mode {canon} refused: {exc}", exc.result) from exc
                except LinkTimeout:
                    use_set_mode = True  # old firmware without DO_SET_MODE acks
                    self.stats.mode_fallbacks += 1
            left = deadline - self._clock.now()
            # ArduCopter SITL may reset to its initial mode right after boot: wait, then ask again.
            if self._wait_until(lambda: self._mode == canon, min(1.0, max(left, 0.0))):
                return
            if self._clock.now() >= deadline:
                raise LinkTimeout(f"the autopilot did not enter {canon} within {timeout:.1f} s "
                                  f"(still {self._mode}){self._reason_suffix()}")

    def _reason_suffix(self) -> str:
        return f": {self._status_text}" if self._status_text else ""

    # ------------------------------------------------------------------ FlightLink
    def connect(self, timeout: float = 30.0) -> None:
        """Wait for the autopilot's heartbeat, learn its ids, start the I/O and ask for telemetry rates."""
        if self._closed:
            raise NotConnected("the MAVLink link is closed: make a new MavlinkLink")
        if not self.lockstep and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
            self._thread.start()
        if not self._wait_until(lambda: self._hb_t is not None, timeout):
            raise LinkTimeout(
                f"no autopilot heartbeat on {self.url} within {timeout:.1f} s"
                + (f" from system {self.target_system}" if self.target_system else "")
                + f" (signature rejects: {self.stats.bad_signature}): check the connection string, "
                "that the vehicle is powered and sends to this port, and the signing key")
        with self._lock:
            self._connected = True
            self._requested = {self._mode}
            self._startup_until = self._clock.now() + self.startup_grace
        self._request_rates()

    def _request_rates(self) -> None:
        interval_us = int(1e6 / self.telemetry_hz)
        try:
            for name in _STREAMED:
                msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
                self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, retries=2)
            return
        except (CommandRejected, LinkTimeout) as exc:
            log.info("SET_MESSAGE_INTERVAL not usable (%s): falling back to REQUEST_DATA_STREAM", exc)
        self._send("request_data_stream_send", self.target_system, self.target_component,
                   mavlink.MAV_DATA_STREAM_ALL, max(1, int(round(self.telemetry_hz))), 1)

    def arm(self, timeout: float = 60.0) -> None:
        """Put the vehicle in its velocity mode and arm, retrying through pre-arm refusals until timeout."""
        self._require()
        deadline = self._clock.now() + timeout
        velocity_mode = _ROLES[self.autopilot]["velocity"]
        if self.autopilot == "px4":
            self._prestream(self.px4_prestream_s)
        last: Exception | None = None
        while True:
            try:
                if self._mode != velocity_mode:
                    self.set_mode(velocity_mode, timeout=max(0.1, min(self.mode_timeout,
                                                                      deadline - self._clock.now())))
                if self.autopilot == "px4":
                    self._prestream(0.0)
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if self._wait_until(lambda: self._armed, max(0.1, min(2.0, deadline - self._clock.now()))):
                    return
                last = LinkTimeout("arming accepted but the heartbeat does not show armed")
            except (CommandRejected, LinkTimeout) as exc:
                last = exc
            left = deadline - self._clock.now()
            if left <= 0:
                raise CommandRejected(
                    f"arming failed within {timeout:.1f} s: {self._status_text or last}; "
                    "wait for the autopilot's pre-arm checks (EKF, GPS) or fix the reason shown",
                    getattr(last, "result", None))
            self._wait_until(lambda: False, min(self.arm_retry_interval, left))

    def _prestream(self, seconds: float) -> None:
        """PX4: keep zero setpoints flowing (for `seconds` now, and as a keep-alive after)."""
        now = self._clock.now()
        with self._lock:
            if self._stream_cmd is None:
                self._stream_cmd = VelocityCommand.zero(t=now, reason="prestream")
                self._stream_next = now
            self._stream_expires = max(self._stream_expires, now + seconds + 3.0)
        if seconds > 0:
            self._wait_until(lambda: False, seconds)

    def disarm(self) -> None:
        self._require()
        with self._lock:
            self._stream_cmd = None
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def takeoff(self, altitude_m: float) -> None:
        """Climb to altitude_m above home (ArduPilot: NAV_TAKEOFF in GUIDED; PX4: AUTO.TAKEOFF)."""
        self._require()
        alt = float(altitude_m)
        if not math.isfinite(alt) or alt <= 0:
            raise InvalidInputError(f"take-off altitude must be a positive number of metres, got {altitude_m!r}")
        if self.autopilot == "px4":
            # PX4 reads a COMMAND_LONG take-off altitude (param7) as AMSL, not above home.
            if self._home_amsl is None and not self._wait_until(lambda: self._home_amsl is not None, 1.0):
                raise LinkTimeout("PX4 take-off needs the home altitude (AMSL) from GLOBAL_POSITION_INT, "
                                  "none received: wait for the position estimate and try again")
            with self._lock:
                self._requested = {"AUTO.TAKEOFF", "AUTO.LOITER", self._mode}
            self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                         self._home_amsl + alt)
            with self._lock:
                self._stream_cmd = None  # only now: a refused take-off must not leave OFFBOARD without setpoints
            return
        if self._mode != "GUIDED":
            self.set_mode("GUIDED")
        retries0 = self.stats.command_retries
        try:
            self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
        except CommandRejected:
            # A retry after a lost ACK is refused because the first one worked: trust the telemetry.
            if self.stats.command_retries == retries0 or not self._wait_until(self._leaving_ground, 1.0):
                raise

    def _leaving_ground(self) -> bool:
        if self._landed_state is not None:
            return self._landed_state in (mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_IN_AIR)
        return self._rel_alt is not None and self._rel_alt > 0.1

    def send_velocity(self, cmd: VelocityCommand) -> None:
        """Stream a body-FRD velocity; it expires `command_expiry` s after cmd.t (or now when unstamped)."""
        if not isinstance(cmd, VelocityCommand):
            raise InvalidInputError(f"send_velocity needs a VelocityCommand, got {type(cmd).__name__}")
        self._require()
        now = self._clock.now()
        stamp = now if cmd.t is None else cmd.t
        with self._lock:
            if self._override:
                self.stats.dropped_velocity += 1  # the pilot has it: never fight
                return
            if now - stamp > self.command_expiry:
                self.stats.dropped_velocity += 1
                return
            self._stream_cmd = cmd
            self._stream_expires = stamp + self.command_expiry
            self._stream_next = now + self.stream_period
            if self.autopilot == "px4" and self._mode != "OFFBOARD" and self._px4_offboard_wanted_at is None:
                self._px4_offboard_wanted_at = now + 0.3
            self._send_setpoint(cmd)
            self._maybe_enter_offboard(now)

    def hold(self) -> None:
        """Stop and hold position (ArduPilot: zero velocity in GUIDED; PX4: Hold before the stream ends)."""
        self._require()
        now = self._clock.now()
        if self.autopilot == "px4":
            with self._lock:
                self._px4_offboard_wanted_at = None
                self._stream_cmd = VelocityCommand.zero(t=now, reason="expired")
                self._stream_expires = now + 2.0
            self.set_mode("AUTO.LOITER")
            with self._lock:
                self._stream_cmd = None
            return
        with self._lock:
            self._stream_cmd = None
        if self._mode == "GUIDED":
            self._send_setpoint(VelocityCommand.zero(t=now))
        else:
            self.set_mode("BRAKE" if not self._landed() else "GUIDED")

    def land(self) -> None:
        self._require()
        self._end_stream_for(_ROLES[self.autopilot]["land"])

    def rtl(self) -> None:
        self._require()
        self._end_stream_for(_ROLES[self.autopilot]["rtl"])

    def _end_stream_for(self, mode: str) -> None:
        with self._lock:
            self._px4_offboard_wanted_at = None
            if self.autopilot == "px4" and self._stream_cmd is not None:
                self._stream_cmd = VelocityCommand.zero(t=self._clock.now(), reason="expired")
                self._stream_expires = self._clock.now() + 2.0
            else:
                self._stream_cmd = None
        if self.autopilot == "ardupilot" and self._mode == "GUIDED":
            self._send_setpoint(VelocityCommand.zero(t=self._clock.now()))  # stop before the mode switch
        self.set_mode(mode)
        with self._lock:
            self._stream_cmd = None

    def acknowledge_override(self) -> None:
        """The mission has seen the pilot override and takes control back deliberately."""
        with self._lock:
            self._override = False
            self._requested = {self._mode}

    def send_text(self, text: str, severity: str = "info") -> None:
        """STATUSTEXT to the ground station (50 characters per message; longer text is chunked)."""
        if severity not in SEVERITIES:
            raise InvalidInputError(f"severity must be one of {', '.join(SEVERITIES)}, got {severity!r}")
        data = str(text).encode("utf-8", "replace")
        chunks = [data[i:i + 50] for i in range(0, max(len(data), 1), 50)]
        msg_id = (self._status_seq_out() if len(chunks) > 1 else 0)
        for i, chunk in enumerate(chunks):
            self._send("statustext_send", SEVERITIES[severity], chunk, msg_id, i)

    def _status_seq_out(self) -> int:
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        return self._text_id

    def _landed(self) -> bool:
        if self._landed_state is not None:
            return self._landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        alt = self._rel_alt if self._rel_alt is not None else -self._pos[2]
        return (not self._armed) or (math.isfinite(alt) and alt < 0.2)

    def telemetry(self) -> Telemetry:
        now = self._clock.now()
        with self._lock:
            age = math.inf if self._hb_t is None else now - self._hb_t
            alt = self._rel_alt if self._rel_alt is not None else (
                -self._pos[2] if math.isfinite(self._pos[2]) else math.nan)
            return Telemetry(
                t=now, armed=self._armed, mode=self._mode, position=self._pos, altitude=alt,
                velocity=self._vel, attitude=self._att, battery=self._battery, heartbeat_age=age,
                link_ok=self._connected and age <= self.heartbeat_timeout and not self._closed,
                pilot_override=self._override, last_status_text=self._status_text, landed=self._landed(),
            )

    def close(self) -> None:
        """Stop streaming and the I/O thread, close the socket and the telemetry log."""
        if self._closed:
            return
        with self._lock:
            self._stream_cmd = None
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._closed = True
        with self._send_lock:
            try:
                self._conn.close()
            except OSError:
                pass
        if self._tlog:
            self._tlog.close()
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _cmd_name(command: int) -> str:
    entry = mavlink.enums.get("MAV_CMD", {}).get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"
