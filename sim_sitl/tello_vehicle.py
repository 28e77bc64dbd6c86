"""`TelloVehicle`: a Tello SDK 2.0 emulator over UDP, flying the shared multicopter model.

It answers on `host:command_port` as a Tello answers on 192.168.10.1:8889: `error` to everything before
`command`; then `ok` / `error ...` / values; `rc` and `emergency` unanswered; `takeoff`, `land` and moves
answered when they finish. Once in SDK mode it sends its state at `state_hz` (10 Hz) to the client's IP
on `state_port`, from the command socket, as `key:value;` pairs ending in CRLF; with `video_port` set,
`streamon` starts raw H.264 (PyAV/libx264) from `frame_source` to the client's IP on that port.

It lands by itself when no command came for `auto_land_s` (a Tello's 15 s safety landing) or when the
battery is critical. `step(dt)` runs it in lockstep; `start()` runs it in real time on a thread.
Every timer is a parameter so tests shorten it. The commands live in `tello_vehicle_commands`, the
state packet (its frames and units) and the video in `tello_vehicle_state`.
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
from collections import deque

from drivers.tello import RcScale
from neo_flight.errors import InvalidInputError
from neo_flight.types import Clock, MonotonicClock
from sim_sitl.dynamics import MulticopterModel, VehicleParams, VehicleState
from sim_sitl.tello_vehicle_commands import TelloCommands, _Pending
from sim_sitl.tello_vehicle_state import FrameSource, TelloTelemetry, default_frame_source, wrap_angle

__all__ = ["TelloVehicle", "TELLO_PARAMS", "serve", "default_frame_source"]

log = logging.getLogger(__name__)

#: A Tello-sized quad: quick, slow (SDK speeds up to 1 m/s for moves), ~13 min of hover on a battery.
TELLO_PARAMS = VehicleParams(
    velocity_tau_s=0.3,
    climb_tau_s=0.25,
    max_accel_h=4.0,
    max_speed_h=8.0,
    max_climb=1.5,
    max_descent=1.5,
    max_yaw_rate=math.radians(200.0),
    takeoff_speed=1.0,
    land_speed=0.5,
    position_gain=1.5,
    position_speed=1.0,
    hover_drain_pct_s=100.0 / 780.0,
    speed_drain_pct_s_per_mps=0.02,
    idle_drain_pct_s=0.01,
)


class TelloVehicle(TelloCommands, TelloTelemetry):
    """A simulated Tello. See the module docstring."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        command_port: int = 0,
        state_port: int = 8890,
        *,
        video_port: int | None = None,
        auto_land_s: float = 15.0,
        params: VehicleParams | None = None,
        clock: Clock | None = None,
        takeoff_height_m: float = 0.8,
        state_hz: float = 10.0,
        frame_source: FrameSource | None = None,
        video_fps: float = 30.0,
        video_size: tuple[int, int] = (960, 720),
        rc_scale: RcScale | None = None,
        low_battery_pct: float = 10.0,
        critical_battery_pct: float = 3.0,
        tick_s: float = 0.01,
    ) -> None:
        if auto_land_s <= 0 or state_hz <= 0 or takeoff_height_m <= 0 or video_fps <= 0:
            raise InvalidInputError("auto_land_s, state_hz, takeoff_height_m and video_fps must be positive")
        self.params = params or TELLO_PARAMS
        self.model = MulticopterModel(self.params)
        self.auto_land_s = float(auto_land_s)
        self.takeoff_height_m = float(takeoff_height_m)
        self.state_period = 1.0 / float(state_hz)
        self.video_port = video_port
        self.video_period = 1.0 / float(video_fps)
        self.video_size = (int(video_size[0]), int(video_size[1]))
        self.frame_source = frame_source
        self.rc_scale = rc_scale or RcScale()
        self.low_battery_pct = float(low_battery_pct)
        self.critical_battery_pct = float(critical_battery_pct)
        self.tick_s = float(tick_s)
        self._clock = clock or MonotonicClock()
        self.sock = _bound_udp(host, int(command_port))
        self.host = host
        self.command_port = self.sock.getsockname()[1]
        #: Where the state goes: the client's IP on this port (settable, as the EDU `port` command does).
        self.state_port = int(state_port)
        self.client: tuple[str, int] | None = None
        self.sdk_mode = False
        self.streaming = False
        self.speed_cm_s = 100
        self.phase = "ground"  # ground | takeoff | flying | moving | landing | falling
        self.events: list[tuple[float, str]] = []
        self.stats = {"commands": 0, "rc": 0, "errors": 0, "malformed": 0, "state_sent": 0,
                      "video_frames": 0, "auto_lands": 0}
        #: The last 500 commands received, as (t, text).
        self.received: deque[tuple[float, str]] = deque(maxlen=500)
        self._init_runtime()

    def _init_runtime(self) -> None:
        """The private bookkeeping: the pending command, timers, motion history, video, thread."""
        self._pending: _Pending | None = None
        self._last_cmd_t = 0.0
        self._next_state_t = 0.0
        self._next_frame_t = 0.0
        self._motor_time = 0.0
        self._prev_vel = (0.0, 0.0, 0.0)
        self._accel = (0.0, 0.0, 0.0)
        self._video = None
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # ------------------------------------------------------------------ public
    @property
    def t(self) -> float:
        return self.model.t

    @property
    def state(self) -> VehicleState:
        with self._lock:
            return self.model.state

    @property
    def flying(self) -> bool:
        return self.phase in ("takeoff", "flying", "moving", "landing")

    @property
    def battery(self) -> float:
        return self.model.state.battery_pct

    def step(self, dt: float) -> VehicleState:
        """Handle every datagram waiting, advance the model by dt, then send what is due."""
        with self._lock:
            self._drain()
            state = self.model.step(dt)
            self._after_step(max(dt, 1e-9), state)
            return self.model.state

    def start(self) -> "TelloVehicle":
        """Run in real time on a thread (commands answered within `tick_s`)."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="tello-vehicle", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self.stop()
        if self._video is not None:
            self._video.close()
            self._video = None
        self.sock.close()

    def __enter__(self) -> "TelloVehicle":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        last = self._clock.now()
        while not self._stop.is_set():
            try:
                select.select([self.sock], [], [], self.tick_s)
            except (OSError, ValueError):
                return
            now = self._clock.now()
            dt, last = now - last, now
            try:
                self.step(min(dt, 0.2))
            except OSError:
                if self._stop.is_set():
                    return
                log.exception("tello vehicle: socket error")

    def _drain(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self._handle(data, addr)

    def _reply(self, text: str, addr: tuple[str, int]) -> None:
        if text.startswith("error") or text.startswith("unknown"):
            self.stats["errors"] += 1
        try:
            self.sock.sendto(text.encode("ascii"), addr)
        except OSError:
            pass

    def _event(self, text: str) -> None:
        self.events.append((self.t, text))
        log.info("tello vehicle t=%.2f: %s", self.t, text)

    # ------------------------------------------------------------------ time passing
    def _after_step(self, dt: float, st: VehicleState) -> None:
        v = st.velocity
        self._accel = tuple((v[i] - self._prev_vel[i]) / dt for i in range(3))
        self._prev_vel = v
        if st.armed:
            self._motor_time += dt
        self._progress(st)
        if self.flying and self.phase != "landing":
            if self._pending is None and self.t - self._last_cmd_t > self.auto_land_s:
                self.stats["auto_lands"] += 1
                self._begin_land(f"auto-land: no command for {self.auto_land_s:.1f} s")
            elif st.battery_pct <= self.critical_battery_pct:
                self._pending = None
                self._begin_land(f"auto-land: battery {st.battery_pct:.0f} %")
        if self.phase == "falling" and st.on_ground:
            self.phase = "ground"
        if self.sdk_mode and self.client is not None and self.t >= self._next_state_t:
            self._next_state_t = max(self._next_state_t + self.state_period, self.t)
            self._send_state(st)
        if (self.streaming and self.video_port and self.client is not None
                and self.t >= self._next_frame_t):
            self._next_frame_t = max(self._next_frame_t + self.video_period, self.t)
            self._send_frame(st)

    def _progress(self, st: VehicleState) -> None:
        p = self._pending
        if self.phase == "takeoff" and st.control == "hold" and abs(st.velocity[2]) < 0.1:
            self.phase = "flying"
            self._finish("ok")
        elif self.phase == "landing" and st.on_ground:
            self.model.disarm()
            self.phase = "ground"
            self._event("landed")
            if p is not None and p.kind == "land":
                self._finish("ok")
        elif self.phase == "moving" and p is not None:
            if p.kind == "move":
                err = math.dist(st.position, p.target)
                done = err < 0.05 and math.hypot(*st.velocity) < 0.1
            else:
                done = abs(wrap_angle(p.target[0] - st.yaw)) < math.radians(2.0) and abs(st.yaw_rate) < 0.1
            if done:
                self.model.hold()
                self.phase = "flying"
                self._finish("ok")

    def _finish(self, answer: str) -> None:
        p, self._pending = self._pending, None
        self._last_cmd_t = self.t  # the 15 s count starts when a command has been executed
        if p is not None:
            for addr in p.addrs:
                self._reply(answer, addr)

def _bound_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to (host, port), closed again when the bind fails."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


def serve(host: str = "127.0.0.2", command_port: int = 8889, state_port: int = 8890,
          video_port: int | None = 11111, stop: threading.Event | None = None, **kwargs: object) -> None:
    """Run a Tello emulator in real time until `stop` is set (or Ctrl-C), for any Tello client."""
    stop = stop or threading.Event()
    with TelloVehicle(host, command_port, state_port, video_port=video_port, **kwargs).start() as vehicle:  # type: ignore[arg-type]
        log.info("Tello emulator on %s:%d (state to port %d)", host, vehicle.command_port, state_port)
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
