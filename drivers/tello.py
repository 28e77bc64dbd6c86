"""`TelloLink`: the `FlightLink` for a DJI/Ryze Tello over its UDP text SDK (2.0).

Commands go to UDP 8889 and are answered from it (`ok`, `error ...`, or a value; `rc` and
`emergency` get no answer); the state arrives on UDP 8890 as `key:value;` pairs ending in CRLF.

Velocity -> `rc a b c d` (each -100..100):

- a (left/right, + right)    = vy / scale.horizontal_m_s * 100
- b (forward/back, + forward) = vx / scale.horizontal_m_s * 100
- c (up/down, + up)          = -vz / scale.vertical_m_s * 100   (FRD vz is + down)
- d (yaw, + clockwise)       = yaw_rate / scale.yaw_rate_rad_s * 100

`RcScale` holds the speed a full stick gives. The defaults are the SDK's own speed ceiling
(`speed x`: 10-100 cm/s, i.e. 1 m/s) and 100 deg/s of yaw; a Tello's stick-to-speed curve is not
published, so measure yours before trusting the metres per second (a value too small only saturates
the stick: the drone flies slower than asked, never faster).

Behaviour the mission relies on:

- Every velocity command expires (`command_expiry`, the config's `link.command_expiry_s`): the streamer
  re-sends only a fresh one and, once it is stale, sends `rc 0 0 0 0` (a Tello keeps flying its last `rc`).
- One command with an answer is in flight at a time, each with a response timeout. Idempotent commands
  (`command`, `land`, `stop`, `streamon`, `speed x`, read commands, ...) are retried; a non-idempotent one
  (`takeoff`, moves) is re-sent only when the state proves the first never took effect.
- A keep-alive (`command`) is sent whenever no command went out for `keepalive_s`, while the mission has
  called the link within `keepalive_window_s`; a hung mission therefore lets the Tello's own 15 s
  no-command auto-land fire, as a stopped mission should.
- State packets are parsed leniently (published documents misprint separators, e.g. `vgy%d`,
  `baro: %.2f; time`); unreadable packets and fields are counted, never raised.

Telemetry: the Tello has no position sensor outside mission pads, so the NED position is dead-reckoned
from vgx/vgy (takeoff-heading frame, drifts) with down = -h; `armed` means the motors run (a takeoff
succeeded and neither a landing nor a stopped motor timer has been seen since).

Split by seam: tello_sdk (the command channel), tello_state (packet parsing and ranges), tello_telemetry
(state -> telemetry), tello_flight (take-off, climb, hold, land), tello_stream (rc stream, keep-alive),
tello_rc (sticks <-> velocity); this module is the class: settings, sockets, the receive thread, close. Its
settings and their defaults are the `link` config section's (drivers/link_settings.py).
"""
from __future__ import annotations

import dataclasses
import logging
import math
import select
import socket
import threading
from typing import Any

from drivers.link_settings import link_settings
from drivers.tello_flight import FlightMixin
from drivers.tello_rc import RcScale, rc_to_velocity, velocity_to_rc
from drivers.tello_sdk import (CONNECT_BACKOFF_S, TELLO_COMMAND_PORT, TELLO_STATE_PORT, TELLO_VIDEO_PORT,
                               SdkChannelMixin, is_idempotent)
from drivers.tello_state import STATE_FLOAT_KEYS, STATE_INT_KEYS, STATE_SPEED_UNIT_M_S, format_state, parse_state
from drivers.tello_stream import StreamMixin
from drivers.tello_telemetry import StateMixin, TelloState
from neo_flight.config import LinkConfig
from neo_flight.errors import LinkError
from neo_flight.types import Clock, MonotonicClock, VelocityCommand

__all__ = [
    "TelloLink",
    "RcScale",
    "TelloState",
    "parse_state",
    "format_state",
    "velocity_to_rc",
    "rc_to_velocity",
    "is_idempotent",
    "STATE_INT_KEYS",
    "STATE_FLOAT_KEYS",
    "STATE_SPEED_UNIT_M_S",
    "TELLO_COMMAND_PORT",
    "TELLO_STATE_PORT",
    "TELLO_VIDEO_PORT",
    "CONNECT_BACKOFF_S",
]

log = logging.getLogger(__name__)


class TelloLink(SdkChannelMixin, StateMixin, FlightMixin, StreamMixin):
    """`FlightLink` over the Tello SDK. See the module docstring for the rc mapping and the timers."""

    #: Constructor argument -> the `link` config field it sets; the defaults and the checks are the config's
    #: (drivers/link_settings.py), so a Tello refuses stream_hz < 10 as a MAVLink link does.
    KEYWORDS = {
        "host": "tello_host", "command_port": "tello_command_port", "state_port": "tello_state_port",
        "bind_host": "tello_bind_host", "command_expiry": "command_expiry_s", "stream_hz": "stream_hz",
        "state_timeout": "heartbeat_timeout_s", "local_command_port": "tello.local_command_port",
        "response_timeout": "tello.response_timeout_s", "retries": "tello.retries",
        "keepalive_s": "tello.keepalive_s", "keepalive_window_s": "tello.keepalive_window_s",
        "takeoff_timeout": "tello.takeoff_timeout_s", "land_timeout": "tello.land_timeout_s",
        "evidence_s": "tello.evidence_s", "motor_stop_s": "tello.motor_stop_s",
    }
    _POSITIONAL = ("host", "command_port", "state_port", "bind_host")

    def __init__(self, *args: Any, config: LinkConfig | None = None, rc_scale: RcScale | None = None,
                 clock: Clock | None = None, **settings: Any) -> None:
        """`TelloLink(host, command_port, state_port, bind_host, **settings)`: each argument, positional or
        any of `KEYWORDS`, replaces one field of `config` (default `LinkConfig()`: the Tello's 192.168.10.1,
        8889, 8890). state_port 0 binds any free port (read `state_port` after). Raises ConfigError for values
        the config refuses."""
        if len(args) > len(self._POSITIONAL):
            raise TypeError(f"TelloLink() takes at most {len(self._POSITIONAL)} positional arguments")
        for name, value in zip(self._POSITIONAL, args):
            if name in settings:
                raise TypeError(f"TelloLink() got multiple values for argument {name!r}")
            settings[name] = value
        cfg = link_settings("TelloLink", self.KEYWORDS, settings,
                            dataclasses.replace(config or LinkConfig(), kind="tello"))
        #: The checked `link` section this link runs on.
        self.config = cfg
        self._apply_settings(cfg)
        self.rc_scale = rc_scale or RcScale()
        self._clock = clock or MonotonicClock()
        self._open_sockets(cfg.tello_bind_host, cfg.tello.local_command_port, cfg.tello_state_port)
        self._init_state()
        self._threads = [
            threading.Thread(target=self._receive_loop, name="tello-rx", daemon=True),
            threading.Thread(target=self._stream_loop, name="tello-stream", daemon=True),
        ]
        for th in self._threads:
            th.start()

    def _apply_settings(self, cfg: LinkConfig) -> None:
        """The checked settings as the attributes the link's parts read."""
        t = cfg.tello
        self.host = cfg.tello_host
        self.command_port = int(cfg.tello_command_port)
        self.command_expiry = float(cfg.command_expiry_s)
        self.stream_period = 1.0 / float(cfg.stream_hz)
        self.state_timeout = float(cfg.heartbeat_timeout_s)
        self.response_timeout = float(t.response_timeout_s)
        self.retries = int(t.retries)
        self.keepalive_s = float(t.keepalive_s)
        self.keepalive_window_s = float(t.keepalive_window_s)
        self.takeoff_timeout = float(t.takeoff_timeout_s)
        self.land_timeout = float(t.land_timeout_s)
        self.evidence_s = float(t.evidence_s)
        self.motor_stop_s = float(t.motor_stop_s)

    def _open_sockets(self, bind_host: str, local_command_port: int, state_port: int) -> None:
        """Bind the command and state sockets (non-blocking); LinkError when a port is taken."""
        self._host_addr = _resolve(self.host)  # state and replies are accepted only from this address
        try:
            self._cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._cmd_sock.bind((bind_host, int(local_command_port)))
            self._state_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._state_sock.bind((bind_host, int(state_port)))
        except OSError as exc:
            self._close_sockets()
            raise LinkError(
                f"cannot bind the Tello sockets on {bind_host} (state port {state_port}): {exc}; "
                "is another Tello client running?"
            ) from exc
        self._cmd_sock.setblocking(False)
        self._state_sock.setblocking(False)
        #: The local ports actually bound (0 asked for an ephemeral one).
        self.state_port = self._state_sock.getsockname()[1]
        self.local_command_port = self._cmd_sock.getsockname()[1]

    def _init_state(self) -> None:
        """Locks, the command channel's reply queue, the last state, the stream and the counters."""
        self._lock = threading.RLock()  # guards state below
        self._cmd_lock = threading.Lock()  # one command with an answer in flight
        self._reply_cond = threading.Condition()
        self._replies: list[str] = []
        self._awaiting = False
        self._stop = threading.Event()
        self._connected = False
        self._closed = False
        self._state: TelloState | None = None
        self._state_seq = 0
        self._last_state_t: float | None = None
        self._pos_ne = [0.0, 0.0]
        self._flying = False
        self._mode = "disconnected"
        self._last_text = ""
        self._last_motor_time: int | None = None
        self._motor_time_changed_t: float | None = None
        self._cmd: VelocityCommand | None = None
        self._cmd_received_t = -math.inf
        self._zeros_to_send = 0
        self._last_sent_t = -math.inf
        self._last_rc_t = -math.inf
        self._last_mission_t = -math.inf
        self._streaming = False
        #: Counters an operator (or a test) reads.
        self.stats = {
            "state_packets": 0, "malformed_state": 0, "malformed_fields": 0, "malformed_replies": 0,
            "stray_replies": 0, "foreign_packets": 0, "rc_sent": 0, "zero_rc_sent": 0,
            "keepalives": 0, "retries": 0, "timeouts": 0, "commands": 0,
            "foreign_state": 0, "out_of_range_state": 0, "connect_retries": 0,
        }

    # ------------------------------------------------------------------ receiving
    def _receive_loop(self) -> None:
        socks = [self._cmd_sock, self._state_sock]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(socks, [], [], 0.1)
            except (OSError, ValueError):
                return
            for s in ready:
                try:
                    data, addr = s.recvfrom(4096)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    if self._stop.is_set():
                        return
                    continue
                if s is self._cmd_sock:
                    self._on_reply(data, addr)
                else:
                    self._on_state(data, addr)

    @classmethod
    def from_config(cls, config: LinkConfig | None = None, **overrides: Any) -> "TelloLink":
        """A link from the `link` section (tello_* addresses, link.tello timers, expiry, stream rate, and
        heartbeat_timeout_s as the state timeout); keyword overrides (`KEYWORDS`, clock, rc_scale) win."""
        return cls(config=config or LinkConfig(), **overrides)

    # ------------------------------------------------------------------ lifetime
    def _close_sockets(self) -> None:
        for name in ("_cmd_sock", "_state_sock"):
            s = getattr(self, name, None)
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass

    def close(self) -> None:
        """Stop the threads and free the ports (does not land: call land() first)."""
        if self._closed:
            return
        self._stop.set()
        with self._reply_cond:
            self._reply_cond.notify_all()
        for th in self._threads:
            th.join(timeout=2.0)
        self._closed = True
        self._connected = False
        self._close_sockets()

    def __enter__(self) -> "TelloLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _resolve(host: str) -> str:
    """The IPv4 address datagrams from `host` come from (a name is resolved once; unresolvable: kept as given)."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return host
