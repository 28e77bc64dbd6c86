"""MAVProxy (a real ground station, `pip install MAVProxy`) flies `neo-flight sitl mavlink`: GUIDED, arm,
take-off, land. MAVProxy runs `--non-interactive --cmd` (no standard input in CI); its `--cmd` runs
before it knows the vehicle type, so modes go by number (4 = GUIDED, 9 = LAND): by name, `mode GUIDED`
would go out with ArduPlane's 15 (AUTOTUNE on a copter), see ../shared/sitl/README.md. The landing is
delayed with MAVProxy's own `repeat add 10 mode 9`. An observer on MAVProxy's `--out` checks."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

from drivers.mavlink import mavutil


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill(p: subprocess.Popen) -> str:
    try:
        os.killpg(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        out = p.communicate(timeout=5)[0]
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out = p.communicate(timeout=5)[0]
    return (out or b"").decode("utf-8", "replace")


class Observer:
    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        self.alt = 0.0
        self.armed = False
        self.mode = None

    def until(self, pred, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "GLOBAL_POSITION_INT":
                self.alt = m.relative_alt / 1000.0
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & 128)
                self.mode = m.custom_mode
            if pred():
                return True
        return False


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.long
def test_mavproxy_guided_arm_takeoff_land(tmp_path):
    mavproxy = shutil.which("mavproxy.py")
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    veh_port, obs_port = _free_tcp_port(), _free_udp_port()
    vehicle = subprocess.Popen([sys.executable, "-m", "neo_flight.cli", "sitl", "mavlink", "--mavlink",
                                f"tcpin:127.0.0.1:{veh_port}", "--time-to-ready", "1", "--airframe", "generic"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    obs = Observer(obs_port)
    time.sleep(1.5)  # the vehicle listens
    gcs = subprocess.Popen([mavproxy, "--master", f"tcp:127.0.0.1:{veh_port}", "--out", f"udpout:127.0.0.1:{obs_port}",
                            "--non-interactive", "--cmd", "mode 4; arm throttle; takeoff 2; repeat add 10 mode 9"],
                           cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                           start_new_session=True)
    text = ""
    try:
        up = obs.until(lambda: obs.armed and obs.mode == 4 and obs.alt > 1.8, 10.0)
        down = up and obs.until(lambda: obs.mode == 9 and not obs.armed and obs.alt < 0.1, 30.0)
    finally:
        text = _kill(gcs)
        obs.conn.close()
        _kill(vehicle)
    assert up, f"GUIDED, armed, up at 2 m: {obs.mode} {obs.armed} {obs.alt:.2f}\n{text[-2000:]}"
    assert down, f"LAND, disarmed: {obs.mode} {obs.armed} {obs.alt:.2f}\n{text[-2000:]}"
    assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in text and "COMPONENT_ARM_DISARM: ACCEPTED" in text
    assert "NAV_TAKEOFF: ACCEPTED" in text and "Traceback" not in text
