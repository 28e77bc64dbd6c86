"""Property-based fuzzing of MAVLink bytes into the link, over a real loopback UDP socket.

Each example sends a mix of well-formed messages with arbitrary field values (HEARTBEAT, SYS_STATUS,
GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE, STATUSTEXT, BATTERY_STATUS), the same frames with a flipped
byte, and raw garbage, then lets the link read them. The link must never raise, and the telemetry it reports must
stay a `Telemetry` with a battery that is unknown (NaN) or a percentage, a pack voltage that is unknown (NaN) or a
positive finite number, and no infinite position or velocity.
"""
from __future__ import annotations

import math
import socket
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil

from drivers.mavlink import MavlinkLink
from neo_flight.types import SimClock, Telemetry

FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
_ENC = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
u8, u16, u32 = st.integers(0, 255), st.integers(0, 65535), st.integers(0, 2**32 - 1)
i8, i16, i32 = st.integers(-128, 127), st.integers(-32768, 32767), st.integers(-2**31, 2**31 - 1)
f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)

messages = st.one_of(
    st.builds(lambda t, a, b, c, s: _ENC.heartbeat_encode(t, a, b, c, s), st.sampled_from([2, 13]),
              st.sampled_from([3, 12]), u8, u32, u8),
    st.builds(lambda v, r: _ENC.sys_status_encode(0, 0, 0, 500, v, -1, r, 0, 0, 0, 0, 0, 0), u16, i8),
    st.builds(lambda i, cells, ext, r: _ENC.battery_status_encode(i, 0, 0, 32767, cells, -1, -1, -1, r,
                                                                 voltages_ext=ext),
              st.sampled_from([0, 1]), st.lists(u16, min_size=10, max_size=10),
              st.lists(u16, min_size=4, max_size=4), i8),
    st.builds(lambda lat, lon, alt, rel, vx, vy, vz, hdg: _ENC.global_position_int_encode(
        1000, lat, lon, alt, rel, vx, vy, vz, hdg), i32, i32, i32, i32, i16, i16, i16, u16),
    st.builds(lambda x, y, z, vx, vy, vz: _ENC.local_position_ned_encode(1000, x, y, z, vx, vy, vz),
              f32, f32, f32, f32, f32, f32),
    st.builds(lambda r, p, y: _ENC.attitude_encode(1000, r, p, y, 0, 0, 0), f32, f32, f32),
    st.builds(lambda sev, text: _ENC.statustext_encode(sev, text.encode("utf-8", "replace")[:50]),
              u8, st.text(max_size=60)),
)


def _frame(msg) -> bytes:
    return msg.pack(_ENC)


def _flipped(data: bytes, where: int, bit: int) -> bytes:
    b = bytearray(data)
    b[where % len(b)] ^= 1 << bit
    return bytes(b)


datagrams = st.one_of(
    messages.map(_frame),
    st.tuples(messages.map(_frame), st.integers(0, 300), st.integers(0, 7)).map(lambda t: _flipped(*t)),
    st.binary(min_size=1, max_size=120),
    st.lists(messages.map(_frame), min_size=2, max_size=4).map(b"".join),
)


class _Rig:
    def __init__(self) -> None:
        self.clock = SimClock()
        self.link = MavlinkLink("udpin:127.0.0.1:0", clock=self.clock, lockstep=True,
                                idle=lambda dt: self.clock.advance(dt))
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", self.link.local_address[1])

    def close(self) -> None:
        self.tx.close()
        self.link.close()


_RIG: list[_Rig] = []


def _rig() -> _Rig:
    if not _RIG:
        _RIG.append(_Rig())
    return _RIG[0]


def teardown_module(module) -> None:
    for r in _RIG:
        r.close()


@FUZZ
@given(batch=st.lists(datagrams, min_size=1, max_size=12))
def test_mavlink_bytes_into_the_link(batch):
    rig = _rig()
    for d in batch:
        rig.tx.sendto(d, rig.addr)
    time.sleep(0.002)  # loopback delivery
    for _ in range(3):
        rig.link.poll()
        rig.clock.advance(0.05)
    tel = rig.link.telemetry()
    assert isinstance(tel, Telemetry)
    assert math.isnan(tel.battery) or 0.0 <= tel.battery <= 100.0, tel.battery
    v = tel.battery_voltage
    assert math.isnan(v) or (math.isfinite(v) and v > 0.0), v
    assert all(not math.isinf(v) for v in (*tel.position, *tel.velocity, tel.altitude)), tel
