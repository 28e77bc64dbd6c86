"""MAVProxy (a real ground station, `pip install --no-deps MAVProxy pyserial`) connects to `neo-flight sitl
mavlink` without errors and flies it: GUIDED, arm, take-off, land.

MAVProxy runs `--non-interactive --cmd` (no standard input in CI); its `--cmd` runs before it knows the
vehicle type, so modes go by number (4 = GUIDED, 9 = LAND): by name, `mode GUIDED` would go out with
ArduPlane's 15 (AUTOTUNE on a copter), see ../shared/sitl/README.md. The landing is delayed with MAVProxy's
own `repeat add N mode 9`. An observer on MAVProxy's `--out` checks the flight; MAVProxy's own output
checks the connection (every parameter received over the parameter protocol after FTP was refused, every
command ACCEPTED, no error)."""
from __future__ import annotations

import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim_sitl.vehicle_params import params_for  # noqa: E402

#: What MAVProxy prints when something went wrong on connect or in flight (its own wording).
_ERRORS = ("Traceback", "timed out", "FAILED", "failed", "fence breach", "Exception", "Error")


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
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


def _wait_listening(vehicle: subprocess.Popen, timeout: float) -> str:
    """The vehicle's first stderr line (printed once its socket is open), or what it said before dying."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([vehicle.stdout], [], [], 0.2)
        if ready:
            return vehicle.stdout.readline().decode("utf-8", "replace")
    return ""


class Observer:
    """A second ground station on MAVProxy's --out: altitude, armed, mode of system 1."""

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
            elif m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & 128)
                self.mode = m.custom_mode
            if pred():
                return True
        return False


@pytest.mark.parametrize("airframe, land_after_s", [
    ("generic", 6),  # the quick airframe: about 15 s in all, in the default suite
    pytest.param("arducopter", 12, marks=pytest.mark.long),  # tuned to the firmware: 5 s climb, 6 s landing
])
def test_mavproxy_connects_cleanly_and_flies_guided_arm_takeoff_land(tmp_path, airframe, land_after_s):
    mavproxy = shutil.which("mavproxy.py")
    if mavproxy is None:
        pytest.skip("MAVProxy is not installed (pip install --no-deps MAVProxy pyserial)")
    veh_port, obs_port = _free_port(socket.SOCK_STREAM), _free_port(socket.SOCK_DGRAM)
    vehicle = subprocess.Popen([sys.executable, "-m", "neo_flight.cli", "sitl", "mavlink", "--mavlink",
                                f"tcpin:127.0.0.1:{veh_port}", "--time-to-ready", "0", "--airframe", airframe],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    obs = Observer(obs_port)
    gcs = None
    text = ""
    try:
        said = _wait_listening(vehicle, 30.0)
        assert "simulated MAVLink vehicle" in said, f"the vehicle did not start: {said!r}"
        gcs = subprocess.Popen([mavproxy, "--master", f"tcp:127.0.0.1:{veh_port}",
                                "--out", f"udpout:127.0.0.1:{obs_port}", "--non-interactive",
                                "--cmd", f"mode 4; arm throttle; takeoff 2; repeat add {land_after_s} mode 9"],
                               cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL, start_new_session=True)
        up = obs.until(lambda: obs.armed and obs.mode == 4 and obs.alt > 1.8, land_after_s + 10.0)
        down = up and obs.until(lambda: obs.mode == 9 and not obs.armed and obs.alt < 0.1, 30.0)
    finally:
        text = _kill(gcs) if gcs is not None else ""
        obs.conn.close()
        _kill(vehicle)
    tail = "\n".join(line for line in text.splitlines() if "module" not in line)[-3000:]
    assert up, f"GUIDED, armed, up at 2 m: mode {obs.mode} armed {obs.armed} {obs.alt:.2f} m\n{tail}"
    assert down, f"LAND, disarmed: mode {obs.mode} armed {obs.armed} {obs.alt:.2f} m\n{tail}"
    for ack in ("DO_SET_MODE: ACCEPTED", "COMPONENT_ARM_DISARM: ACCEPTED", "NAV_TAKEOFF: ACCEPTED"):
        assert f"Got COMMAND_ACK: {ack}" in text, tail
    assert f"Received {len(params_for('ardupilot'))} parameters" in text, tail
    assert not [e for e in _ERRORS if e in text], tail
    saved = (tmp_path / "mav.parm").read_text()  # MAVProxy's copy of the vehicle's parameters
    assert "GUID_TIMEOUT" in saved and "FS_GCS_ENABLE" in saved
