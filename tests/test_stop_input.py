"""Stop input: real UDP datagrams on loopback, a real pseudo-terminal for the keypress, thread safety."""
import os
import pty
import socket
import threading

import pytest

from neo_flight.config import SupervisorConfig
from neo_flight.errors import InvalidInputError
from neo_flight.types import Telemetry, VipTrack
from safety.stop import KeyStopWatcher, StopFlag, StopInput, UdpStopListener, parse_endpoint, send_stop
from safety.supervisor import Supervisor


@pytest.fixture
def stop_input():
    si = StopInput(SupervisorConfig(stop_endpoint="udp:127.0.0.1:0", stop_key=False)).start()
    yield si
    si.close()


def test_stop_datagram_latches_the_flag(stop_input):
    addr = stop_input.udp_address
    assert addr[0] == "127.0.0.1" and addr[1] > 0
    assert not stop_input.stopped and not stop_input.poll()
    assert send_stop(addr, "PING") == "PONG RUNNING"
    assert send_stop(addr, "stop\n") == "OK STOP"
    req = stop_input.poll()
    assert stop_input.stopped and req and req.command == "stop" and req.source.startswith("udp 127.0.0.1:")
    assert stop_input.poll() == req  # latched: the mission loop sees it on every frame
    assert send_stop(f"udp:127.0.0.1:{addr[1]}", "LAND") == "OK LAND"
    assert stop_input.poll() == req and stop_input.flag.count == 2  # the first request is kept
    assert send_stop(addr, "PING") == "PONG STOPPED"


@pytest.mark.parametrize("payload", [b"GO", b"RESUME", b"", b"STOP" * 40, b"\xff\xfe"])
def test_other_datagrams_are_refused(stop_input, payload):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(2.0)
        s.sendto(payload, stop_input.udp_address)
        reply, _ = s.recvfrom(256)
    assert reply.startswith(b"ERR")
    assert not stop_input.stopped and stop_input.udp.rejected == 1


def test_stop_lands_through_the_supervisor(stop_input):
    sup = Supervisor()
    sup._state = "follow"
    tel = Telemetry(0.0, True, "GUIDED", (0, 0, -1.5), 1.5, (0, 0, 0), (0, 0, 0), 80.0, 0.1, True)
    tr = VipTrack(0.0, 3.0, 0.0, 0.01, "tracking", 0.0)
    assert sup.update(0.0, track=tr, telemetry=tel, stop_requested=bool(stop_input.poll())).state == "follow"
    send_stop(stop_input.udp_address)
    d = sup.update(0.1, track=tr, telemetry=tel, stop_requested=bool(stop_input.poll()))
    assert d.state == "land" and d.cause == "operator_stop"


@pytest.mark.parametrize("bad", ["127.0.0.1:14650", "tcp:127.0.0.1:1", "udp:127.0.0.1:x", "udp::5", "udp:h:70000"])
def test_bad_endpoints_are_refused_with_the_expected_form(bad):
    with pytest.raises(InvalidInputError, match="udp"):
        parse_endpoint(bad)


def test_port_in_use_is_a_clear_error(stop_input):
    port = stop_input.udp_address[1]
    with pytest.raises(InvalidInputError, match="stop_endpoint"):
        UdpStopListener(StopFlag(), f"udp:127.0.0.1:{port}")


def test_disabled_endpoint_has_no_listener():
    si = StopInput(SupervisorConfig(stop_endpoint=None, stop_key=False))
    assert si.udp is None and si.udp_address is None
    si.request("app")
    assert si.stopped


def test_keypress_on_a_terminal_stops():
    master, slave = pty.openpty()
    stream = os.fdopen(slave, "r", closefd=True)
    flag = StopFlag()
    watcher = KeyStopWatcher(flag, stream).start()
    try:
        assert watcher.active
        os.write(master, b"x")  # not a stop key
        os.write(master, b"s")
        assert flag.wait(5.0)
        assert flag.poll().source == "key"
    finally:
        watcher.close()
        stream.close()
        os.close(master)


def test_keypress_watcher_never_reads_a_non_terminal():
    r, w = os.pipe()
    stream = os.fdopen(r, "r")
    flag = StopFlag()
    watcher = KeyStopWatcher(flag, stream).start()
    try:
        os.write(w, b"s\n")
        assert not watcher.active and not flag.wait(0.3)
        assert os.read(r, 16) == b"s\n"  # still there: nobody consumed it
    finally:
        watcher.close()
        stream.close()
        os.close(w)


def test_flag_is_thread_safe_and_keeps_the_first_request():
    flag = StopFlag()
    barrier = threading.Barrier(8)

    def hit(i):
        barrier.wait()
        for _ in range(50):
            flag.request(f"t{i}")

    threads = [threading.Thread(target=hit, args=(i,)) for i in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert flag.count == 400 and flag.stopped
    assert flag.take_new() is not None and flag.take_new() is None
    flag.reset()
    assert not flag.stopped and flag.poll() is None
