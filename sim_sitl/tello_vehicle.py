"""`TelloVehicle`: a Tello SDK 2.0 emulator over UDP, flying the shared multicopter model.

It answers on `host:command_port` as a Tello answers on 192.168.10.1:8889: `error` to everything before
`command`; then `ok` / `error ...` / values; `rc` and `emergency` unanswered; `takeoff`, `land` and moves
answered when they finish. Once in SDK mode it sends its state at `state_hz` (10 Hz) to the client's IP
on `state_port`, from the command socket, as `key:value;` pairs ending in CRLF; with `video_port` set,
`streamon` starts raw H.264 (PyAV/libx264) from `frame_source` to the client's IP on that port.

It lands by itself when no command came for `auto_land_s` (a Tello's 15 s safety landing) or when the
battery is critical. `step(dt)` runs it in lockstep; `start()` runs it in real time on a thread.
Every timer is a parameter so tests shorten it.

Frames of the state: pitch/roll/yaw in degrees (yaw from the power-on heading, clockwise); vgx/vgy/vgz
in dm/s in the power-on heading frame (x forward, y right, z down); h = height above take-off, cm;
tof = distance to the floor, cm (10 on the ground); baro in m; agx/agy/agz specific force in 0.001 g.
"""
from __future__ import annotations

import logging
import math
import select
import socket
import threading
from collections import deque
from dataclasses import replace
from typing import Callable

import numpy as np

from drivers.tello import (
    STATE_SPEED_UNIT_M_S,
    RcScale,
    format_state,
    rc_to_velocity,
)
from neo_flight.errors import InvalidInputError
from neo_flight.types import Clock, MonotonicClock
from sim_sitl.dynamics import GRAVITY, MulticopterModel, VehicleParams, VehicleState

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

FrameSource = Callable[[float, VehicleState], "np.ndarray | None"]

_MOVES = {"up": (0.0, 0.0, -1.0), "down": (0.0, 0.0, 1.0), "left": (0.0, -1.0, 0.0),
          "right": (0.0, 1.0, 0.0), "forward": (1.0, 0.0, 0.0), "back": (-1.0, 0.0, 0.0)}


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def default_frame_source(width: int = 960, height: int = 720) -> FrameSource:
    """A synthetic picture that moves with the vehicle's yaw and shows the time (no renderer needed)."""
    xs = np.arange(width, dtype=np.float32)[None, :]
    ys = np.arange(height, dtype=np.float32)[:, None]

    def source(t: float, state: VehicleState) -> np.ndarray:
        shift = state.yaw / (2 * math.pi) * width
        img = np.empty((height, width, 3), np.uint8)
        img[..., 0] = ((xs + shift) * 0.5 % 256).astype(np.uint8)
        img[..., 1] = (ys * 0.35 % 256).astype(np.uint8)
        img[..., 2] = int(t * 40) % 256
        return img

    return source


class _Pending:
    """A command answered when it finishes."""

    def __init__(self, kind: str, addr: tuple[str, int], target: tuple | None = None) -> None:
        self.kind = kind
        self.addrs = [addr]
        self.target = target


class TelloVehicle:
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
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, int(command_port)))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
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

    # ------------------------------------------------------------------ commands
    def _handle(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            text = data.decode("ascii").strip()
        except UnicodeDecodeError:
            text = ""
        if not text or not text.isprintable():
            self.stats["malformed"] += 1
            self._reply("error", addr)
            return
        words = text.split()
        name, args = words[0].lower(), words[1:]
        self.stats["commands"] += 1
        self.received.append((self.t, text))
        if name == "command":
            self.sdk_mode = True
            self.client = addr
            self._last_cmd_t = self.t
            self._reply("ok", addr)
            return
        if not self.sdk_mode:
            self._reply("error", addr)
            return
        self.client = addr
        self._last_cmd_t = self.t
        if name == "rc":
            self._rc(args)
            return
        if name == "emergency":
            self.model.disarm()
            self.phase = "falling" if not self.model.state.on_ground else "ground"
            self._pending = None
            self._event("emergency: motors stopped")
            return
        answer = self._command(name, args, addr)
        if answer is not None:
            self._reply(answer, addr)

    def _rc(self, args: list[str]) -> None:
        try:
            sticks = [int(round(float(a))) for a in args]
            if len(sticks) != 4 or any(abs(s) > 100 for s in sticks):
                raise ValueError(args)
        except ValueError:
            self.stats["malformed"] += 1
            return  # a Tello answers nothing to rc, not even to a bad one
        self.stats["rc"] += 1
        if self.phase != "flying":
            return  # sticks do nothing on the ground, during take-off, landing or a move
        vx, vy, vz, yr = rc_to_velocity(*sticks, scale=self.rc_scale)
        self.model.set_velocity_body(vx, vy, vz, yr)

    def _command(self, name: str, args: list[str], addr: tuple[str, int]) -> str | None:
        st = self.model.state
        if name.endswith("?"):
            return self._read(name, st)
        if name == "takeoff":
            if self.flying:
                if self._pending is not None and self._pending.kind == "takeoff":
                    self._pending.addrs.append(addr)  # a repeat while climbing: answer both at the end
                    return None
                return "error Already flying"
            if st.battery_pct < self.low_battery_pct:
                return "error Not enough battery"
            self.model.arm()
            self.model.takeoff(self.takeoff_height_m)
            self.phase = "takeoff"
            self._pending = _Pending("takeoff", addr)
            self._event("takeoff")
            return None
        if name == "land":
            if not self.flying:
                return "ok"  # already down: landing twice is landing
            if self._pending is not None and self._pending.kind == "land":
                self._pending.addrs.append(addr)
                return None
            self._begin_land("land")
            self._pending = _Pending("land", addr)
            return None
        if name == "stop":
            if self.phase in ("flying", "moving"):
                self._pending = None
                self.phase = "flying"
                self.model.hold()
            return "ok"
        if name in ("streamon", "streamoff"):
            self.streaming = name == "streamon"
            return "ok"
        if name == "speed":
            v = _int_arg(args, 10, 100)
            if v is None:
                return "error"
            self.speed_cm_s = v
            self.model.params = replace(self.model.params, position_speed=v / 100.0)
            return "ok"
        if name == "port" and len(args) == 2:
            sp, vp = _int_arg(args[:1], 1, 65535), _int_arg(args[1:], 1, 65535)
            if sp is None or vp is None:
                return "error"
            self.state_port, self.video_port = sp, vp
            return "ok"
        if name in _MOVES or name in ("cw", "ccw"):
            return self._move(name, args, addr, st)
        if name in ("keepalive", "motoron", "motoroff", "mon", "moff", "setfps", "setbitrate",
                    "setresolution", "downvision", "mdirection"):
            return "ok"
        return f"unknown command: {' '.join([name] + args)}"

    def _move(self, name: str, args: list[str], addr: tuple[str, int], st: VehicleState) -> str | None:
        if self.phase != "flying":
            return "error Not joystick" if self.phase == "moving" else "error Motor stop"
        if name in ("cw", "ccw"):
            deg = _int_arg(args, 1, 3600)
            if deg is None:
                return "error"
            yaw = st.yaw + math.radians(deg if name == "cw" else -deg)
            self.model.set_position_target(*st.position, yaw=yaw)
            self._pending = _Pending("turn", addr, target=(_wrap(yaw),))
        else:
            cm = _int_arg(args, 20, 500)
            if cm is None:
                return "error"
            f, r, d = (c * cm / 100.0 for c in _MOVES[name])
            cy, sy = math.cos(st.yaw), math.sin(st.yaw)
            n, e, dd = st.position
            target = (n + cy * f - sy * r, e + sy * f + cy * r, min(dd + d, st.ground_d))
            self.model.set_position_target(*target)
            self._pending = _Pending("move", addr, target=target)
        self.phase = "moving"
        return None

    def _read(self, name: str, st: VehicleState) -> str:
        alt_cm = max(0, int(round(st.altitude * 100)))
        values = {
            "battery?": str(int(st.battery_pct)),
            "speed?": str(self.speed_cm_s),
            "time?": str(int(self._motor_time)),
            "height?": str(alt_cm),
            "tof?": f"{self._tof_cm(st) * 10}mm",
            "temp?": str(int(self._temps()[1])),
            "baro?": f"{self._baro(st):.2f}",
            "sdk?": "20",
            "sn?": "0TQZEMU00000001",
            "wifi?": "90",
            "active?": "ok",
            "attitude?": "pitch:{};roll:{};yaw:{};".format(*self._attitude_deg(st)),
            "acceleration?": "agx:{:.2f};agy:{:.2f};agz:{:.2f};".format(*self._accel_mg(st)),
        }
        return values.get(name, f"unknown command: {name}")

    def _begin_land(self, why: str) -> None:
        self.model.land()
        self.phase = "landing"
        self._event(why)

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
                done = abs(_wrap(p.target[0] - st.yaw)) < math.radians(2.0) and abs(st.yaw_rate) < 0.1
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

    # ------------------------------------------------------------------ state and video
    @staticmethod
    def _tof_cm(st: VehicleState) -> int:
        return int(round(st.altitude * 100)) + 10

    def _temps(self) -> tuple[int, int]:
        warm = min(25.0, self._motor_time / 20.0)
        return int(58 + warm), int(60 + warm)

    @staticmethod
    def _baro(st: VehicleState) -> float:
        return 100.0 + st.altitude

    @staticmethod
    def _attitude_deg(st: VehicleState) -> tuple[int, int, int]:
        return (int(round(math.degrees(st.pitch))), int(round(math.degrees(st.roll))),
                int(round(math.degrees(_wrap(st.yaw)))))

    def _accel_mg(self, st: VehicleState) -> tuple[float, float, float]:
        an, ae, ad = self._accel if not st.on_ground else (0.0, 0.0, 0.0)
        cy, sy = math.cos(st.yaw), math.sin(st.yaw)
        f = (cy * an + sy * ae, -sy * an + cy * ae, ad - GRAVITY)  # specific force, body-yaw frame
        return tuple(1000.0 * c / GRAVITY for c in f)  # type: ignore[return-value]

    def state_fields(self, st: VehicleState | None = None) -> dict[str, object]:
        """The state packet's fields, in the order a Tello sends them."""
        st = st or self.model.state
        pitch, roll, yaw = self._attitude_deg(st)
        templ, temph = self._temps()
        ag = self._accel_mg(st)
        unit = STATE_SPEED_UNIT_M_S
        return {
            "mid": -2, "x": -200, "y": -200, "z": -200, "mpry": (0, 0, 0),
            "pitch": pitch, "roll": roll, "yaw": yaw,
            "vgx": int(round(st.velocity[0] / unit)), "vgy": int(round(st.velocity[1] / unit)),
            "vgz": int(round(st.velocity[2] / unit)),
            "templ": templ, "temph": temph, "tof": self._tof_cm(st),
            "h": max(0, int(round(st.altitude * 100))), "bat": int(st.battery_pct),
            "baro": float(self._baro(st)), "time": int(self._motor_time),
            "agx": ag[0], "agy": ag[1], "agz": ag[2],
        }

    def _send_state(self, st: VehicleState) -> None:
        assert self.client is not None
        try:
            self.sock.sendto(format_state(self.state_fields(st)).encode("ascii"), (self.client[0], self.state_port))
            self.stats["state_sent"] += 1
        except OSError:
            pass

    def _send_frame(self, st: VehicleState) -> None:
        assert self.client is not None and self.video_port
        if self._video is None:
            from sim_sitl.h264 import H264UdpSender

            w, h = self.video_size
            self._video = H264UdpSender((self.client[0], int(self.video_port)), w, h,
                                        fps=1.0 / self.video_period, gop=30)
            if self.frame_source is None:
                self.frame_source = default_frame_source(w, h)
        self._video.address = (self.client[0], int(self.video_port))
        image = self.frame_source(self.t, st)
        if image is not None:
            self._video.send(image)
            self.stats["video_frames"] += 1


def _int_arg(args: list[str], lo: int, hi: int) -> int | None:
    if len(args) != 1:
        return None
    try:
        v = int(args[0])
    except ValueError:
        return None
    return v if lo <= v <= hi else None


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
