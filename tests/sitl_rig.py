"""Real autopilot firmware for tests: start ArduCopter SITL on its own instance, a plain pymavlink GCS.

The firmware lives in ../shared/sitl (see its README); tests skip with the reason where it is absent.
Each SITL runs in its own session (process group) from a scratch folder and is killed as a group.
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Callable

import pytest

from drivers.mavlink import mavlink, mavutil

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "sitl"
ARDUCOPTER = SHARED / "arducopter" / "arducopter"
COPTER_PARM = SHARED / "arducopter" / "copter.parm"
HOME = "-35.363261,149.165230,584,0"
#: SITL's serial ports over TCP: SERIAL0 = 5760 + 10 I, SERIAL1 = 5762 + 10 I, SERIAL2 = 5763 + 10 I.
_SERIAL_OFFSET = {0: 0, 1: 2, 2: 3}
_next_instance = [30 + (os.getpid() % 20)]


def wait(pred: Callable[[], Any], timeout: float, period: float = 0.02) -> bool:
    """Poll `pred` every `period` until it is true or `timeout` (wall seconds) passes; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period)
    return pred()


#: The Tello emulator for tests: its own horizontal response, quicker take-offs and landings.
def _tello_fast():
    from dataclasses import replace

    from sim_sitl.tello_vehicle import TELLO_PARAMS

    return replace(TELLO_PARAMS, takeoff_speed=2.0, land_speed=1.5, max_descent=2.0)


TELLO_FAST = _tello_fast()


def tello_on_loopback(auto_land_s: float = 15.0, **link_settings: Any) -> tuple[Any, Any]:
    """A started Tello emulator (`TELLO_FAST`) and a TelloLink to it over loopback UDP, not yet connected;
    the caller closes both. `link_settings` are TelloLink's keywords (response_timeout 0.5 s unless given)."""
    from drivers.tello import TelloLink
    from sim_sitl.tello_vehicle import TelloVehicle

    veh = TelloVehicle("127.0.0.1", 0, 0, auto_land_s=auto_land_s, params=TELLO_FAST)
    link = TelloLink("127.0.0.1", veh.command_port, 0, "127.0.0.1", **{"response_timeout": 0.5, **link_settings})
    veh.state_port = link.state_port
    veh.start()
    return veh, link


def need_arducopter() -> None:
    if not (ARDUCOPTER.is_file() and os.access(ARDUCOPTER, os.X_OK) and COPTER_PARM.is_file()):
        pytest.skip(f"real ArduCopter SITL not found at {ARDUCOPTER} (../shared/sitl is not in a fresh clone)")


def _ports_free(instance: int) -> bool:
    for off in (0, 2, 3):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("0.0.0.0", 5760 + 10 * instance + off))
            except OSError:
                return False
    return True


def free_instance() -> int:
    """An instance number whose TCP ports nobody uses (each test gets its own)."""
    for _ in range(60):
        i = _next_instance[0]
        _next_instance[0] = 30 + (i - 30 + 1) % 60
        if _ports_free(i):
            return i
    raise RuntimeError("no free ArduCopter SITL instance number in 30..89")


class ArduCopterSitl:
    """One real ArduCopter SITL process (`--model +`, wiped parameters, `copter.parm` defaults)."""

    def __init__(self, workdir: Path, *, speedup: float = 5.0, instance: int | None = None) -> None:
        need_arducopter()
        self.instance = free_instance() if instance is None else instance
        self.speedup = speedup
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = self.workdir / "arducopter.log"
        self.proc: subprocess.Popen | None = None

    def port(self, serial: int = 0) -> int:
        return 5760 + 10 * self.instance + _SERIAL_OFFSET[serial]

    def url(self, serial: int = 0) -> str:
        return f"tcp:127.0.0.1:{self.port(serial)}"

    def start(self, timeout: float = 20.0) -> "ArduCopterSitl":
        cmd = [str(ARDUCOPTER), "--model", "+", "--speedup", str(self.speedup), "--defaults", str(COPTER_PARM),
               f"-I{self.instance}", "--home", HOME, "-w"]
        log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, cwd=self.workdir, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:  # it listens once it prints "Waiting for connection"
            if self.proc.poll() is not None:
                raise RuntimeError(f"ArduCopter SITL exited with {self.proc.returncode}: {self.tail()}")
            if b"Waiting for connection" in self.log_path.read_bytes():
                return self
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"ArduCopter SITL did not listen within {timeout} s: {self.tail()}")

    def tail(self, n: int = 800) -> str:
        try:
            return self.log_path.read_bytes()[-n:].decode("utf-8", "replace")
        except OSError:
            return ""

    def stop(self) -> None:
        """Kill the whole process group (also when the test failed)."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=3.0)
        self.proc = None


class Gcs:
    """A plain pymavlink ground station (system 255) on one SITL port, read by a thread, heartbeat on demand."""

    def __init__(self, url: str, *, heartbeat_hz: float = 10.0, system_id: int = 255,
                 signing_key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=190)
        self.conn.robust_parsing = True
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.heartbeat_hz = heartbeat_hz
        self.heartbeats = True
        self.messages: list[Any] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="test-gcs", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats and now >= next_hb:
                next_hb = now + 1.0 / self.heartbeat_hz
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.02)
            except Exception:  # noqa: BLE001 - a closed socket at the end
                msg = None
            if msg is not None and msg.get_type() != "BAD_DATA":
                with self._lock:
                    self.messages.append(msg)

    def wait_for(self, pred: Callable[[Any], bool], timeout: float) -> Any | None:
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            with self._lock:
                new = self.messages[seen:]
                seen = len(self.messages)
            for m in new:
                if pred(m):
                    return m
            time.sleep(0.02)
        return None

    def set_param(self, name: str, value: float, timeout: float = 5.0) -> bool:
        """PARAM_SET, verified by the PARAM_VALUE echo."""
        mark = len(self.messages)
        for _ in range(3):
            self.conn.mav.param_set_send(1, 1, name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32)
            m = self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name
                              and math.isclose(m.param_value, value, abs_tol=1e-3), timeout / 3)
            if m is not None:
                return True
        del mark
        return False

    def get_param(self, name: str, timeout: float = 5.0) -> float | None:
        """PARAM_REQUEST_READ of `name`: the firmware's PARAM_VALUE, or None."""
        mark = len(self.messages)
        for _ in range(3):
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            m = self.wait_for_since(mark, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout / 3)
            if m is not None:
                return float(m.param_value)
        return None

    def wait_for_since(self, mark: int, pred: Callable[[Any], bool], timeout: float) -> Any | None:
        """Like wait_for, counting only messages after index `mark`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                new = self.messages[mark:]
            for m in new:
                if pred(m):
                    return m
            time.sleep(0.02)
        return None

    def stream(self, message: str, hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for `message` on this GCS's channel (autopilot clock)."""
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
        self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id),
                                        1e6 / hz, 0, 0, 0, 0, 0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:
            pass


PX4_RUN = SHARED / "px4" / "run.sh"


def need_px4() -> None:
    if not (PX4_RUN.is_file() and (SHARED / "px4" / "bin" / "px4").is_file()):
        pytest.skip(f"real PX4 SITL (SIH) not found at {PX4_RUN} (../shared/sitl is not in a fresh clone)")


class Px4Sitl:
    """One real PX4 v1.16 SITL with its SIH quadrotor: offboard link udp 14540 + I, system id I + 1."""

    def __init__(self, workdir: Path, instance: int = 5) -> None:
        need_px4()
        self.instance = instance
        self.workdir = Path(workdir)
        self.proc: subprocess.Popen | None = None

    @property
    def system_id(self) -> int:
        return self.instance + 1

    @property
    def url(self) -> str:
        return f"udpin:0.0.0.0:{14540 + self.instance}"

    def start(self) -> "Px4Sitl":
        log = open(self.workdir / "px4.log", "wb")
        self.proc = subprocess.Popen(["sh", str(PX4_RUN), str(self.workdir), str(self.instance)], cwd=self.workdir,
                                     stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True)
        log.close()
        return self

    def stop(self) -> None:
        if self.proc is None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=3.0)
                break
            except subprocess.TimeoutExpired:
                continue
        self.proc = None
