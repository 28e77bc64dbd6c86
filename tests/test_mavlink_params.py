"""The link's parameter side (drivers/mavlink_params.py) and the blackout term of the stopping envelope.

Over real loopback UDP: against MavlinkVehicle (which answers PARAM_SET as ArduCopter does), and against a
plain pymavlink autopilot written from the MAVLink parameter protocol that keeps its own GUID_TIMEOUT
(answers every PARAM_SET with its old value) or never answers. The firmware itself: tests/test_sitl_blackout.py.
"""
from __future__ import annotations

import logging
import threading
import time

import pytest

from controllers.envelope import blackout_hold_s, envelope_speed, required_room, stop_distance
from drivers.mavlink import MavlinkLink, mavlink, mavutil
from drivers.mavlink_params import HOLD_SETPOINTS
from neo_flight.config import LinkConfig
from neo_flight.errors import CommandRejected
from neo_flight.types import SimClock
from sim_sitl.dynamics import VehicleParams
from sim_sitl.mavlink_vehicle import MavlinkVehicle


def _lockstep(vehicle: MavlinkVehicle, **link_kw):
    clock = SimClock()

    def idle(dt: float) -> None:
        vehicle.step(dt)
        clock.advance(dt)

    link = MavlinkLink(f"udpout:127.0.0.1:{vehicle.port}", clock=clock, lockstep=True, idle=idle,
                       startup_grace=0.3, command_timeout=0.3, arm_retry_interval=0.2, **link_kw)
    return link, clock, idle


def test_connect_sets_the_vehicles_guided_timeout_and_the_stream_keeps_three_setpoints_inside_it():
    veh = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.3, heartbeat_hz=5.0, params=VehicleParams())
    link, clock, idle = _lockstep(veh)
    try:
        assert veh.guided_timeout == 3.0  # ArduCopter's default before we connect
        link.connect(timeout=3.0)
        assert link._wait_until(lambda: link.setpoint_hold_s is not None, 2.0)
        want = LinkConfig().guided_timeout_s
        assert link.setpoint_hold_s == pytest.approx(want, abs=1e-3)
        assert veh.guided_timeout == pytest.approx(want, abs=1e-3), "PARAM_SET changed the vehicle's behaviour"
        assert link.stream_period <= want / HOLD_SETPOINTS + 1e-9
        assert link.read_param("GUID_TIMEOUT") == pytest.approx(want, abs=1e-3)
        assert blackout_hold_s(link, 0.5) == pytest.approx(want, abs=1e-3), "the confirmed value wins"
    finally:
        link.close()
        veh.close()


class StubbornAutopilot:
    """An ArduPilot-like heartbeat source on UDP that keeps GUID_TIMEOUT at `keep` (PARAM_VALUE with the old
    value, as a firmware refusing or clamping the set answers), or never answers PARAM_SET (`keep=None`)."""

    def __init__(self, keep: float | None) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.port = self.conn.port.getsockname()[1]
        self.keep = keep
        self.sets = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:  # udpin: sent once the link has spoken
                next_hb = time.monotonic() + 0.2
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, mavlink.MAV_STATE_STANDBY)
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.02)
            except OSError:
                return
            if msg is not None and msg.get_type() == "PARAM_SET":
                self.sets += 1
                if self.keep is not None:
                    self.conn.mav.param_value_send(msg.param_id.encode(), self.keep, mavlink.MAV_PARAM_TYPE_REAL32,
                                                   1, 0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


def test_a_firmware_that_keeps_its_own_timeout_is_refused_at_arming():
    ap = StubbornAutopilot(keep=3.0)
    link = MavlinkLink(f"udpout:127.0.0.1:{ap.port}")
    try:
        link.connect(timeout=5.0)
        with pytest.raises(CommandRejected, match="GUID_TIMEOUT = 3.0 s"):
            link.arm(timeout=2.0)
        assert link.setpoint_hold_s == pytest.approx(3.0)
        assert blackout_hold_s(link, 0.1) == pytest.approx(3.0), "the envelope counts what the firmware keeps"
    finally:
        link.close()
        ap.close()


def test_a_firmware_that_never_answers_gets_three_tries_and_a_clear_warning(caplog):
    caplog.set_level(logging.WARNING, logger="drivers.mavlink")
    ap = StubbornAutopilot(keep=None)
    link = MavlinkLink(f"udpout:127.0.0.1:{ap.port}")
    try:
        link.connect(timeout=5.0)
        deadline = time.monotonic() + 5.0
        while link._hold_state == "pending" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link._hold_state == "silent" and ap.sets == 3
        assert link.setpoint_hold_s is None
        assert any("did not confirm GUID_TIMEOUT" in r.getMessage() for r in caplog.records)
        assert blackout_hold_s(link, 0.1) == pytest.approx(0.1), "the envelope counts the configured value"
    finally:
        link.close()
        ap.close()


def test_the_blackout_term_is_the_latency_plus_the_hold():
    tau, a = 0.83, 1.5
    for v in (0.3, 1.0, 1.6):
        for lat, hold in ((0.3, 0.0), (0.3, 0.1), (0.2, 0.5)):
            room = required_room(v, lat + hold, tau, a)
            assert room == pytest.approx(v * (lat + hold) + stop_distance(v, tau, a) + 0.15)
            assert envelope_speed(room, lat + hold, tau, a) == pytest.approx(v, abs=1e-9)
    # the hold only lowers the allowed speed
    assert envelope_speed(2.0, 0.4, tau, a) < envelope_speed(2.0, 0.3, tau, a)
    assert blackout_hold_s(object(), None) == 0.0
