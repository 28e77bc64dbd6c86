"""MAVLink 2 flight link (pymavlink) for ArduPilot (GUIDED) and PX4 (OFFBOARD).

Split by seam (MAVSDK's action / offboard / telemetry split is the model): mavlink_modes (tables),
mavlink_connection (socket, reconnect, udpin peer), mavlink_telemetry (receive side), mavlink_commands
(commands with ACK and retry, modes: the action side), mavlink_stream (the setpoint stream with expiry: the
offboard side), mavlink_autopilot (what differs between ArduPilot and PX4, behind one small interface),
mavlink_params (parameters); this module is the class: settings, the I/O loop, connect and close. Its
settings and their defaults are the `link` config section's (drivers/link_settings.py).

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

import dataclasses
import logging
import math
import select
import threading
import time
from typing import Any, Callable

from drivers.mavlink_commands import CommandsMixin
from drivers.mavlink_stream import StreamMixin
from drivers.link_settings import link_settings
from drivers.mavlink_autopilot import AUTOPILOTS, Autopilot
from drivers.mavlink_connection import ConnectionKeeper, LinkStats, Tlog
from drivers.mavlink_modes import (ARDUCOPTER_MODES, POSITION_TYPE_MASK, PX4_MODES, STREAMED, VELOCITY_TYPE_MASK,
                                   decode_mode, encode_mode, mavlink, mavutil, signing_key_bytes)
from drivers.mavlink_params import HOLD_SETPOINTS, ParamsMixin, check_guided_timeout
from drivers.mavlink_telemetry import TelemetryMixin
from neo_flight.config import LinkConfig
from neo_flight.errors import InvalidInputError, LinkLost, LinkTimeout, NotConnected
from neo_flight.types import Clock, MonotonicClock, SimClock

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


class MavlinkLink(TelemetryMixin, CommandsMixin, StreamMixin, ParamsMixin):
    """A `FlightLink` over MAVLink 2 to one autopilot (ArduPilot GUIDED or PX4 OFFBOARD)."""

    #: Constructor keyword -> the `link` config field it sets; the defaults and the checks are the config's
    #: (drivers/link_settings.py), so `MavlinkLink(url, stream_hz=5)` is refused by the rule YAML obeys.
    KEYWORDS = {
        "url": "url", "autopilot": "autopilot", "system_id": "system_id", "component_id": "component_id",
        "target_system": "target_system", "heartbeat_timeout": "heartbeat_timeout_s",
        "command_expiry": "command_expiry_s", "stream_hz": "stream_hz", "signing_key": "signing_key",
        "tlog": "tlog", "guided_timeout_s": "guided_timeout_s",
        "telemetry_hz": "mavlink.telemetry_hz", "command_timeout": "mavlink.command_timeout_s",
        "command_retries": "mavlink.command_retries", "mode_timeout": "mavlink.mode_timeout_s",
        "arm_retry_interval": "mavlink.arm_retry_interval_s", "px4_prestream_s": "mavlink.px4_prestream_s",
        "startup_grace": "mavlink.startup_grace_s", "reconnect_backoff_max_s": "mavlink.reconnect_backoff_max_s",
    }

    def __init__(self, url: str, *, config: LinkConfig | None = None, clock: Clock | None = None,
                 lockstep: bool = False, idle: Callable[[float], None] | None = None, lockstep_step: float = 0.01,
                 **settings: Any) -> None:
        """`settings`: any of `KEYWORDS` (e.g. autopilot="px4", command_timeout=0.3); what is not given comes
        from `config` (default `LinkConfig()`). `signing_key` may also be 32 raw bytes; `target_system`
        None or "auto" binds to the first vehicle heard. Raises ConfigError for values the config refuses."""
        if "target_system" in settings and settings["target_system"] is None:
            settings["target_system"] = "auto"
        cfg = link_settings("MavlinkLink", self.KEYWORDS, {**settings, "url": url},
                            dataclasses.replace(config or LinkConfig(), kind="mavlink"))
        #: The checked `link` section this link runs on.
        self.config = cfg
        self._clock: Clock = clock or MonotonicClock()
        if isinstance(self._clock, SimClock) and not lockstep:
            raise InvalidInputError("a SimClock needs lockstep=True: no thread can wait on simulated time")
        if cfg.system_id == 255:
            log.warning("companion system id 255 is the usual ground-station id: it can mask the GCS failsafe")
        self.url = url
        self._apply_settings(cfg)
        self.lockstep = bool(lockstep)
        self._idle = idle or self._clock.sleep
        self._lockstep_step = float(lockstep_step)
        self.stats = LinkStats()
        #: The firmware's hold on our last setpoint, set at connect (None: leave it); drivers/mavlink_params.py.
        self.guided_timeout_s = check_guided_timeout(cfg.guided_timeout_s)
        self._params: dict[str, tuple[float, int]] = {}
        self._param_gen = 0
        self._hold_param = ""
        self._hold_want = math.nan
        self._hold_state = "off"  # off | pending | confirmed | mismatch | silent
        self._hold_confirmed: float | None = None
        self._hold_tries = 0
        self._hold_next = math.inf

        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._closed = False
        self._connected = False
        self._last_seq: dict[tuple[int, int], int] = {}
        self._init_telemetry()
        self._init_modes()
        self._init_stream()
        self._next_hb = 0.0

        self._autopilot_ms: int | None = None
        self._rerequest_pending = False
        self._rerequest_due = False
        self._tlog = Tlog(cfg.tlog) if cfg.tlog else None
        try:
            self._keeper = ConnectionKeeper(url, source_system=self.system_id, source_component=self.component_id,
                                            signing_key=cfg.signing_key, on_sent=self._on_sent, stats=self.stats,
                                            backoff_max_s=cfg.mavlink.reconnect_backoff_max_s)
        except Exception:
            if self._tlog:
                self._tlog.close()
            raise

    def _apply_settings(self, cfg: LinkConfig) -> None:
        """The checked settings as the attributes the link's parts read (ids, timers, rates)."""
        self.autopilot_setting = cfg.autopilot
        self.autopilot = "ardupilot" if cfg.autopilot == "auto" else cfg.autopilot
        self.system_id = int(cfg.system_id)
        self.component_id = int(cfg.component_id)
        #: The vehicle's system id (1 by default; None: 'auto', bound to the first vehicle heartbeat).
        self.target_system = None if isinstance(cfg.target_system, str) else int(cfg.target_system)
        self._bound = False
        self.target_component = 1
        m = cfg.mavlink
        self.heartbeat_timeout = float(cfg.heartbeat_timeout_s)
        self.command_expiry = float(cfg.command_expiry_s)
        # At least HOLD_SETPOINTS setpoints inside the firmware's own hold on the last one (GUID_TIMEOUT,
        # drivers/mavlink_params.py), so one late or lost setpoint never starts the firmware's stop.
        hold = cfg.guided_timeout_s
        self.stream_period = min(1.0 / float(cfg.stream_hz), hold / HOLD_SETPOINTS if hold else math.inf)
        self.telemetry_hz = float(m.telemetry_hz)
        self.command_timeout = float(m.command_timeout_s)
        self.command_retries = int(m.command_retries)
        self.mode_timeout = float(m.mode_timeout_s)
        self.arm_retry_interval = float(m.arm_retry_interval_s)
        self.px4_prestream_s = float(m.px4_prestream_s)
        self.startup_grace = float(m.startup_grace_s)

    @property
    def _ap(self) -> Autopilot:
        """The behaviour of the autopilot we talk to (it may change when 'auto' learns it from a heartbeat)."""
        return AUTOPILOTS[self.autopilot]

    @property
    def _conn(self) -> Any:
        return self._keeper.conn

    @classmethod
    def from_config(cls, cfg: LinkConfig | None = None, **overrides: Any) -> "MavlinkLink":
        """A link from the `link:` config section (keyword overrides, `KEYWORDS` or runtime ones, win)."""
        cfg = cfg or LinkConfig()
        url = overrides.pop("url", cfg.url)
        return cls(url, config=cfg, **overrides)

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
                self._hold_state = "again" if self._hold_state != "off" else "off"
        self.poll()
        if self._rerequest_due:
            self._rerequest_due = False
            self._request_rates_nowait()
            if self._hold_state == "again":  # a restarted SITL (-w) forgot the timeout: set it again
                self._hold_begin(now)
        self._hold_service(now)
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
        self._hold_begin(self._clock.now())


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

