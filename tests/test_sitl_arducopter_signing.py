"""MAVLink 2 signing on the real ArduCopter firmware (SITL from ../shared/sitl; skipped where absent).

A ground station on SERIAL0 (SITL's first TCP port) sets the key with SETUP_SIGNING. ArduPilot accepts
unsigned packets on channel 0 whatever the key (its `accept_unsigned_callback`), so the signed flight runs
on SERIAL1 (tcp 5762 + 10 I), where a wrong key gets nothing through. The firmware drops bad packets
silently: the operator's error comes from the link.
"""
from __future__ import annotations

import hashlib
import time

import pytest

from drivers.mavlink import MavlinkLink, mavlink
from neo_flight.errors import LinkTimeout
from neo_flight.types import VelocityCommand
from sitl_rig import ArduCopterSitl, Gcs, need_arducopter, wait

SPEEDUP = 5.0
KEY = hashlib.sha256(b"neoflight test key").digest()
WRONG = hashlib.sha256(b"not the key").digest()


def _signing_timestamp() -> int:
    """MAVLink signing time: 10 us units since 2015-01-01 00:00 UTC."""
    return int((time.time() - 1420070400) * 1e5)


def _is_signed(msg) -> bool:
    """MAVLink 2 incompat flag 0x01: the frame carries a signature."""
    buf = msg.get_msgbuf()
    return buf[0] == 0xFD and bool(buf[2] & 0x01)


def _ack(gcs: Gcs, timeout: float):
    mark = len(gcs.messages)
    gcs.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                   mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    return gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                        and gcs.messages.index(m) >= mark, timeout)


@pytest.fixture(scope="module")
def signed_sitl(tmp_path_factory):
    need_arducopter()
    sitl = ArduCopterSitl(tmp_path_factory.mktemp("arducopter_signing"), speedup=SPEEDUP)
    try:
        sitl.start()
        gcs0 = Gcs(sitl.url(0), heartbeat_hz=2.0 * SPEEDUP)
        try:
            assert gcs0.wait_for(lambda m: m.get_type() == "HEARTBEAT", 10.0) is not None
            gcs0.conn.mav.setup_signing_send(1, 1, list(KEY), _signing_timestamp())
            signed = gcs0.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1
                                   and _is_signed(m), 10.0)
            assert signed is not None, "the firmware signs what it sends once it has a key"
            # Channel 0 still takes unsigned packets on this build (ArduPilot's accept_unsigned_callback).
            ack = _ack(gcs0, 5.0)
        finally:
            gcs0.close()  # its unsigned packets, routed by the firmware, would reach the signed links
        yield sitl, ack
    finally:
        sitl.stop()


def test_channel_0_lets_unsigned_packets_through(signed_sitl):
    sitl, ack = signed_sitl
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_serial1_drops_unsigned_commands(signed_sitl):
    sitl, _ = signed_sitl
    gcs1 = Gcs(sitl.url(1), heartbeat_hz=2.0 * SPEEDUP)
    try:
        assert gcs1.wait_for(lambda m: m.get_type() == "HEARTBEAT", 10.0) is not None  # we still hear it
        assert _ack(gcs1, 3.0) is None, "an unsigned command on SERIAL1 gets no answer"
    finally:
        gcs1.close()


def test_wrong_key_gets_a_clear_error(signed_sitl):
    sitl, _ = signed_sitl
    link = MavlinkLink(sitl.url(1), signing_key=WRONG)
    try:
        with pytest.raises(LinkTimeout, match="no verifiable heartbeat: check the signing key"):
            link.connect(timeout=3.0)
        assert link.stats.bad_signature > 0
    finally:
        link.close()


def test_right_key_flies(signed_sitl):
    sitl, _ = signed_sitl
    # GUID_TIMEOUT 0.5 firmware-seconds: this wall-clock link's scaled stream (10 Hz on the firmware's clock)
    # cannot keep three setpoints inside the 0.1 s default at speedup 5 (see test_sitl_arducopter's fixture).
    link = MavlinkLink(sitl.url(1), signing_key=KEY, stream_hz=10.0 * SPEEDUP, command_expiry=0.5 / SPEEDUP,
                       startup_grace=5.0, guided_timeout_s=0.5)
    try:
        link.connect(timeout=10.0)
        link.arm(timeout=60.0)
        link.takeoff(1.5)
        assert wait(lambda: link.telemetry().altitude > 1.4, 30.0)
        t0 = link.autopilot_time_s
        while link.autopilot_time_s - t0 < 4.0:
            link.send_velocity(VelocityCommand(1.0, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        v = link.telemetry().velocity
        assert (v[0] ** 2 + v[1] ** 2) ** 0.5 > 0.8
        link.land()
        assert wait(lambda: not link.telemetry().armed, 60.0)
        assert link.stats.bad_signature == 0 and link.telemetry().link_ok
    finally:
        link.close()
