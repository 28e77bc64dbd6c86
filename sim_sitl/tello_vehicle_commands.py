"""The Tello emulator's SDK 2.0 command handling (`TelloVehicle`'s commands; see tello_vehicle's docstring).

`error` to everything before `command`; then `ok` / `error ...` / values; `rc` and `emergency` go
unanswered; `takeoff`, `land` and moves are answered when they finish (`_Pending`).
"""
from __future__ import annotations

import math
from dataclasses import replace

from drivers.tello import rc_to_velocity
from sim_sitl.dynamics import VehicleState
from sim_sitl.tello_vehicle_state import wrap_angle

__all__ = ["TelloCommands"]

_MOVES = {"up": (0.0, 0.0, -1.0), "down": (0.0, 0.0, 1.0), "left": (0.0, -1.0, 0.0),
          "right": (0.0, 1.0, 0.0), "forward": (1.0, 0.0, 0.0), "back": (-1.0, 0.0, 0.0)}


class _Pending:
    """A command answered when it finishes."""

    def __init__(self, kind: str, addr: tuple[str, int], target: tuple | None = None) -> None:
        self.kind = kind
        self.addrs = [addr]
        self.target = target


class TelloCommands:
    """SDK command handlers of `TelloVehicle` (its state lives on the vehicle)."""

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
            self._pending = _Pending("turn", addr, target=(wrap_angle(yaw),))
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


def _int_arg(args: list[str], lo: int, hi: int) -> int | None:
    if len(args) != 1:
        return None
    try:
        v = int(args[0])
    except ValueError:
        return None
    return v if lo <= v <= hi else None
