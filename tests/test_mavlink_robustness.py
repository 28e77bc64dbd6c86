"""Link robustness on loopback sockets: TCP drop and reconnect, binding to the right system, udpin peer,
bad URLs. The vehicle is the simulated one (lockstep, SimClock); the sockets are real."""
from __future__ import annotations

import logging
import socket

import pytest

from drivers.mavlink import MavlinkLink, mavutil
from neo_flight.errors import ConfigError, LinkLost
from neo_flight.types import SimClock, VelocityCommand
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from lockstep_rig import DT, LockstepFlying


class TcpFront:
    """A TCP server (like ArduPilot SITL's) bridging one client to a UDP vehicle; can drop and refuse."""

    def __init__(self, vehicle_port: int) -> None:
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.setblocking(False)
        self.listener: socket.socket | None = None
        self.port = 0
        self.client: socket.socket | None = None
        self.accepted = 0
        self.listen()

    def listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", self.port))
        s.listen(1)
        s.setblocking(False)
        self.listener, self.port = s, s.getsockname()[1]

    def drop(self, refuse: bool) -> None:
        """Close the client's connection (the autopilot went away); `refuse`: stop listening too."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if refuse and self.listener is not None:
            self.listener.close()
            self.listener = None

    def pump(self) -> None:
        if self.client is None and self.listener is not None:
            try:
                self.client, _ = self.listener.accept()
                self.client.setblocking(False)
                self.accepted += 1
            except BlockingIOError:
                pass
        if self.client is not None:
            try:
                while data := self.client.recv(65536):
                    self.udp.sendto(data, self.vehicle)
            except BlockingIOError:
                pass
        while True:
            try:
                data, _ = self.udp.recvfrom(65536)
            except BlockingIOError:
                break
            if self.client is not None:
                try:
                    self.client.sendall(data)
                except OSError:
                    pass

    def close(self) -> None:
        self.drop(refuse=True)
        self.udp.close()


class TcpRig(LockstepFlying):
    def __init__(self) -> None:
        self.clock = SimClock()
        self.vehicle = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.3, heartbeat_hz=5.0)
        self.front = TcpFront(self.vehicle.port)
        self.link = MavlinkLink(f"tcp:127.0.0.1:{self.front.port}", clock=self.clock, lockstep=True,
                                idle=self.idle, startup_grace=0.3, command_timeout=0.3, mode_timeout=2.0,
                                arm_retry_interval=0.2)

    def idle(self, dt: float) -> None:
        self.front.pump()
        self.vehicle.step(dt)
        self.front.pump()
        self.clock.advance(dt)

    def close(self) -> None:
        self.link.close()
        self.front.close()
        self.vehicle.close()


def test_tcp_drop_is_reported_then_reconnects_with_backoff_and_resumes(capfd):
    rig = TcpRig()
    try:
        link, veh = rig.link, rig.vehicle
        link.connect(timeout=3.0)
        link.arm(timeout=5.0)
        link.takeoff(2.0)
        assert rig.wait(lambda: link.telemetry().altitude > 1.9, 10.0)
        asked0 = veh.stats.commands.get("MAV_CMD_SET_MESSAGE_INTERVAL", 0)
        rig.front.drop(refuse=True)  # the autopilot closes the socket and is not back for 3 s
        rig.run(0.2)
        assert not link.telemetry().link_ok and link.stats.link_drops == 1
        with pytest.raises(LinkLost, match="reconnecting"):
            link.send_velocity(VelocityCommand(1.0, 0.0, 0.0, 0.0))
        rig.run(2.8)
        # Bounded exponential backoff (0.2, 0.4, 0.8, 1.6 s ...): a handful of tries, not a busy loop.
        assert 2 <= link.stats.reconnect_failures <= 6
        rig.front.listen()
        t_back = rig.clock.now()
        while not link.telemetry().link_ok and rig.clock.now() - t_back < 6.0:
            rig.run(DT)  # waiting calls would raise LinkLost while it is down: pump as a mission loop does
        assert link.telemetry().link_ok
        assert rig.clock.now() - t_back <= 5.0 + 0.5, "the backoff is bounded (5 s at most)"
        assert link.stats.reconnects == 1 and rig.front.accepted == 2
        rig.run(0.5)
        assert veh.stats.commands.get("MAV_CMD_SET_MESSAGE_INTERVAL", 0) > asked0, "streams asked again"
        start = veh.state.position
        rig.run(2.0, VelocityCommand(1.0, 0.0, 0.0, 0.0))
        moved = ((veh.state.position[0] - start[0]) ** 2 + (veh.state.position[1] - start[1]) ** 2) ** 0.5
        assert moved > 1.0, "the link resumed commanding the same vehicle"
    finally:
        rig.close()
    out = capfd.readouterr()
    assert "EOF on TCP socket" not in out.out + out.err and len(out.out) < 2000


def _udp_pair(link_kw: dict, rogue_first: bool = True):
    clock = SimClock()
    link = MavlinkLink("udpin:127.0.0.1:0", clock=clock, lockstep=True, startup_grace=0.3, **link_kw)
    port = link.local_address[1]
    veh = MavlinkVehicle(f"udpout:127.0.0.1:{port}", time_to_ready=0.2, heartbeat_hz=5.0, system_id=1)
    rogue = MavlinkVehicle(f"udpout:127.0.0.1:{port}", time_to_ready=0.2, heartbeat_hz=5.0, system_id=2)

    def idle(dt: float) -> None:
        rogue.step(dt)
        if not rogue_first or clock.now() > 0.5:
            veh.step(dt)
        clock.advance(dt)

    link._idle = idle
    return clock, link, veh, rogue


def test_default_target_system_1_ignores_a_foreign_system_that_speaks_first():
    clock, link, veh, rogue = _udp_pair({})
    try:
        link.connect(timeout=3.0)
        assert link.target_system == 1 and link.stats.foreign_packets > 0
        link.arm(timeout=5.0)
        assert veh.state.armed and not rogue.state.armed
    finally:
        for x in (link, veh, rogue):
            x.close()


def test_auto_target_learns_the_first_heartbeat_and_logs_it(caplog):
    caplog.set_level(logging.INFO, logger="drivers.mavlink")
    clock, link, veh, rogue = _udp_pair({"target_system": "auto"})
    try:
        link.connect(timeout=3.0)
        assert link.target_system == 2
        assert any("auto: bound to system 2" in r.getMessage() for r in caplog.records)
    finally:
        for x in (link, veh, rogue):
            x.close()


def test_udpin_replies_only_to_the_bound_peer():
    clock = SimClock()
    link = MavlinkLink("udpin:127.0.0.1:0", clock=clock, lockstep=True, startup_grace=0.3, command_timeout=0.3)
    port = link.local_address[1]
    veh = MavlinkVehicle(f"udpout:127.0.0.1:{port}", time_to_ready=0.2, heartbeat_hz=5.0)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.bind(("127.0.0.1", 0))
    junk.setblocking(False)
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=77, source_component=1)

    def idle(dt: float) -> None:
        junk.sendto(b"\xfd\x09garbage" * 3, ("127.0.0.1", port))
        stranger.mav.heartbeat_send(6, 8, 0, 0, 0)  # a GCS-type heartbeat from a stranger
        veh.step(dt)
        clock.advance(dt)

    link._idle = idle
    try:
        idle(DT)  # the garbage and the stranger speak before the vehicle
        link.connect(timeout=3.0)
        link.arm(timeout=5.0)
        link._wait_until(lambda: False, 2.0)
        with pytest.raises(BlockingIOError):
            junk.recvfrom(65536)
        assert stranger.recv_msg() is None
        assert link.stats.heartbeats_sent >= 2 and veh.state.armed
    finally:
        link.close()
        veh.close()
        junk.close()
        stranger.close()


@pytest.mark.parametrize("url", ["nonsense", "udpout:256.1.1.1:5", "tcp:127.0.0.1:99999", "udpin:0.0.0.0"])
def test_bad_urls_get_a_clear_error_at_start(url):
    with pytest.raises(ConfigError, match="link URL"):
        MavlinkLink(url)
