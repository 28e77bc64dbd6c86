"""TelloVehicle in lockstep, driven by a raw UDP client socket as any Tello client would."""
from __future__ import annotations

import math
import select
import socket
from dataclasses import replace

import pytest

from drivers.tello import STATE_INT_KEYS, STATE_SPEED_UNIT_M_S, parse_state, rc_to_velocity
from sim_sitl.tello_vehicle import TELLO_PARAMS, TelloVehicle

DT = 0.02


class Client:
    """A Tello client: command socket and state socket on loopback."""

    def __init__(self, vehicle: TelloVehicle):
        self.veh = vehicle
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cmd.bind(("127.0.0.1", 0))
        self.state = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.state.bind(("127.0.0.1", 0))
        vehicle.state_port = self.state.getsockname()[1]
        self.addr = ("127.0.0.1", vehicle.command_port)

    def send(self, text: str) -> None:
        self.cmd.sendto(text.encode(), self.addr)

    def answer(self, max_s: float = 30.0) -> str | None:
        """Step the vehicle until an answer comes (or max_s of simulated time passes)."""
        t_end = self.veh.t + max_s
        while self.veh.t < t_end:
            self.veh.step(DT)
            r, _, _ = select.select([self.cmd], [], [], 0.0)
            if r:
                return self.cmd.recvfrom(2048)[0].decode()
        return None

    def ask(self, text: str, max_s: float = 30.0) -> str | None:
        self.send(text)
        return self.answer(max_s)

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            self.veh.step(DT)

    def states(self) -> list[bytes]:
        out = []
        while select.select([self.state], [], [], 0.0)[0]:
            out.append(self.state.recvfrom(4096)[0])
        return out

    def close(self):
        self.cmd.close()
        self.state.close()


@pytest.fixture
def tello():
    veh = TelloVehicle("127.0.0.1", 0, 0, auto_land_s=3.0)
    c = Client(veh)
    yield veh, c
    c.close()
    veh.close()


def test_error_before_command_then_ok(tello):
    veh, c = tello
    assert c.ask("battery?") == "error"
    assert c.ask("takeoff") == "error"
    assert not veh.flying
    assert c.ask("command") == "ok"
    assert c.ask("battery?") == "100"
    assert c.ask("sdk?") == "20"
    assert c.ask("speed?") == "100"


def test_state_broadcast_format_and_rate(tello):
    veh, c = tello
    c.run(0.5)
    assert c.states() == []  # nothing before SDK mode
    c.ask("command")
    c.states()
    c.run(1.0)
    packets = c.states()
    assert 9 <= len(packets) <= 11  # 10 Hz of simulated time
    text = packets[-1].decode("ascii")
    assert text.endswith(";\r\n")
    fields, bad = parse_state(text)
    assert bad == 0
    assert set(STATE_INT_KEYS) <= set(fields) and fields["bat"] == 100 and fields["h"] == 0
    assert fields["agz"] == pytest.approx(-1000.0, abs=1.0)  # at rest: -1 g along body down
    # The djitellopy way of splitting must work too.
    pairs = dict(f.split(":") for f in text.strip().split(";") if f)
    assert int(pairs["tof"]) == 10


def test_takeoff_answered_when_finished_and_rc_flies(tello):
    veh, c = tello
    c.ask("command")
    assert c.ask("takeoff") == "ok"
    assert veh.state.altitude == pytest.approx(veh.takeoff_height_m, abs=0.06)
    assert veh.phase == "flying"
    assert c.ask("takeoff").startswith("error")
    # rc 30 60 40 0: right, forward, up; held for 2 s of simulated time.
    want = rc_to_velocity(30, 60, 40, 0, scale=veh.rc_scale)
    for _ in range(100):
        c.send("rc 30 60 40 0")
        veh.step(DT)
    st = veh.state
    assert st.velocity_body[0] == pytest.approx(want[0], abs=0.03)
    assert st.velocity_body[1] == pytest.approx(want[1], abs=0.03)
    assert st.velocity_body[2] == pytest.approx(want[2], abs=0.03)
    # rc 0 0 0 50: turn clockwise at the rate the stick means.
    want = rc_to_velocity(0, 0, 0, 50, scale=veh.rc_scale)
    yaw0 = veh.state.yaw
    for _ in range(50):
        c.send("rc 0 0 0 50")
        veh.step(DT)
    assert veh.state.yaw_rate == pytest.approx(want[3], rel=0.02)
    assert veh.state.yaw > yaw0
    st = veh.state
    fields, _ = parse_state(c.states()[-1])
    assert fields["vgx"] == round(st.velocity[0] / STATE_SPEED_UNIT_M_S)


def test_rc_is_ignored_on_the_ground_and_gets_no_answer(tello):
    veh, c = tello
    c.ask("command")
    c.send("rc 0 100 0 0")
    assert c.answer(max_s=0.5) is None
    assert veh.state.position == (0.0, 0.0, 0.0) and not veh.flying


def test_moves_and_turns(tello):
    veh, c = tello
    c.ask("command")
    c.ask("takeoff")
    assert c.ask("forward 50") == "ok"
    assert veh.state.position[0] == pytest.approx(0.5, abs=0.06)
    assert c.ask("cw 90") == "ok"
    assert math.degrees(veh.state.yaw) == pytest.approx(90, abs=2.5)
    n0, e0, _ = veh.state.position
    assert c.ask("forward 40") == "ok"  # forward now means east
    assert veh.state.position[1] - e0 == pytest.approx(0.4, abs=0.06)
    h0 = veh.state.altitude
    assert c.ask("up 30") == "ok"
    assert veh.state.altitude - h0 == pytest.approx(0.3, abs=0.06)
    assert c.ask("forward 10") == "error"  # below the SDK's 20 cm
    assert c.ask("speed 5") == "error" and c.ask("speed 50") == "ok" and c.ask("speed?") == "50"


def test_land_answered_on_touchdown_and_motors_stop(tello):
    veh, c = tello
    c.ask("command")
    c.ask("takeoff")
    assert c.ask("land") == "ok"
    st = veh.state
    assert st.on_ground and not st.armed and veh.phase == "ground"
    t_motor = parse_state(c.states()[-1])[0]["time"]
    c.run(2.0)
    assert parse_state(c.states()[-1])[0]["time"] == t_motor  # motor timer stopped
    assert c.ask("land") == "ok"  # landing twice is landing


def test_auto_land_when_no_command(tello):
    veh, c = tello  # auto_land_s = 3.0
    c.ask("command")
    c.ask("takeoff")
    c.run(2.5)
    assert veh.phase == "flying"
    c.send("rc 0 0 0 0")  # any command restarts the count
    c.run(2.5)
    assert veh.phase == "flying"
    c.run(1.0)
    assert veh.phase in ("landing", "ground")
    c.run(3.0)
    assert veh.phase == "ground" and veh.stats["auto_lands"] == 1
    assert any("auto-land" in e for _, e in veh.events)


def test_emergency_cuts_motors_without_answer(tello):
    veh, c = tello
    c.ask("command")
    c.ask("takeoff")
    c.send("emergency")
    assert c.answer(max_s=2.0) is None
    assert not veh.state.armed and veh.state.on_ground


def test_battery_drains_and_low_battery_refuses_takeoff():
    veh = TelloVehicle("127.0.0.1", 0, 0, params=replace(TELLO_PARAMS, battery_start_pct=9.0))
    c = Client(veh)
    try:
        c.ask("command")
        assert c.ask("takeoff").startswith("error")
    finally:
        c.close()
        veh.close()
    veh = TelloVehicle("127.0.0.1", 0, 0)
    c = Client(veh)
    try:
        c.ask("command")
        c.ask("takeoff")
        b0 = veh.battery
        for _ in range(50):
            c.send("rc 0 0 0 0")
            c.run(0.2)
        assert veh.battery < b0 - 10 * TELLO_PARAMS.hover_drain_pct_s * 0.9
        assert int(c.ask("battery?")) == int(veh.battery)
    finally:
        c.close()
        veh.close()


def test_read_commands_formats(tello):
    veh, c = tello
    c.ask("command")
    assert c.ask("tof?").endswith("mm")
    assert c.ask("height?") == "0"
    assert c.ask("attitude?").startswith("pitch:")
    float(c.ask("baro?"))
    int(c.ask("temp?"))
    int(c.ask("time?"))
    int(c.ask("wifi?"))
    assert c.ask("bogus 1").startswith("unknown command")
    c.cmd.sendto(b"\xff\xfe", c.addr)
    assert c.answer() == "error" and veh.stats["malformed"] == 1


def test_h264_video_after_streamon():
    av = pytest.importorskip("av")
    vid = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vid.bind(("127.0.0.1", 0))
    veh = TelloVehicle("127.0.0.1", 0, 0, video_port=vid.getsockname()[1], video_size=(320, 240))
    c = Client(veh)
    try:
        c.ask("command")
        c.run(0.5)
        assert not select.select([vid], [], [], 0.0)[0]  # no video before streamon
        assert c.ask("streamon") == "ok"
        c.run(1.0)  # 30 frames of simulated time
        chunks = []
        while select.select([vid], [], [], 0.0)[0]:
            chunks.append(vid.recvfrom(65536)[0])
        assert chunks and max(len(x) for x in chunks) <= 1460
        assert chunks[0].startswith(b"\x00\x00\x00\x01")
        dec = av.CodecContext.create("h264", "r")
        frames = []
        for pkt in dec.parse(b"".join(chunks)):
            frames.extend(dec.decode(pkt))
        assert len(frames) >= 25 and (frames[0].width, frames[0].height) == (320, 240)
        assert veh.stats["video_frames"] >= 29
    finally:
        c.close()
        veh.close()
        vid.close()
