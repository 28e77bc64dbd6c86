"""The external-vehicle fault relay (sim_sitl/relay.py) on loopback: blackout and packet loss between a
real-time link and a vehicle on TCP (as ArduPilot SITL serves), whole MAVLink frames dropped."""
from __future__ import annotations

import time

from drivers.mavlink import MavlinkLink, mavlink
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from sim_sitl.relay import LinkRelay, split_frames
from sitl_rig import wait


def test_split_frames_keeps_whole_messages_and_garbage_apart():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.heartbeat_encode(2, 3, 0, 0, 0).pack(mav)
    buf = bytearray(b"xx" + hb + hb[:5])
    assert split_frames(buf) == [b"xx", hb] and bytes(buf) == hb[:5]


def test_blackout_and_packet_loss_through_the_relay():
    veh = MavlinkVehicle("tcpin:127.0.0.1:0", time_to_ready=0.2, heartbeat_hz=5.0, realtime=True)
    relay = LinkRelay(f"tcp:127.0.0.1:{veh.port}")
    link = MavlinkLink(relay.url, heartbeat_timeout=1.0)
    try:
        link.connect(timeout=5.0)
        assert wait(lambda: link.telemetry().link_ok, 3.0)
        relay.inject_fault("blackout", 2.0)
        assert wait(lambda: not link.telemetry().link_ok, 2.0), "no heartbeat through a blackout"
        assert wait(lambda: link.telemetry().link_ok, 4.0), "and back after it"
        got0, dropped0 = link.stats.received, relay.dropped
        relay.inject_fault("packet_loss", 2.0, rate=0.5, direction="downlink", seed=3)
        time.sleep(2.0)
        lost, passed = relay.dropped - dropped0, link.stats.received - got0
        assert 0.3 < lost / max(lost + passed, 1) < 0.7
        assert link.stats.bad_data == 0, "whole frames are dropped, never cut"
    finally:
        link.close()
        relay.close()
        veh.close()
