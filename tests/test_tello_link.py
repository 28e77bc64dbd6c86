"""TelloLink over real loopback UDP: against the TelloVehicle emulator, a silent or slow socket, a lossy relay."""
from __future__ import annotations

import math
import random
import select
import socket
import threading
import time

import pytest

from drivers.link import FlightLink
from drivers.tello import (
    RcScale,
    TelloLink,
    format_state,
    is_idempotent,
    parse_state,
    rc_to_velocity,
    velocity_to_rc,
)
from neo_flight.errors import CommandRejected, InvalidInputError, LinkTimeout, NotConnected
from neo_flight.types import VelocityCommand
from sim_sitl.tello_vehicle import TelloVehicle
from sitl_rig import TELLO_FAST, tello_on_loopback, wait

#: A quicker Tello for tests (tests/sitl_rig.py): same behaviour, shorter take-offs and landings.
FAST = TELLO_FAST


def wait_until(pred, timeout=10.0):
    return wait(pred, timeout)  # the same 20 ms poll


# ---------------------------------------------------------------- pure mapping and parsing

def test_rc_mapping_axes_signs_and_clamp():
    s = RcScale(horizontal_m_s=2.0, vertical_m_s=1.0, yaw_rate_rad_s=1.0)
    # FRD: +vx forward -> b, +vy right -> a, +vz down -> c negative (rc c is + up), +yaw_rate clockwise -> d.
    assert velocity_to_rc(VelocityCommand(1.0, 0, 0, 0), s) == (0, 50, 0, 0)
    assert velocity_to_rc(VelocityCommand(0, -0.5, 0, 0), s) == (-25, 0, 0, 0)
    assert velocity_to_rc(VelocityCommand(0, 0, 0.5, 0), s) == (0, 0, -50, 0)
    assert velocity_to_rc(VelocityCommand(0, 0, 0, -0.2), s) == (0, 0, 0, -20)
    assert velocity_to_rc(VelocityCommand(9.0, -9.0, -9.0, 9.0), s) == (-100, 100, 100, 100)


@pytest.mark.parametrize("v", [(0.3, -0.7, 0.2, 0.5), (-1.0, 0.25, -0.6, -1.2)])
def test_rc_round_trip(v):
    s = RcScale()
    sticks = velocity_to_rc(VelocityCommand(*v), s)
    back = rc_to_velocity(*sticks, scale=s)
    fulls = (s.horizontal_m_s, s.horizontal_m_s, s.vertical_m_s, s.yaw_rate_rad_s)
    for want, got, full in zip(v, back, fulls):
        assert abs(max(-full, min(full, want)) - got) <= full / 200 + 1e-9


def test_rc_scale_rejects_nonsense():
    with pytest.raises(InvalidInputError):
        RcScale(horizontal_m_s=0.0)


def test_parse_state_survives_the_documented_misprints():
    # As printed in the SDK documents: "vgy%d" without a colon, "baro: %.2f; time".
    text = "pitch:1;roll:-2;yaw:30;vgx:4;vgy5;vgz:-6;templ:60;temph:62;tof:10;h:0;bat:87;baro: 12.34; time:5;agx:1.00;agy:2.00;agz:-999.00;\r\n"
    fields, bad = parse_state(text)
    assert bad == 0
    assert fields["vgy"] == 5 and fields["baro"] == pytest.approx(12.34) and fields["time"] == 5
    assert fields["yaw"] == 30 and fields["agz"] == pytest.approx(-999.0)


def test_parse_state_counts_garbage_and_keeps_the_rest():
    fields, bad = parse_state(b"mid:-2;mpry:0,0,0;h:1x0;bat:77;:3;\r\n")
    assert fields["bat"] == 77 and fields["mpry"] == (0, 0, 0) and "h" not in fields
    assert bad == 2
    assert parse_state(b"\xff\xfe") == ({}, 1)


@pytest.mark.parametrize("mpry", ["INF,0,0", "0,nan,0", "0,0,-inf", "1e400,0,0"])
def test_parse_state_counts_a_non_finite_mission_pad_angle(mpry):
    # found by the fuzz suite: int(round(inf)) raised OverflowError out of the parser
    fields, bad = parse_state(f"mpry:{mpry};bat:77;".encode())
    assert fields == {"bat": 77} and bad == 1


def test_format_then_parse_is_identity():
    fields = {"pitch": 3, "yaw": -170, "vgx": 12, "h": 80, "bat": 55, "baro": 101.25, "mpry": (1, 2, 3)}
    parsed, bad = parse_state(format_state(fields))
    assert bad == 0 and parsed == fields
    assert format_state(fields).endswith(";\r\n")


def test_idempotency_classes():
    assert all(is_idempotent(c) for c in ("command", "land", "stop", "streamon", "speed 50", "battery?"))
    assert not any(is_idempotent(c) for c in ("takeoff", "forward 50", "cw 90", "flip l", "rc 0 0 0 0"))


# ---------------------------------------------------------------- against the emulator

@pytest.fixture
def flight():
    veh, link = tello_on_loopback(evidence_s=1.0)
    yield veh, link
    link.close()
    veh.close()


def test_link_is_a_flight_link(flight):
    _, link = flight
    assert isinstance(link, FlightLink)


def test_from_config_uses_the_link_section():
    from neo_flight.config import LinkConfig

    link = TelloLink.from_config(LinkConfig(kind="tello", tello_host="127.0.0.1", tello_command_port=9,
                                            tello_state_port=0, tello_bind_host="127.0.0.1",
                                            command_expiry_s=0.3))
    try:
        assert (link.host, link.command_port, link.command_expiry) == ("127.0.0.1", 9, 0.3)
        assert link.state_port != 0
    finally:
        link.close()


def test_not_connected_before_connect(flight):
    _, link = flight
    with pytest.raises(NotConnected):
        link.takeoff(1.0)
    with pytest.raises(NotConnected):
        link.send_velocity(VelocityCommand.zero())


def test_connect_takeoff_fly_land(flight):
    veh, link = flight
    link.connect(timeout=5)
    tel = link.telemetry()
    assert tel.link_ok and not tel.armed and tel.landed and 0 < tel.battery <= 100
    link.arm()
    link.takeoff(1.2)
    assert veh.phase == "flying"
    assert veh.state.altitude == pytest.approx(1.2, abs=0.1)
    assert link.telemetry().armed
    assert link.telemetry().altitude == pytest.approx(veh.state.altitude, abs=0.1)

    # Forward 0.6 m/s and climb 0.3 m/s for a while: the vehicle's body velocity settles on what rc means.
    cmd = VelocityCommand(0.6, 0.0, -0.3, 0.0)
    want = rc_to_velocity(*velocity_to_rc(cmd, link.rc_scale), scale=link.rc_scale)
    alt0 = veh.state.altitude
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        link.send_velocity(cmd)
        time.sleep(0.05)
    st = veh.state
    vf, vr, vd = st.velocity_body
    assert vf == pytest.approx(want[0], abs=0.08) and vd == pytest.approx(want[2], abs=0.08)
    assert st.altitude > alt0 + 0.2 and st.position[0] > 0.4
    tel = link.telemetry()
    assert tel.velocity[0] == pytest.approx(vf, abs=0.15)  # vgx has 0.1 m/s steps
    assert tel.position[0] > 0.2  # dead-reckoned from vgx

    # Yaw right.
    yaw0 = veh.state.yaw
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        link.send_velocity(VelocityCommand(0, 0, 0, 0.8))
        time.sleep(0.05)
    assert veh.state.yaw > yaw0 + 0.3
    # stop turning first: the 10 Hz state lags a turning vehicle by up to 0.08 rad at 0.8 rad/s
    end = time.monotonic() + 0.8
    while time.monotonic() < end:
        link.send_velocity(VelocityCommand(0, 0, 0, 0))
        time.sleep(0.05)
    assert link.telemetry().yaw == pytest.approx(veh.state.yaw, abs=math.radians(3))

    link.land()
    assert veh.phase == "ground" and not veh.state.armed
    tel = link.telemetry()
    assert not tel.armed and tel.mode == "landed"


def test_expired_command_sends_zero_rc_and_the_vehicle_stops(flight):
    veh, link = flight
    link.connect(timeout=5)
    link.takeoff(0.8)
    link.send_velocity(VelocityCommand(0.8, 0.0, 0.0, 0.0))  # once, then the mission "hangs"
    assert wait_until(lambda: link.stats["zero_rc_sent"] >= 1, timeout=3)
    assert any(text == "rc 0 0 0 0" for _, text in veh.received)
    sent_rc = [text for _, text in veh.received if text.startswith("rc")]
    # The stale command is never re-sent once it expired: after the first zero only zeros follow.
    first_zero = sent_rc.index("rc 0 0 0 0")
    assert all(t == "rc 0 0 0 0" for t in sent_rc[first_zero:])
    assert wait_until(lambda: math.hypot(*veh.state.velocity) < 0.05, timeout=3)
    assert link.telemetry().mode == "hold"


def test_keepalive_prevents_auto_land_while_mission_runs():
    veh, link = tello_on_loopback(auto_land_s=1.0, keepalive_s=0.3, keepalive_window_s=10.0)
    try:
        link.connect(timeout=5)
        link.takeoff(0.8)
        link.hold()
        time.sleep(2.5)  # 2.5x the vehicle's auto-land time with no velocity command
        assert veh.phase == "flying" and veh.stats["auto_lands"] == 0
        assert link.stats["keepalives"] >= 3
    finally:
        link.close()
        veh.close()


def test_hung_mission_lets_the_tello_auto_land_and_the_link_notices():
    veh, link = tello_on_loopback(auto_land_s=0.8, keepalive_s=0.3, keepalive_window_s=0.2, motor_stop_s=1.5)
    try:
        link.connect(timeout=5)
        link.takeoff(0.8)
        assert wait_until(lambda: veh.phase == "ground", timeout=8)
        assert veh.stats["auto_lands"] == 1
        assert any("auto-land" in e for _, e in veh.events)
        assert wait_until(lambda: not link.telemetry().armed, timeout=5)
        assert "landed on its own" in link.telemetry().last_status_text
    finally:
        link.close()
        veh.close()


def test_link_ok_flips_when_state_stops(flight):
    veh, link = flight
    link.state_timeout = 0.3
    link.connect(timeout=5)
    assert link.telemetry().link_ok
    veh.stop()
    assert wait_until(lambda: not link.telemetry().link_ok, timeout=3)
    assert link.telemetry().heartbeat_age > 0.3


def test_one_command_in_flight_answers_go_to_their_callers(flight):
    _, link = flight
    link.connect(timeout=5)
    errors: list[str] = []

    def ask(cmd, want):
        for _ in range(15):
            got = link.send_command(cmd)
            if got != want:
                errors.append(f"{cmd} -> {got}")

    threads = [threading.Thread(target=ask, args=("sdk?", "20")),
               threading.Thread(target=ask, args=("sn?", "0TQZEMU00000001"))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors


def test_refusals_raise_command_rejected(flight):
    _, link = flight
    link.connect(timeout=5)
    with pytest.raises(CommandRejected, match="forward 50"):
        link.send_command("forward 50")  # not flying
    with pytest.raises(CommandRejected):
        link.send_command("bogus")


# ---------------------------------------------------------------- silent and slow peers

@pytest.fixture
def peer():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def _count_datagrams(sock, seconds):
    got = []
    end = time.monotonic() + seconds
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return got
        r, _, _ = select.select([sock], [], [], left)
        if r:
            got.append(sock.recvfrom(2048)[0].decode())


def test_retries_only_for_idempotent_commands(peer):
    link = TelloLink("127.0.0.1", peer.getsockname()[1], 0, "127.0.0.1", response_timeout=0.1, retries=2)
    try:
        with pytest.raises(LinkTimeout, match="battery"):
            link.send_command("battery?")
        assert _count_datagrams(peer, 0.2) == ["battery?"] * 3
        with pytest.raises(LinkTimeout):
            link.send_command("forward 50")
        assert _count_datagrams(peer, 0.2) == ["forward 50"]
    finally:
        link.close()


def test_late_answer_is_not_taken_for_the_next_one(peer):
    link = TelloLink("127.0.0.1", peer.getsockname()[1], 0, "127.0.0.1", response_timeout=0.2, retries=0)

    def slow_tello():
        data, addr = peer.recvfrom(100)  # first command: answered too late
        time.sleep(0.4)
        peer.sendto(b"77", addr)
        data, addr = peer.recvfrom(100)  # second: answered in time
        peer.sendto(b"20", addr)

    th = threading.Thread(target=slow_tello)
    th.start()
    try:
        with pytest.raises(LinkTimeout):
            link.send_command("battery?")
        time.sleep(0.3)  # the late "77" arrives while nothing waits
        assert link.send_command("sdk?") == "20"
        assert link.stats["stray_replies"] == 1
    finally:
        th.join()
        link.close()


# ---------------------------------------------------------------- lossy relay

class LossyRelay:
    """Seeded UDP relay between a link and a vehicle: drops and corrupts datagrams both ways."""

    def __init__(self, vehicle_addr, loss=0.2, corrupt=0.05, seed=1):
        self.rng = random.Random(seed)
        self.loss, self.corrupt = loss, corrupt
        self.vehicle_addr = vehicle_addr
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the link talks to this
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the vehicle sees this
        self.back.bind(("127.0.0.1", 0))
        self.state_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the vehicle's state goes here
        self.state_in.bind(("127.0.0.1", 0))
        self.state_out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.link_cmd_addr = None
        self.link_state_addr = None
        self.dropped = self.corrupted = 0
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _mangle(self, data):
        r = self.rng.random()
        if r < self.loss:
            self.dropped += 1
            return None
        if r < self.loss + self.corrupt and data:
            self.corrupted += 1
            b = bytearray(data)
            b[self.rng.randrange(len(b))] = self.rng.randrange(256)
            return bytes(b)
        return data

    def _run(self):
        socks = [self.front, self.back, self.state_in]
        while not self._stop.is_set():
            r, _, _ = select.select(socks, [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(4096)
                except OSError:
                    continue
                out = self._mangle(data)
                if out is None:
                    continue
                if s is self.front:
                    self.link_cmd_addr = addr
                    self.back.sendto(out, self.vehicle_addr)
                elif s is self.back and self.link_cmd_addr:
                    self.front.sendto(out, self.link_cmd_addr)
                elif s is self.state_in and self.link_state_addr:
                    self.state_out.sendto(out, self.link_state_addr)

    def close(self):
        self._stop.set()
        self._th.join()
        for s in (self.front, self.back, self.state_in, self.state_out):
            s.close()


def test_flyable_through_20_percent_loss_and_corruption():
    veh = TelloVehicle("127.0.0.1", 0, 0, auto_land_s=15.0, params=FAST)
    relay = LossyRelay(("127.0.0.1", veh.command_port), loss=0.2, corrupt=0.05, seed=7)
    veh.state_port = relay.state_in.getsockname()[1]
    # Retries sized for the loss: one answered exchange succeeds with p = 0.8^2 * 0.95^2 ~ 0.58, so nine
    # tries all fail with p ~ 4e-4.
    link = TelloLink("127.0.0.1", relay.front.getsockname()[1], 0, "127.0.0.1",
                     response_timeout=0.3, retries=8, evidence_s=1.0, land_timeout=27.0)
    relay.link_state_addr = ("127.0.0.1", link.state_port)
    veh.start()
    try:
        link.connect(timeout=10)
        link.takeoff(1.2)  # take-off, then an `up` (neither idempotent: verified through the state)
        assert veh.phase == "flying"
        assert veh.state.altitude == pytest.approx(1.2, abs=0.12)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            link.send_velocity(VelocityCommand(0.5, 0.0, 0.0, 0.0))
            time.sleep(0.05)
        assert veh.state.position[0] > 0.3
        link.land()
        assert veh.phase == "ground"
        assert relay.dropped > 0 and relay.corrupted > 0
        assert link.stats["malformed_state"] + link.stats["malformed_replies"] + veh.stats["malformed"] > 0
    finally:
        link.close()
        relay.close()
        veh.close()
