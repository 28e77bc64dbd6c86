"""An off-the-shelf Tello client (djitellopy) flies the TelloVehicle emulator.

djitellopy keeps process-global sockets bound to ("", 8889) and ("", 8890) and waits up to 7 s x 3
retries, so it runs in a subprocess; its sockets are bound to 127.0.0.1 there (by giving its module a
socket class whose bind maps "" to 127.0.0.1) and the emulator listens on 127.0.0.2:8889.
"""
from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import textwrap
from dataclasses import replace

import pytest

pytest.importorskip("djitellopy")

from sim_sitl.tello_vehicle import TELLO_PARAMS, TelloVehicle  # noqa: E402

CLIENT = textwrap.dedent(
    """
    import json, socket as _socket, sys, time, types
    import djitellopy.tello as dt

    class LoopbackSocket(_socket.socket):
        def bind(self, address):
            host, port = address
            return super().bind(("127.0.0.1" if host in ("", "0.0.0.0") else host, port))

    shim = types.SimpleNamespace(**{k: getattr(_socket, k) for k in dir(_socket) if not k.startswith("__")})
    shim.socket = LoopbackSocket
    dt.socket = shim  # djitellopy calls socket.socket(...) through its module global
    dt.Tello.LOGGER.setLevel("WARNING")

    out = {}
    tello = dt.Tello(host="127.0.0.2")
    tello.RESPONSE_TIMEOUT = 3
    tello.connect()
    out["battery_state"] = tello.get_battery()
    out["battery_query"] = tello.query_battery()
    out["sdk"] = tello.query_sdk_version()
    tello.takeoff()
    out["height_after_takeoff_cm"] = tello.get_height()
    end = time.time() + 1.5
    while time.time() < end:
        tello.send_rc_control(0, 50, 0, 0)
        time.sleep(0.05)
    tello.send_rc_control(0, 0, 0, 0)
    time.sleep(0.5)
    tello.rotate_clockwise(90)
    out["yaw_deg"] = tello.get_yaw()
    tello.move_up(30)
    out["height_after_up_cm"] = tello.get_height()
    tello.land()
    time.sleep(0.3)
    out["height_after_land_cm"] = tello.get_height()
    tello.end()
    print("RESULT " + json.dumps(out))
    sys.stdout.flush()
    """
)


def _bindable(host: str, port: int) -> str | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
        return None
    except OSError as exc:
        return f"cannot bind {host}:{port} ({exc})"
    finally:
        s.close()


def test_djitellopy_flies_the_emulator():
    for host, port in (("127.0.0.2", 8889), ("127.0.0.1", 8889), ("127.0.0.1", 8890)):
        why = _bindable(host, port)
        if why:
            pytest.skip(f"djitellopy needs fixed ports: {why}")
    params = replace(TELLO_PARAMS, takeoff_speed=2.0, land_speed=1.5, max_descent=2.0)
    veh = TelloVehicle("127.0.0.2", 8889, 8890, auto_land_s=15.0, params=params).start()
    try:
        proc = subprocess.run([sys.executable, "-c", CLIENT], capture_output=True, text=True, timeout=90)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        assert proc.returncode == 0 and lines, f"djitellopy client failed:\n{proc.stdout}\n{proc.stderr}"
        out = json.loads(lines[-1][len("RESULT "):])
    finally:
        veh.close()
    assert out["battery_state"] == out["battery_query"] or abs(out["battery_state"] - out["battery_query"]) <= 1
    assert out["sdk"] == "20"
    assert out["height_after_takeoff_cm"] == pytest.approx(veh.takeoff_height_m * 100, abs=10)
    assert out["yaw_deg"] == pytest.approx(90, abs=3)
    assert out["height_after_up_cm"] - out["height_after_takeoff_cm"] == pytest.approx(30, abs=8)
    assert out["height_after_land_cm"] == 0
    texts = [t for _, t in veh.received]
    assert texts[0] == "command" and "takeoff" in texts and "land" in texts
    assert any(t == "rc 0 50 0 0" for t in texts)
    assert veh.phase == "ground" and not veh.state.armed
    # 1.5 s of rc 50 forward, with yaw 0 at the time: north of home.
    assert veh.state.position[0] > 0.4
    assert math.degrees(veh.state.yaw) == pytest.approx(90, abs=3)
