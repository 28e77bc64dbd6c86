"""MavlinkLink against MavlinkVehicle over real loopback sockets (lockstep unless a test says otherwise)."""
from __future__ import annotations

import math
import random
import socket
import time

import pytest

from drivers.link import FlightLink
from drivers.mavlink import MavlinkLink, decode_mode, encode_mode, mavlink, mavutil
from neo_flight.errors import CommandRejected, InvalidInputError, LinkTimeout
from neo_flight.types import SimClock, VelocityCommand
from sim_sitl.dynamics import VehicleParams
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from lockstep_rig import DT, LockstepFlying



class Relay:
    """A seeded lossy UDP relay: link <-> relay <-> vehicle, dropping and corrupting datagrams."""

    def __init__(self, vehicle_port: int, seed: int, loss: float = 0.2, corrupt: float = 0.05) -> None:
        self.rng = random.Random(seed)
        self.loss, self.corrupt = loss, corrupt
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.front.setblocking(False)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.back.setblocking(False)
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.client: tuple[str, int] | None = None
        self.dropped = self.corrupted = self.passed = 0

    @property
    def port(self) -> int:
        return self.front.getsockname()[1]

    def _mangle(self, data: bytes) -> bytes | None:
        if self.rng.random() < self.loss:
            self.dropped += 1
            return None
        if self.rng.random() < self.corrupt:
            self.corrupted += 1
            b = bytearray(data)
            b[self.rng.randrange(len(b))] ^= 0xFF
            return bytes(b) + bytes([self.rng.randrange(256)])  # and trailing garbage
        self.passed += 1
        return data

    def pump(self) -> None:
        for src, dst in ((self.front, "vehicle"), (self.back, "client")):
            while True:
                try:
                    data, addr = src.recvfrom(65536)
                except BlockingIOError:
                    break
                if dst == "vehicle":
                    self.client = addr
                out = self._mangle(data)
                if out is None:
                    continue
                target = self.vehicle if dst == "vehicle" else self.client
                if target is not None:
                    (self.back if dst == "vehicle" else self.front).sendto(out, target)

    def close(self) -> None:
        self.front.close()
        self.back.close()


class Rig(LockstepFlying):
    """A SimClock, one vehicle and one lockstep link, all stepped together."""

    def __init__(self, vehicle_kw: dict | None = None, link_kw: dict | None = None,
                 relay_seed: int | None = None, tmp_path=None) -> None:
        self.clock = SimClock()
        # The quick generic airframe (the link's logic under test, not the firmware-tuned response).
        kw = dict(time_to_ready=0.3, heartbeat_hz=5.0, params=VehicleParams(), land_disarm_s=0.5)
        kw.update(vehicle_kw or {})
        self.vehicle = MavlinkVehicle("udpin:127.0.0.1:0", **kw)
        self.extra: list = []  # other things to step (test GCS, rogue systems)
        self.relay = Relay(self.vehicle.port, relay_seed) if relay_seed is not None else None
        port = self.relay.port if self.relay else self.vehicle.port
        lkw = dict(clock=self.clock, lockstep=True, idle=self.idle, startup_grace=0.3,
                   command_timeout=0.3, mode_timeout=2.0, arm_retry_interval=0.2)
        lkw.update(link_kw or {})
        self.link = MavlinkLink(f"udpout:127.0.0.1:{port}", **lkw)

    def idle(self, dt: float) -> None:
        if self.relay:
            self.relay.pump()
        self.vehicle.step(dt)
        for f in self.extra:
            f(dt)
        if self.relay:
            self.relay.pump()
        self.clock.advance(dt)

    def fly_up(self, alt: float = 2.0) -> None:
        self.link.connect(timeout=3.0)
        self.link.arm(timeout=5.0)
        self.link.takeoff(alt)
        assert self.wait(lambda: self.link.telemetry().altitude > alt - 0.1, 10.0)

    def close(self) -> None:
        self.link.close()
        self.vehicle.close()
        if self.relay:
            self.relay.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_link_is_a_flight_link(rig):
    assert isinstance(rig.link, FlightLink)


def test_mode_tables_round_trip():
    for ap, name in (("ardupilot", "GUIDED"), ("ardupilot", "BRAKE"), ("px4", "OFFBOARD"), ("px4", "HOLD"),
                     ("px4", "AUTO.LAND")):
        canon, _, _, custom = encode_mode(ap, name)
        assert decode_mode(ap, custom) == canon
    assert encode_mode("px4", "OFFBOARD")[3] == 0x00060000
    assert encode_mode("px4", "HOLD")[3] == 0x03040000
    assert encode_mode("px4", "LAND")[3] == 0x06040000
    with pytest.raises(InvalidInputError):
        encode_mode("ardupilot", "WARP")


def test_connect_arm_takeoff_velocity_land(rig):
    link, veh = rig.link, rig.vehicle
    rig.fly_up(2.0)
    tel = link.telemetry()
    assert tel.armed and tel.mode == "GUIDED" and tel.link_ok and not tel.pilot_override
    start = veh.state.position
    yaw0 = veh.state.yaw
    rig.run(3.0, VelocityCommand(1.0, 0.5, 0.0, 0.0))
    end = veh.state.position
    # Body FRD -> NED with the vehicle's heading: it moved forward-right by about speed x time.
    c, s = math.cos(yaw0), math.sin(yaw0)
    dn, de = end[0] - start[0], end[1] - start[1]
    fwd, right = c * dn + s * de, -s * dn + c * de
    assert 2.0 < fwd < 3.1 and 1.0 < right < 1.6
    assert abs(end[2] - start[2]) < 0.2
    # The link's telemetry follows the vehicle.
    tel = link.telemetry()
    assert math.dist(tel.position, veh.state.position) < 0.3
    assert abs(tel.battery - rig.vehicle.state.battery_pct) <= 1.0 and rig.vehicle.state.battery_pct < 100.0
    # Yaw rate command turns the vehicle clockwise.
    rig.run(1.0, VelocityCommand(0.0, 0.0, 0.0, 0.5))
    assert 0.2 < (veh.state.yaw - yaw0) % (2 * math.pi) < 0.7
    # Streamer stats: commands went out at >= 10 Hz.
    assert link.stats.setpoints_sent >= 35
    link.land()
    assert rig.wait(lambda: not link.telemetry().armed, 15.0)
    tel = link.telemetry()
    assert tel.landed and tel.mode == "LAND" and tel.altitude < 0.05


def test_expired_command_sends_zero_then_stops(rig):
    link, veh = rig.link, rig.vehicle
    rig.fly_up(2.0)
    rig.run(1.0, VelocityCommand(1.0, 0.0, 0.0, 0.0))
    sent = link.stats.setpoints_sent
    rig.run(2.0)  # the mission loop hangs: no refresh
    assert link.stats.expired_commands == 1
    # Only the expiry period's resends plus the one zero setpoint went out: the stale one is not repeated.
    assert link.stats.setpoints_sent - sent <= int(0.5 / link.stream_period) + 2
    assert math.hypot(*veh.state.velocity[:2]) < 0.05
    # An already stale command is dropped, not sent.
    link.send_velocity(VelocityCommand(1.0, 0, 0, 0, t=rig.clock.now() - 1.0))
    assert link.stats.dropped_velocity == 1


def test_guided_timeout_when_companion_silent():
    r = Rig(vehicle_kw=dict(guided_timeout=0.5), link_kw=dict(guided_timeout_s=0.5))  # the link sets GUID_TIMEOUT
    try:
        r.fly_up(2.0)
        # A companion that dies mid-flight: its last target was "forward", then silence.
        r.link.send_velocity(VelocityCommand(2.0, 0, 0, 0, t=r.clock.now()))
        r.link.close()
        for _ in range(int(0.3 / DT)):
            r.vehicle.step(DT)
        assert math.hypot(*r.vehicle.state.velocity[:2]) > 0.5
        for _ in range(int(1.5 / DT)):
            r.vehicle.step(DT)
        st = r.vehicle.state
        assert math.hypot(*st.velocity[:2]) < 0.05 and st.armed and st.altitude > 1.5
        assert r.vehicle.mode == "GUIDED"  # the guided timeout stops, it does not land
    finally:
        r.close()


class GroundStation:
    """A ground station (system 255) speaking to the vehicle beside the companion."""

    def __init__(self, port: int, clock: SimClock) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.clock = clock
        self.alive = True
        self.next_hb = 0.0

    def step(self, dt: float) -> None:
        while self.conn.recv_msg() is not None:
            pass
        if self.alive and self.clock.now() >= self.next_hb:
            self.next_hb = self.clock.now() + 1.0
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def test_gcs_failsafe_lands_when_ground_station_goes_silent():
    r = Rig(vehicle_kw=dict(gcs_timeout=1.0))
    gcs = GroundStation(r.vehicle.port, r.clock)
    r.extra.append(gcs.step)
    try:
        r.fly_up(2.0)
        r.run(2.0, VelocityCommand(0.5, 0, 0, 0))
        assert r.vehicle.mode == "GUIDED"  # the companion's heartbeat is not the GCS's, but the GCS is alive
        gcs.alive = False
        r.run(1.5, VelocityCommand(0.5, 0, 0, 0))
        assert r.vehicle.mode == "LAND"
        tel = r.link.telemetry()
        assert tel.mode == "LAND" and tel.pilot_override  # a mode change we did not ask for
        assert "GCS Failsafe" in r.vehicle.status_texts
        assert r.wait(lambda: not r.link.telemetry().armed, 10.0)
    finally:
        gcs.conn.close()
        r.close()


def test_no_gcs_failsafe_without_a_ground_station(rig):
    rig.vehicle.gcs_timeout = 0.5
    rig.fly_up(2.0)
    rig.run(2.0, VelocityCommand(0.5, 0, 0, 0))
    assert rig.vehicle.mode == "GUIDED" and rig.vehicle.state.armed


def test_pilot_override_reported_not_fought(rig):
    rig.fly_up(2.0)
    rig.run(1.0, VelocityCommand(1.0, 0, 0, 0))
    sent = dict(rig.vehicle.stats.commands)
    rig.vehicle.set_mode("LOITER")  # the pilot flips the mode switch
    rig.run(2.0, VelocityCommand(1.0, 0, 0, 0))
    tel = rig.link.telemetry()
    assert tel.pilot_override and tel.mode == "LOITER"
    assert rig.vehicle.mode == "LOITER"
    assert rig.vehicle.stats.commands.get("MAV_CMD_DO_SET_MODE", 0) == sent.get("MAV_CMD_DO_SET_MODE", 0)
    assert rig.link.stats.dropped_velocity > 0
    assert math.hypot(*rig.vehicle.state.velocity[:2]) < 0.1  # LOITER holds; our velocity is not applied


def test_refused_modes_are_reported():
    r = Rig(vehicle_kw=dict(time_to_ready=5.0))
    try:
        r.link.connect(timeout=3.0)
        with pytest.raises(CommandRejected) as exc:
            r.link.set_mode("GUIDED")  # no position estimate yet
        assert exc.value.result == mavlink.MAV_RESULT_FAILED
        assert "requires position" in str(exc.value)
        with pytest.raises(CommandRejected):
            r.link.set_mode("AUTO")  # not implemented by this vehicle
        with pytest.raises(InvalidInputError):
            r.link.set_mode("WARP")
        with pytest.raises(CommandRejected) as exc:
            r.link.arm(timeout=1.0)
        assert "PreArm" in str(exc.value) or "requires position" in str(exc.value)
    finally:
        r.close()


def test_arm_retries_through_prearm_refusals():
    r = Rig(vehicle_kw=dict(time_to_ready=1.5))
    try:
        r.link.connect(timeout=3.0)
        r.link.arm(timeout=5.0)
        assert r.link.telemetry().armed and r.clock.now() >= 1.5
    finally:
        r.close()


def test_second_system_ignored_and_counted():
    clock = SimClock()
    veh = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.2, heartbeat_hz=5.0)
    rogue = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.2, heartbeat_hz=5.0, system_id=2)

    def idle(dt: float) -> None:
        veh.step(dt)
        rogue.step(dt)
        clock.advance(dt)

    link = MavlinkLink("udpin:127.0.0.1:0", clock=clock, lockstep=True, idle=idle, target_system=1,
                       startup_grace=0.2, command_timeout=0.3)
    # Both vehicles are told to talk to the link's port (as two autopilots on one radio net would).
    port = link.local_address[1]
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=2, source_component=1)
    try:
        for v in (veh, rogue):
            v._conn.close()
        veh._conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        rogue._conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=2, source_component=1)
        rogue.set_mode("LOITER")
        link.connect(timeout=3.0)
        link._wait_until(lambda: False, 1.0)
        assert link.target_system == 1
        assert link.telemetry().mode == "STABILIZE"  # the rogue's LOITER is not ours
        assert link.stats.foreign_packets > 5
        link.arm(timeout=3.0)
        assert veh.state.armed and not rogue.state.armed
    finally:
        sender.close()
        link.close()
        veh.close()
        rogue.close()


def _lossy_flight(seed: int):
    r = Rig(relay_seed=seed, link_kw=dict(command_timeout=0.3, command_retries=8, mode_timeout=4.0))
    try:
        r.link.connect(timeout=5.0)
        r.link.arm(timeout=10.0)
        r.link.takeoff(2.0)
        assert r.wait(lambda: r.link.telemetry().altitude > 1.9, 10.0)
        r.run(2.0, VelocityCommand(1.0, 0, 0, 0))
        r.link.land()
        assert r.wait(lambda: not r.link.telemetry().armed, 15.0)
        return r.vehicle.state.position, r.link.stats, r.relay, r.vehicle.stats
    finally:
        r.close()


def test_lossy_corrupting_relay_still_flyable_and_deterministic():
    pos1, stats1, relay1, vstats1 = _lossy_flight(seed=7)
    assert relay1.dropped > 50 and relay1.corrupted > 10
    assert stats1.bad_data + vstats1.bad_data > 0  # corrupt bytes seen and survived
    assert stats1.seq_gaps > 0 and stats1.lost_packets > 0
    assert 1.5 < pos1[0] < 2.6 and pos1[2] == 0.0
    pos2, stats2, relay2, _ = _lossy_flight(seed=7)
    assert pos2 == pos1 and relay2.dropped == relay1.dropped  # same seed, same flight


def test_signing_right_key_accepted_wrong_key_rejected():
    key = "correct horse battery staple"
    r = Rig(vehicle_kw=dict(signing_key=key), link_kw=dict(signing_key=key))
    try:
        r.fly_up(1.5)
        assert r.link.stats.bad_signature == 0 and r.vehicle.stats.bad_signature == 0
    finally:
        r.close()
    r = Rig(vehicle_kw=dict(signing_key=key), link_kw=dict(signing_key="wrong key"))
    try:
        with pytest.raises(LinkTimeout, match="signing"):
            r.link.connect(timeout=1.0)
        assert r.link.stats.bad_signature > 0
        assert r.vehicle.stats.bad_signature > 0
        assert not r.vehicle.state.armed
    finally:
        r.close()


def test_tlog_reads_back_with_pymavlink(tmp_path):
    path = tmp_path / "flight.tlog"
    r = Rig(link_kw=dict(tlog=str(path)))
    try:
        r.fly_up(1.5)
        r.run(0.5, VelocityCommand(0.5, 0, 0, 0))
        sent = r.link.stats.sent
    finally:
        r.close()
    log = mavutil.mavlink_connection(str(path))
    types: dict[str, int] = {}
    ours = 0
    while True:
        m = log.recv_msg()
        if m is None:
            break
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
        if m.get_srcSystem() == 1 and m.get_srcComponent() == 191:
            ours += 1
    assert ours == sent  # every message out
    assert types.get("SET_POSITION_TARGET_LOCAL_NED", 0) >= 4
    assert types.get("COMMAND_ACK", 0) >= 3 and types.get("ATTITUDE", 0) > 5  # and in


def test_link_ok_flips_on_silence(rig):
    rig.link.heartbeat_timeout = 0.5
    rig.link.connect(timeout=3.0)
    assert rig.link.telemetry().link_ok
    rig.vehicle.inject_fault("blackout", 2.0)
    rig.run(1.0)
    tel = rig.link.telemetry()
    assert not tel.link_ok and tel.heartbeat_age > 0.5
    rig.run(1.5)
    assert rig.link.telemetry().link_ok


def test_realtime_threads_fly(tmp_path):
    """The default threaded link against the real-time vehicle."""
    veh = MavlinkVehicle("tcpin:127.0.0.1:0", time_to_ready=0.2, heartbeat_hz=5.0, realtime=True)
    link = MavlinkLink(f"tcp:127.0.0.1:{veh.port}", startup_grace=0.2, command_timeout=0.5)
    try:
        link.connect(timeout=5.0)
        link.arm(timeout=5.0)
        link.takeoff(1.0)
        deadline = time.monotonic() + 5.0
        while link.telemetry().altitude < 0.9 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link.telemetry().altitude >= 0.9
        x0 = veh.state.position[0]
        for _ in range(10):
            link.send_velocity(VelocityCommand(1.0, 0, 0, 0))
            time.sleep(0.1)
        assert veh.state.position[0] - x0 > 0.3
        link.land()
    finally:
        link.close()
        veh.close()
