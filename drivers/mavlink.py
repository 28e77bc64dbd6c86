"""MAVLink 2 flight link (pymavlink) for ArduPilot (GUIDED) and PX4 (OFFBOARD).

Split by seam: mavlink_modes (tables), mavlink_connection (socket, reconnect, udpin peer),
mavlink_telemetry (receive side), mavlink_commands (commands and modes); this module is the class.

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

import logging
import math
import select
import threading
import time
from typing import Any, Callable

from drivers.mavlink_commands import CommandsMixin
from drivers.mavlink_stream import StreamMixin
from drivers.mavlink_connection import ConnectionKeeper, LinkStats, Tlog, check_url
from drivers.mavlink_modes import (ARDUCOPTER_MODES, POSITION_TYPE_MASK, PX4_MODES, STREAMED, VELOCITY_TYPE_MASK,
                                   decode_mode, encode_mode, mavlink, mavutil, signing_key_bytes)
from drivers.mavlink_telemetry import TelemetryMixin
from neo_flight.config import LinkConfig
from neo_flight.errors import InvalidInputError, LinkLost, LinkTimeout, NotConnected
from neo_flight.types import Clock, MonotonicClock, SimClock, VelocityCommand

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
    "mavlink",
    "mavutil",
]

log = logging.getLogger(__name__)


class MavlinkLink(TelemetryMixin, CommandsMixin, StreamMixin):
    """A `FlightLink` over MAVLink 2 to one autopilot (ArduPilot GUIDED or PX4 OFFBOARD)."""

    def __init__(
        self,
        url: str,
        *,
        autopilot: str = "auto",
        system_id: int = 1,
        component_id: int = 191,
        target_system: int | str | None = 1,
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
        reconnect_backoff_max_s: float = 5.0,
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
        check_url(url)
        self.url = url
        self.autopilot_setting = autopilot
        self.autopilot = "ardupilot" if autopilot == "auto" else autopilot
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        if isinstance(target_system, str) and target_system.strip().lower() == "auto":
            target_system = None
        if target_system is not None and not (isinstance(target_system, int) and 1 <= target_system <= 255):
            raise InvalidInputError(f"target_system must be 1..255 or 'auto', got {target_system!r}")
        #: The vehicle's system id (1 by default; None: 'auto', bound to the first vehicle heartbeat).
        self.target_system = target_system
        self._bound = False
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

        self._autopilot_ms: int | None = None
        self._rerequest_pending = False
        self._rerequest_due = False
        self._tlog = Tlog(tlog) if tlog else None
        try:
            self._keeper = ConnectionKeeper(url, source_system=self.system_id, source_component=self.component_id,
                                            signing_key=signing_key, on_sent=self._on_sent, stats=self.stats,
                                            backoff_max_s=reconnect_backoff_max_s)
        except Exception:
            if self._tlog:
                self._tlog.close()
            raise

    @property
    def _conn(self) -> Any:
        return self._keeper.conn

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
        while not self._closed and not self._keeper.down:
            try:
                msg = self._conn.recv_msg()
            except Exception as exc:  # noqa: BLE001
                if self._keeper.down:
                    break  # the drop was reported once by the keeper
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


    # ------------------------------------------------------------------ periodic work
    def service(self, now: float | None = None) -> None:
        """Read pending messages, send the heartbeat when due and run the setpoint streamer."""
        if self._closed:
            return
        now = self._clock.now() if now is None else now
        if self._keeper.down:
            if not self._keeper.reconnect(now):
                return
            with self._lock:
                self._rerequest_pending = True  # re-bind on the next heartbeat, then re-ask the streams
                self._autopilot_ms = None  # it may have rebooted: its clock restarts
                self._next_hb = now
        self.poll()
        if self._rerequest_due:
            self._rerequest_due = False
            self._request_rates_nowait()
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            self._send("heartbeat_send", mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                       0, 0, mavlink.MAV_STATE_ACTIVE)
            self.stats.heartbeats_sent += 1
        if self._reask_at is not None and now >= self._reask_at and self._desired_mode is not None:
            self._reask_at = None
            if now < self._startup_until and self._mode != self._desired_mode:
                log.info("mode fell back to %s while starting: asking for %s again", self._mode, self._desired_mode)
                self.stats.mode_reasks += 1
                self._request_mode_nowait(self._desired_mode)
        self._stream(now)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.service()
                fd = None if self._keeper.down else getattr(self._conn, "fd", None)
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
            if self._connected and self._keeper.down:
                raise LinkLost(self._lost_message())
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
        if self._keeper.down:
            raise LinkLost(self._lost_message())

    def _lost_message(self) -> str:
        return (f"MAVLink link lost ({self._keeper.down_reason}): reconnecting to {self.url} with backoff; "
                "wait until telemetry().link_ok is true again")

    def _request_rates_nowait(self) -> None:
        """After a reconnect: ask for the telemetry rates again without waiting for acks (I/O thread)."""
        interval_us = int(1e6 / self.telemetry_hz)
        for name in STREAMED:
            self._send("command_long_send", self.target_system, self.target_component,
                       mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(getattr(mavlink, f"MAVLINK_MSG_ID_{name}")),
                       float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0)
        log.info("MAVLink link resumed with system %s: telemetry streams asked again", self.target_system)

    # ------------------------------------------------------------------ FlightLink
    def connect(self, timeout: float = 30.0) -> None:
        """Wait for the autopilot's heartbeat, learn its ids, start the I/O and ask for telemetry rates."""
        if self._closed:
            raise NotConnected("the MAVLink link is closed: make a new MavlinkLink")
        if not self.lockstep and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
            self._thread.start()
        if not self._wait_until(lambda: self._hb_t is not None, timeout):
            if self.stats.bad_signature and self._keeper._key is not None:
                raise LinkTimeout(
                    f"no verifiable heartbeat: check the signing key ({self.stats.bad_signature} packets on "
                    f"{self.url} within {timeout:.1f} s had signatures this key does not verify)")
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
            self._keeper.close()
        if self._tlog:
            self._tlog.close()
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

