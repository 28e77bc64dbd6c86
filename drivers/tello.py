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

- Every velocity command expires (`command_expiry`, 0.5 s): the streamer re-sends only a fresh one and,
  once it is stale, sends `rc 0 0 0 0` (a Tello keeps flying its last `rc`).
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
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping

if TYPE_CHECKING:
    from neo_flight.config import LinkConfig

from drivers.tello_rc import RcScale, rc_to_velocity, velocity_to_rc
from drivers.tello_state import (
    STATE_FLOAT_KEYS,
    STATE_INT_KEYS,
    STATE_SPEED_UNIT_M_S,
    TOF_NO_READING_CM,
    format_state,
    parse_state,
    state_problems,
)
from neo_flight.errors import CommandRejected, InvalidInputError, LinkError, LinkTimeout, NotConnected
from neo_flight.types import Clock, MonotonicClock, Telemetry, VelocityCommand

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
]

log = logging.getLogger(__name__)

TELLO_COMMAND_PORT = 8889
TELLO_STATE_PORT = 8890
TELLO_VIDEO_PORT = 11111
#: connect(): after an `error` answer to `command`, wait this long before asking again, doubling up to the
#: second value (a Tello still booting answers `error`; asking in a hot loop only burns CPU and Wi-Fi).
CONNECT_BACKOFF_S = (0.1, 1.0)
#: Commands whose repetition does no harm (first word, or the whole read command).
_IDEMPOTENT = frozenset({
    "command", "land", "stop", "streamon", "streamoff", "speed", "wifi", "port", "setfps",
    "setbitrate", "setresolution", "mon", "moff", "mdirection", "downvision", "keepalive",
})


def is_idempotent(command: str) -> bool:
    """True when sending `command` twice does what sending it once does."""
    words = command.strip().split()
    if not words:
        return False
    return words[0].endswith("?") or words[0].lower() in _IDEMPOTENT


def _is_refusal(command: str, reply: str) -> bool:
    """An answer that says no: `error ...`, `unknown command`, or anything but `ok` to a control command."""
    low = reply.strip().lower()
    if low.startswith(("error", "unknown", "false")):
        return True
    return not command.strip().split()[0].endswith("?") and low != "ok"


@dataclass(frozen=True)
class TelloState:
    """The last state packet in SI units (body angles rad, speeds m/s, heights m)."""

    t: float
    roll: float
    pitch: float
    yaw: float
    velocity: tuple[float, float, float]
    height: float
    tof: float
    battery: float
    motor_time_s: int
    baro_m: float
    raw: Mapping[str, object]


class TelloLink:
    """`FlightLink` over the Tello SDK. See the module docstring for the rc mapping and the timers."""

    def __init__(
        self,
        host: str = "192.168.10.1",
        command_port: int = TELLO_COMMAND_PORT,
        state_port: int = TELLO_STATE_PORT,
        bind_host: str = "0.0.0.0",
        *,
        local_command_port: int = 0,
        command_expiry: float = 0.5,
        response_timeout: float = 1.0,
        retries: int = 3,
        keepalive_s: float = 5.0,
        keepalive_window_s: float = 10.0,
        stream_hz: float = 10.0,
        takeoff_timeout: float = 20.0,
        land_timeout: float = 20.0,
        state_timeout: float = 1.5,
        evidence_s: float = 2.5,
        motor_stop_s: float = 2.5,
        rc_scale: RcScale | None = None,
        clock: Clock | None = None,
    ) -> None:
        if stream_hz <= 0 or command_expiry <= 0 or response_timeout <= 0 or retries < 0:
            raise InvalidInputError(
                "TelloLink needs stream_hz, command_expiry and response_timeout > 0 and retries >= 0"
            )
        self.host = host
        self.command_port = int(command_port)
        self.command_expiry = float(command_expiry)
        self.response_timeout = float(response_timeout)
        self.retries = int(retries)
        self.keepalive_s = float(keepalive_s)
        self.keepalive_window_s = float(keepalive_window_s)
        self.stream_period = 1.0 / float(stream_hz)
        self.takeoff_timeout = float(takeoff_timeout)
        self.land_timeout = float(land_timeout)
        self.state_timeout = float(state_timeout)
        self.evidence_s = float(evidence_s)
        self.motor_stop_s = float(motor_stop_s)
        self.rc_scale = rc_scale or RcScale()
        self._clock = clock or MonotonicClock()
        self._host_addr = _resolve(host)  # state and replies are accepted only from this address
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
        self._threads = [
            threading.Thread(target=self._receive_loop, name="tello-rx", daemon=True),
            threading.Thread(target=self._stream_loop, name="tello-stream", daemon=True),
        ]
        for th in self._threads:
            th.start()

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

    def _on_reply(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr[1] != self.command_port or addr[0] != self._host_addr:
            self.stats["foreign_packets"] += 1
            return
        try:
            text = data.decode("utf-8").strip()
        except UnicodeDecodeError:
            self.stats["malformed_replies"] += 1
            return
        if not text or not text.isprintable():
            self.stats["malformed_replies"] += 1
            return
        with self._reply_cond:
            if not self._awaiting:
                # A late answer to a command that already timed out: never hand it to the next one.
                self.stats["stray_replies"] += 1
                log.debug("tello: stray reply %r dropped", text)
                return
            self._replies.append(text)
            self._reply_cond.notify_all()

    def _on_state(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr[0] != self._host_addr:
            self.stats["foreign_state"] += 1  # only the drone's host may tell us its state
            if self.stats["foreign_state"] == 1:
                log.warning("tello: state packet from %s:%d dropped (the drone is %s); further ones are counted",
                            addr[0], addr[1], self._host_addr)
            return
        fields, bad = parse_state(data)
        self.stats["malformed_fields"] += bad
        if bad or not fields:
            self.stats["malformed_state"] += 1
        needed = ("h", "bat")
        if not all(k in fields for k in needed):
            return  # too broken to use: counted above, the next packet comes in 0.1 s
        problems = state_problems(fields)
        if problems:
            self.stats["out_of_range_state"] += 1
            if self.stats["out_of_range_state"] == 1:
                log.warning("tello: state packet dropped, %s; further ones are counted", ", ".join(problems))
            return
        now = self._clock.now()
        with self._lock:
            prev = self._state
            f = lambda k, d=0.0: float(fields.get(k, d))  # noqa: E731
            if prev is not None:
                # Fields a corrupted packet lost keep their last value.
                old = prev.raw
                f = lambda k, d=0.0: float(fields.get(k, old.get(k, d)))  # type: ignore[arg-type]  # noqa: E731
            v = (f("vgx") * STATE_SPEED_UNIT_M_S, f("vgy") * STATE_SPEED_UNIT_M_S, f("vgz") * STATE_SPEED_UNIT_M_S)
            if prev is not None and self._last_state_t is not None:
                dt = min(max(0.0, now - self._last_state_t), 0.5)
                self._pos_ne[0] += 0.5 * (v[0] + prev.velocity[0]) * dt
                self._pos_ne[1] += 0.5 * (v[1] + prev.velocity[1]) * dt
            motor_time = int(f("time"))
            if motor_time != self._last_motor_time:
                self._last_motor_time = motor_time
                self._motor_time_changed_t = now
            merged = dict(prev.raw) if prev is not None else {}
            merged.update(fields)
            self._state = TelloState(
                t=now,
                roll=math.radians(f("roll")),
                pitch=math.radians(f("pitch")),
                yaw=math.radians(f("yaw")),
                velocity=v,
                height=f("h") / 100.0,
                tof=f("tof") / 100.0 if f("tof") <= TOF_NO_READING_CM else math.nan,
                battery=f("bat", math.nan),
                motor_time_s=motor_time,
                baro_m=f("baro", math.nan),
                raw=merged,
            )
            self._last_state_t = now
            self._state_seq += 1
            self.stats["state_packets"] += 1
            self._check_motors_stopped(now)

    def _check_motors_stopped(self, now: float) -> None:
        """A flying Tello whose motor timer stopped and that sits at zero height has landed on its own."""
        st = self._state
        if not self._flying or st is None or self._motor_time_changed_t is None:
            return
        if now - self._motor_time_changed_t > self.motor_stop_s and st.height <= 0.1:
            self._flying = False
            self._mode = "landed"
            self._last_text = "Tello landed on its own (auto-land, low battery or emergency)"
            log.warning("tello: %s", self._last_text)

    # ------------------------------------------------------------------ commands
    def _send_raw(self, text: str) -> None:
        try:
            self._cmd_sock.sendto(text.encode("ascii"), (self.host, self.command_port))
        except OSError as exc:
            raise LinkError(f"cannot send {text!r} to the Tello at {self.host}:{self.command_port}: {exc}") from exc
        self._last_sent_t = self._clock.now()

    def _exchange(self, text: str, timeout: float) -> str | None:
        """Send once and wait for one answer; None on timeout. Caller holds `_cmd_lock`."""
        with self._reply_cond:
            self._replies.clear()
            self._awaiting = True
        try:
            self._send_raw(text)
            self.stats["commands"] += 1
            with self._reply_cond:
                self._reply_cond.wait_for(lambda: bool(self._replies) or self._stop.is_set(), timeout=timeout)
                return self._replies.pop(0) if self._replies else None
        finally:
            with self._reply_cond:
                self._awaiting = False

    def send_command(self, text: str, *, timeout: float | None = None, retries: int | None = None) -> str:
        """Send one SDK command and return its answer (`ok` or a value).

        Idempotent commands are re-sent on a timeout or an error answer up to `retries` times;
        others are sent once. Raises `LinkTimeout` (no answer) or `CommandRejected` (an `error` answer).
        """
        self._require_open()
        timeout = self.response_timeout if timeout is None else float(timeout)
        tries = 1 + (self.retries if retries is None else int(retries)) if is_idempotent(text) else 1
        last: str | None = None
        with self._cmd_lock:
            for attempt in range(tries):
                if attempt:
                    self.stats["retries"] += 1
                reply = self._exchange(text, timeout)
                if reply is None:
                    self.stats["timeouts"] += 1
                    continue
                last = reply
                if not _is_refusal(text, reply):
                    return reply
        if last is None:
            raise LinkTimeout(
                f"the Tello at {self.host}:{self.command_port} did not answer {text!r} "
                f"({tries} tries, {timeout:.1f} s each); is this computer on the Tello's Wi-Fi?"
            )
        raise CommandRejected(f"the Tello refused {text!r}: {last!r}", result=None)

    def _require_open(self) -> None:
        if self._closed:
            raise NotConnected("the Tello link is closed; make a new TelloLink")

    def _require_connected(self) -> None:
        self._require_open()
        if not self._connected:
            raise NotConnected("the Tello link is not connected: call connect() first")

    # ------------------------------------------------------------------ FlightLink
    def connect(self, timeout: float = 30.0) -> None:
        """Enter SDK mode (`command`) and wait for the first state packet."""
        self._require_open()
        deadline = self._clock.now() + float(timeout)
        last_exc: LinkError | None = None
        answered = False
        backoff = CONNECT_BACKOFF_S[0]
        while not answered and self._clock.now() < deadline:
            try:
                self.send_command("command", timeout=min(self.response_timeout, max(0.05, deadline - self._clock.now())))
                answered = True
            except LinkError as exc:
                last_exc = exc
                self.stats["connect_retries"] += 1
                if isinstance(exc, CommandRejected):  # an answer, but `error`: wait before asking again
                    self._clock.sleep(max(0.0, min(backoff, deadline - self._clock.now())))
                    backoff = min(2 * backoff, CONNECT_BACKOFF_S[1])
        if not answered:
            raise LinkTimeout(
                f"no Tello answered 'command' at {self.host}:{self.command_port} within {timeout:.0f} s "
                f"({last_exc}); join the Tello's Wi-Fi and check it is switched on"
            ) from last_exc
        while self._clock.now() < deadline:
            with self._lock:
                if self._state is not None:
                    break
            self._clock.sleep(0.02)
        with self._lock:
            if self._state is None:
                raise LinkTimeout(
                    f"the Tello answered but sent no state to port {self.state_port} within {timeout:.0f} s; "
                    "check the firewall lets UDP in on that port"
                )
            self._connected = True
            self._mode = "landed" if not self._flying else "hold"
        self._last_mission_t = self._clock.now()
        log.info("tello: connected to %s:%d", self.host, self.command_port)

    def arm(self, timeout: float = 60.0) -> None:
        """A Tello has no separate arming: check the link and battery; `takeoff` starts the motors."""
        self._require_connected()
        tel = self.telemetry()
        if not tel.link_ok:
            raise LinkTimeout("no Tello state for too long; cannot arm a silent vehicle")
        if math.isfinite(tel.battery) and tel.battery < 10:
            raise CommandRejected(f"Tello battery at {tel.battery:.0f} %: charge it before flying")

    def disarm(self) -> None:
        """On the ground nothing to do (the motors are off); in the air refused: use `land()`."""
        self._require_connected()
        if self._flying:
            raise CommandRejected("refusing to stop the motors in flight: call land() (emergency() cuts them)")

    def emergency(self) -> None:
        """Cut the motors at once (the drone falls). No answer comes."""
        self._require_connected()
        for _ in range(3):  # unanswered: send it more than once against loss
            self._send_raw("emergency")
        with self._lock:
            self._flying = False
            self._cmd = None
            self._mode = "emergency"

    def _evidence_of_motion(self, since_seq: int, motor_time0: int | None) -> bool:
        with self._lock:
            st = self._state
            if st is None or self._state_seq <= since_seq:
                return False
            return st.height > 0.1 or abs(st.velocity[2]) > 0.05 or st.motor_time_s != motor_time0

    def takeoff(self, altitude_m: float) -> None:
        """`takeoff`, then `up`/`down` to `altitude_m` when it differs from where the Tello stopped by > 0.2 m."""
        self._require_connected()
        alt = float(altitude_m)
        if not math.isfinite(alt) or alt <= 0:
            raise InvalidInputError(f"take-off altitude must be a positive number of metres, got {altitude_m!r}")
        self._last_mission_t = self._clock.now()
        with self._lock:
            seq0 = self._state_seq
            mt0 = self._state.motor_time_s if self._state else None
            self._mode = "takeoff"
            self._cmd = None
        tries = 1 + self.retries
        reply: str | None = None
        for attempt in range(tries):
            with self._cmd_lock:
                reply = self._exchange("takeoff", self.evidence_s)
            if reply is not None and not _is_refusal("takeoff", reply):
                break
            if self._evidence_of_motion(seq0, mt0):
                reply = self._wait_for_answer_or_height(alt)
                break
            if reply is not None and attempt == tries - 1:
                self._mode = "landed"
                raise CommandRejected(f"the Tello refused 'takeoff': {reply!r}")
            self.stats["retries"] += 1
            log.warning("tello: takeoff not started (%s); sending it again", reply or "no answer")
        else:
            self._mode = "landed"
            raise LinkTimeout("the Tello neither answered 'takeoff' nor started its motors")
        with self._lock:
            self._flying = True
            self._mode = "hold"
            self._motor_time_changed_t = self._clock.now()
        height = self.telemetry().altitude
        delta_cm = int(round((alt - height) * 100))
        if abs(delta_cm) >= 20:
            self._climb(min(500, abs(delta_cm)) * (1 if delta_cm > 0 else -1))

    def _climb(self, delta_cm: int) -> None:
        """`up`/`down` (not idempotent): re-sent only while the state shows the height has not moved."""
        move = f"up {delta_cm}" if delta_cm > 0 else f"down {-delta_cm}"
        h0 = self.telemetry().altitude
        target = h0 + delta_cm / 100.0
        budget = abs(delta_cm) / 100.0 / 0.2 + 5.0  # generous: a Tello climbs at >= 0.2 m/s
        for attempt in range(1 + self.retries):
            with self._cmd_lock:
                reply = self._exchange(move, self.evidence_s)
            if reply is not None and not _is_refusal(move, reply):
                return
            if reply is not None and attempt == self.retries:
                raise CommandRejected(f"the Tello refused {move!r}: {reply!r}")
            st = self.state
            sign = 1.0 if delta_cm > 0 else -1.0
            # Evidence counts only in the commanded direction (vgz is + down): a vehicle still settling
            # after its take-off must not pass for one executing the move.
            if st is not None and (sign * (st.height - h0) > 0.05 or -sign * st.velocity[2] > 0.05):
                # It is moving: the answer was lost (or is still to come); wait for the height.
                deadline = self._clock.now() + budget
                while self._clock.now() < deadline:
                    st = self.state
                    if st is not None and abs(st.height - target) < 0.1 and abs(st.velocity[2]) < 0.05:
                        return
                    self._clock.sleep(0.05)
                raise LinkTimeout(f"the Tello did not reach {target:.2f} m after {move!r}")
            self.stats["retries"] += 1
        raise LinkTimeout(f"the Tello neither answered {move!r} nor moved")

    def _wait_for_answer_or_height(self, alt: float) -> str:
        """Takeoff started but its answer was lost: wait until the climb ends."""
        deadline = self._clock.now() + self.takeoff_timeout
        while self._clock.now() < deadline:
            with self._lock:
                st = self._state
            if st is not None and st.height > 0.3 and abs(st.velocity[2]) < 0.05:
                return "ok"
            self._clock.sleep(0.05)
        raise LinkTimeout(f"the Tello's take-off did not end within {self.takeoff_timeout:.0f} s")

    @classmethod
    def from_config(cls, config: "LinkConfig | None" = None, *, clock: Clock | None = None) -> "TelloLink":
        """A link from the `link` section (tello_host, tello_command_port, tello_state_port, expiry)."""
        from neo_flight.config import LinkConfig

        c = config or LinkConfig()
        return cls(c.tello_host, c.tello_command_port, c.tello_state_port, c.tello_bind_host,
                   command_expiry=c.command_expiry_s, stream_hz=c.stream_hz,
                   state_timeout=c.heartbeat_timeout_s, clock=clock)

    def send_velocity(self, cmd: VelocityCommand) -> None:
        """Fly this body-FRD velocity until it expires (`command_expiry` after `cmd.t`, or after now)."""
        self._require_connected()
        if not isinstance(cmd, VelocityCommand):
            raise InvalidInputError(f"send_velocity takes a VelocityCommand, got {type(cmd).__name__}")
        now = self._clock.now()
        with self._lock:
            self._cmd = cmd
            self._cmd_received_t = cmd.t if cmd.t is not None else now
            self._last_mission_t = now
            if self._flying:
                self._mode = "velocity"
        self._stream_once(now, immediate=True)

    def hold(self) -> None:
        """Stop and hover: `rc 0 0 0 0` now, then `stop` (answered; hovers at any time in SDK 2.0)."""
        self._require_connected()
        with self._lock:
            self._cmd = None
            self._zeros_to_send = 3
            self._last_mission_t = self._clock.now()
            if self._flying:
                self._mode = "hold"
        self._stream_once(self._clock.now())
        if self._flying:
            try:
                self.send_command("stop")
            except LinkError as exc:  # rc 0 already stops it; an old firmware may not know `stop`
                log.warning("tello: 'stop' failed (%s); hovering on rc 0 0 0 0", exc)

    def land(self) -> None:
        """Land where it is (answered when it touches down)."""
        self._require_connected()
        with self._lock:
            self._cmd = None
            self._zeros_to_send = 3
            self._mode = "land"
        self._stream_once(self._clock.now())
        try:
            self.send_command("land", timeout=self.land_timeout / (1 + self.retries))
        except LinkError:
            # The answer may be what was lost: a Tello at zero height with its motor timer stopped has landed.
            if not self._wait_landed(2.0 + self.evidence_s):
                raise
        with self._lock:
            self._flying = False
            self._mode = "landed"

    def _wait_landed(self, seconds: float) -> bool:
        deadline = self._clock.now() + seconds
        while self._clock.now() < deadline:
            with self._lock:
                st, changed = self._state, self._motor_time_changed_t
            now = self._clock.now()
            if st is not None and st.height <= 0.1 and changed is not None and now - changed > min(1.5, self.motor_stop_s):
                return True
            self._clock.sleep(0.05)
        return False

    def rtl(self) -> None:
        """A Tello cannot return home (no GPS): it lands where it is."""
        log.warning("tello: no return-to-launch on a Tello; landing in place")
        self._last_text = "RTL asked: a Tello lands in place"
        self.land()

    def send_text(self, text: str, severity: str = "info") -> None:
        """A Tello has no ground-station text channel: the text is logged."""
        level = {"emergency": logging.CRITICAL, "alert": logging.CRITICAL, "critical": logging.CRITICAL,
                 "error": logging.ERROR, "warning": logging.WARNING}.get(severity, logging.INFO)
        log.log(level, "tello text (%s): %s", severity, text)

    def telemetry(self) -> Telemetry:
        """The latest state as a `Telemetry` (position dead-reckoned; see the module docstring)."""
        now = self._clock.now()
        with self._lock:
            st = self._state
            if self._connected:
                self._check_motors_stopped(now)
            age = math.inf if self._last_state_t is None else max(0.0, now - self._last_state_t)
            if st is None:
                return Telemetry(t=now, armed=False, mode=self._mode, position=(0.0, 0.0, 0.0), altitude=0.0,
                                 velocity=(0.0, 0.0, 0.0), attitude=(0.0, 0.0, 0.0), battery=math.nan,
                                 heartbeat_age=age, link_ok=False, last_status_text=self._last_text,
                                 landed=True)
            return Telemetry(
                t=now,
                armed=self._flying,
                mode=self._mode,
                position=(self._pos_ne[0], self._pos_ne[1], -st.height),
                altitude=st.height,
                velocity=st.velocity,
                attitude=(st.roll, st.pitch, st.yaw),
                battery=st.battery,
                heartbeat_age=age,
                link_ok=self._connected and age <= self.state_timeout,
                last_status_text=self._last_text,
                landed=not self._flying and st.height <= 0.1,
            )

    @property
    def state(self) -> TelloState | None:
        """The last parsed state packet."""
        with self._lock:
            return self._state

    # ------------------------------------------------------------------ streaming and keep-alive
    def _stream_loop(self) -> None:
        while not self._stop.wait(self.stream_period):
            if not self._connected:
                continue
            now = self._clock.now()
            try:
                self._stream_once(now)
                self._keepalive(now)
            except LinkError as exc:  # a send failing (network down) must not kill the streamer
                log.warning("tello streamer: %s", exc)

    def _stream_once(self, now: float, *, immediate: bool = False) -> None:
        with self._lock:
            cmd, t0 = self._cmd, self._cmd_received_t
            if cmd is not None and not self._flying:
                self._cmd = None  # on the ground sticks do nothing; never replay them after takeoff
                cmd = None
            if cmd is not None and now - t0 <= self.command_expiry:
                if immediate and now - self._last_rc_t < 0.5 * self.stream_period:
                    return  # the mission calls faster than we stream: the streamer sends the newest
                sticks = velocity_to_rc(cmd, self.rc_scale)
                self._streaming = True
            else:
                if cmd is not None:
                    log.info("tello: velocity command expired (%.2f s old): rc 0 0 0 0", now - t0)
                    self._cmd = None
                    self._zeros_to_send = max(self._zeros_to_send, 3)
                    if self._flying:
                        self._mode = "hold"
                if self._streaming:
                    self._zeros_to_send = max(self._zeros_to_send, 3)
                self._streaming = False
                if self._zeros_to_send <= 0:
                    return
                # A few zeros, not one: rc gets no answer, so a lost zero would leave the Tello moving.
                self._zeros_to_send -= 1
                sticks = (0, 0, 0, 0)
                self.stats["zero_rc_sent"] += 1
            self._last_rc_t = now
        self._send_raw("rc {} {} {} {}".format(*sticks))
        self.stats["rc_sent"] += 1

    def _keepalive(self, now: float) -> None:
        if self.keepalive_s <= 0 or now - self._last_sent_t < self.keepalive_s:
            return
        if now - self._last_mission_t > self.keepalive_window_s:
            return  # the mission stopped talking to us: let the Tello's own timeout decide
        if not self._cmd_lock.acquire(blocking=False):
            return  # a command is in flight: that resets the Tello's timer too
        try:
            reply = self._exchange("command", self.response_timeout)
            self.stats["keepalives"] += 1
            if reply is None:
                log.warning("tello: keep-alive unanswered")
        finally:
            self._cmd_lock.release()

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
