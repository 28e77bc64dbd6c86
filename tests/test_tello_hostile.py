"""TelloLink against a hostile network, over real loopback UDP: a drone answering `error` to `command`, a
spoofer on another address, and packets from the drone's own address with values no Tello can report."""
from __future__ import annotations

import socket
import threading
import time

import pytest

from drivers.tello import CONNECT_BACKOFF_S, TelloLink, format_state
from drivers.tello_state import STATE_RANGES, state_problems
from neo_flight.errors import LinkTimeout
from sitl_rig import wait

GOOD = {"pitch": 0, "roll": 0, "yaw": 0, "vgx": 0, "vgy": 0, "vgz": 0, "templ": 60, "temph": 62, "tof": 10,
        "h": 0, "bat": 87, "baro": 12.3, "time": 0, "agx": 0.0, "agy": 0.0, "agz": -1000.0}


class _FakeTello:
    """A UDP peer on 127.0.0.1 that answers every command with `reply` and counts what it received."""

    def __init__(self, reply: bytes = b"error") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.reply, self.received, self._stop = reply, 0, threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(1024)
            except (socket.timeout, OSError):
                continue
            self.received += 1
            self.sock.sendto(self.reply, addr)

    def send_state(self, fields: dict, port: int) -> None:
        self.sock.sendto(format_state(fields).encode("ascii"), ("127.0.0.1", port))

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=2)
        self.sock.close()


@pytest.fixture
def fake():
    f = _FakeTello()
    yield f
    f.close()


def test_connect_backs_off_when_the_drone_answers_error(fake):
    link = TelloLink("127.0.0.1", fake.port, 0, "127.0.0.1", response_timeout=0.2)
    try:
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout):
            link.connect(timeout=2.0)
        assert time.monotonic() - t0 < 3.5
    finally:
        link.close()
    # each try is `command` plus its retries; tries are spaced 0.1, 0.2, 0.4, 0.8, 1.0 s apart: a handful in 2 s
    tries = 1 + int(2.0 / CONNECT_BACKOFF_S[0])
    assert fake.received <= tries * (1 + link.retries), fake.received
    assert link.stats["connect_retries"] >= 2


def test_state_only_from_the_drones_host(fake):
    link = TelloLink("127.0.0.1", fake.port, 0, "127.0.0.1")
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.bind(("127.0.0.2", 0))
    try:
        fake.send_state(GOOD, link.state_port)
        assert _wait(lambda: link.stats["state_packets"] == 1)
        for _ in range(20):  # battery 3 %, height 4.5 m, from another address
            spoofer.sendto(format_state({**GOOD, "bat": 3, "h": 450}).encode(), ("127.0.0.1", link.state_port))
        assert _wait(lambda: link.stats["foreign_state"] == 20)
        assert link.stats["state_packets"] == 1
        assert link.state.battery == 87 and link.state.height == 0.0
    finally:
        spoofer.close()
        link.close()


def test_absurd_values_from_the_drone_are_dropped_and_counted(fake):
    link = TelloLink("127.0.0.1", fake.port, 0, "127.0.0.1")
    try:
        fake.send_state(GOOD, link.state_port)
        assert _wait(lambda: link.stats["state_packets"] == 1)
        for bad in ({"vgx": 30000}, {"bat": 101}, {"h": 4500}, {"yaw": 720}, {"vgz": -81}):
            fake.send_state({**GOOD, **bad}, link.state_port)
        assert _wait(lambda: link.stats["out_of_range_state"] == 5)
        fake.send_state({**GOOD, "vgx": 80, "tof": 6553}, link.state_port)  # the limits themselves are fine
        assert _wait(lambda: link.stats["state_packets"] == 2)
        st = link.state
        assert st.velocity[0] == pytest.approx(8.0) and st.tof != st.tof  # 6553: no ToF reading (NaN)
        assert abs(link._pos_ne[0]) < 8.0  # dead reckoning never saw 3 km/s
    finally:
        link.close()


@pytest.mark.parametrize("key", sorted(STATE_RANGES))
def test_every_field_has_a_range_that_bites(key):
    lo, hi = STATE_RANGES[key]
    assert state_problems({key: hi}) == [] and state_problems({key: lo}) == []
    assert state_problems({key: hi + 1}) and state_problems({key: lo - 1})


def _wait(pred, timeout=3.0) -> bool:
    return wait(pred, timeout, period=0.01)
