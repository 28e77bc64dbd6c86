"""The Tello's state packets as telemetry: SI units, a dead-reckoned position, landing on its own detected.

The state arrives on UDP 8890 as `key:value;` pairs (drivers/tello_state.py parses and range-checks them); only
the drone's own address may send it. The Tello has no position sensor outside mission pads, so the NED position
is dead-reckoned from vgx/vgy (takeoff-heading frame, drifts) with down = -h; `armed` means the motors run.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Mapping

from drivers.tello_state import STATE_SPEED_UNIT_M_S, TOF_NO_READING_CM, parse_state, state_problems
from neo_flight.types import Telemetry

__all__ = ["TelloState", "StateMixin"]

log = logging.getLogger("drivers.tello")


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



class StateMixin:
    """Receive side of `TelloLink` (state lives on the link; see its __init__)."""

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
