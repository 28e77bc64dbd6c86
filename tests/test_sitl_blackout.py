"""An uplink blackout on the real ArduCopter firmware (SITL from ../shared/sitl; skipped where absent).

During a blackout nothing we send arrives, so the firmware flies our last velocity setpoint until its own
GUID_TIMEOUT runs out. The link sets that timeout at connect (link.guided_timeout_s, verified by the
firmware's PARAM_VALUE), and the stopping envelope counts it (equation 1' in controllers/envelope.py).
Here the blackout is applied by the runner's loopback relay (sim_sitl/relay.py) while a second ground
station, straight on SERIAL1 and so outside the blackout, watches where the drone really goes.
All durations are on the autopilot's own clock (time_boot_ms).
"""
from __future__ import annotations

import math
import time

import pytest

from controllers.envelope import required_room
from drivers.mavlink import MavlinkLink
from neo_flight.config import LinkConfig, VehicleConfig
from neo_flight.types import VelocityCommand
from sim_sitl.autopilot_clock import AutopilotClock
from sim_sitl.relay import LinkRelay
from sitl_rig import ArduCopterSitl, Gcs, need_arducopter, wait

SPEEDUP = 5.0
V_MPS = 1.0
#: ArduCopter's own GUID_TIMEOUT default on this build (read with PARAM_REQUEST_READ), s.
FIRMWARE_DEFAULT_S = 3.0


def _positions(gcs: Gcs, since: int) -> list[tuple[float, float, float]]:
    """(autopilot s, north, east) of every LOCAL_POSITION_NED the watching GCS got after index `since`."""
    with gcs._lock:
        msgs = gcs.messages[since:]
    return [(m.time_boot_ms / 1000.0, m.x, m.y) for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]


@pytest.fixture()
def rig(tmp_path):
    need_arducopter()
    sitl = ArduCopterSitl(tmp_path, speedup=SPEEDUP)
    link = relay = gcs = None
    try:
        sitl.start()
        clock = AutopilotClock(lambda: link.autopilot_time_s if link is not None else None)
        relay = LinkRelay(sitl.url(0), clock)
        link = MavlinkLink.from_config(LinkConfig(), url=relay.url, clock=clock)
        link.connect(timeout=20.0)
        gcs = Gcs(sitl.url(1), heartbeat_hz=2.0 * SPEEDUP)
        yield sitl, link, relay, gcs, clock
    finally:
        for part in (gcs, link, relay):
            if part is not None:
                part.close()
        sitl.stop()


def test_the_link_sets_guid_timeout_and_a_blackout_stops_within_the_envelope(rig):
    sitl, link, relay, gcs, clock = rig
    want = LinkConfig().guided_timeout_s
    assert wait(lambda: link.setpoint_hold_s is not None, 10.0), "the firmware confirmed GUID_TIMEOUT"
    assert link.setpoint_hold_s == pytest.approx(want, abs=1e-3)
    assert gcs.get_param("GUID_TIMEOUT") == pytest.approx(want, abs=1e-3), "a second GCS reads the same value"

    link.arm(timeout=90.0)
    link.takeoff(2.0)
    assert wait(lambda: link.telemetry().altitude > 1.8, 30.0), link.telemetry()
    gcs.stream("LOCAL_POSITION_NED", 20.0)
    t0 = clock.now()
    while clock.now() - t0 < 5.0:  # steady 1 m/s forward
        link.send_velocity(VelocityCommand(V_MPS, 0.0, 0.0, 0.0))
        time.sleep(0.01)
    v = link.telemetry().velocity
    assert math.hypot(v[0], v[1]) > 0.9 * V_MPS

    mark = len(gcs.messages)
    relay.inject_fault("blackout", 6.0)
    t_dark = clock.now()
    while clock.now() - t_dark < 6.0:  # the mission does not know yet: it keeps commanding 1 m/s
        link.send_velocity(VelocityCommand(V_MPS, 0.0, 0.0, 0.0))
        time.sleep(0.01)
    link.hold()
    track = _positions(gcs, mark)
    assert len(track) > 40, "the watching GCS saw the blackout through"
    t_start, n0, e0 = track[0]
    speeds = [(t1, math.hypot(n1 - n, e1 - e) / (t1 - t)) for (t, n, e), (t1, n1, e1) in zip(track, track[1:])
              if t1 - t > 0.02]
    stopped_at = next(t for t, s in speeds if s < 0.1)
    _, n_stop, e_stop = next(p for p in track if p[0] >= stopped_at)
    travel = math.hypot(n_stop - n0, e_stop - e0)
    took = stopped_at - t_start
    # The firmware stopped by itself after GUID_TIMEOUT plus its own stop (about 1.2 s from 1 m/s here),
    # long before its 3 s default would have let it go on.
    assert took < want + 2.0, f"stopped {took:.2f} s after the blackout began"
    assert took < FIRMWARE_DEFAULT_S, "the default timeout did not decide"
    # The envelope's own bound (1'): one stream period of transport + T_hold at v, then S_stop(v), + margin.
    veh = VehicleConfig()
    bound = required_room(V_MPS, link.stream_period + want, veh.velocity_tau_s, veh.max_decel_mps2)
    assert 0.3 < travel <= bound, f"travelled {travel:.2f} m under the blackout, envelope bound {bound:.2f} m"
