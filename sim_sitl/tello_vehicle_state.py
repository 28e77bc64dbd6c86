"""The Tello emulator's state packet and video (`TelloVehicle`'s telemetry; see tello_vehicle's docstring).

State frames: pitch/roll/yaw in degrees (yaw from the power-on heading, clockwise); vgx/vgy/vgz in dm/s in
the power-on heading frame (x forward, y right, z down); h = height above take-off, cm; tof = distance to
the floor, cm (10 on the ground); baro in m; agx/agy/agz specific force in 0.001 g.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from drivers.tello import STATE_SPEED_UNIT_M_S, format_state
from sim_sitl.dynamics import GRAVITY, VehicleState

__all__ = ["FrameSource", "TelloTelemetry", "default_frame_source", "wrap_angle"]

FrameSource = Callable[[float, VehicleState], "np.ndarray | None"]


def wrap_angle(a: float) -> float:
    """An angle in [-pi, pi), rad."""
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


class TelloTelemetry:
    """State packet and H.264 video senders of `TelloVehicle` (its state lives on the vehicle)."""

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
                int(round(math.degrees(wrap_angle(st.yaw)))))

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
