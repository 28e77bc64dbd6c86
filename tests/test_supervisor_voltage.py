"""Issue 12: the supervisor watches the pack voltage, not only the percentage.

A current-counting battery monitor (ArduCopter's BATT_MONITOR 4) never shows a sagging pack in the percentage,
so the link reads the pack voltage (SYS_STATUS voltage_battery, BATTERY_STATUS cells, as pymavlink encodes
them), and the supervisor lands when it stays below `battery_low_cell_v` a cell for `battery_low_voltage_s`,
and refuses take-off when it already is. Time is the supervisor's own argument: nothing here waits on a clock.
"""
from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass

import pytest

from drivers.mavlink import MavlinkLink, mavutil
from drivers.mavlink_telemetry import battery_status_volts, sys_status_volts
from neo_flight.config import FollowConfig, SupervisorConfig, config_from_mapping
from neo_flight.errors import ConfigError
from neo_flight.types import SimClock, Telemetry, VipTrack
from safety.supervisor import Supervisor
from sim_sitl.firmware_battery import volts

DT = 0.1
NO_CELL = 65535
M = mavutil.mavlink


# ---------------------------------------------------------------------- the link: real pymavlink messages

class LinkRig:
    """A MavlinkLink (lockstep, SimClock) fed pymavlink-encoded datagrams from system 1 over loopback UDP."""

    def __init__(self) -> None:
        self.clock = SimClock()
        self.link = MavlinkLink("udpin:127.0.0.1:0", clock=self.clock, lockstep=True,
                                idle=lambda dt: self.clock.advance(dt))
        self.enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", self.link.local_address[1])
        self.send(self.enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0))

    def send(self, msg) -> Telemetry:
        before = self.link.stats.received
        self.tx.sendto(msg.pack(self.enc), self.addr)
        for _ in range(200):  # loopback delivery: poll until the link has read it (no timed assertion)
            self.link.poll()
            if self.link.stats.received > before:
                break
            time.sleep(0.001)
        assert self.link.stats.received > before, "the datagram never reached the link"
        return self.link.telemetry()

    def sys_status(self, mv: int, pct: int = -1) -> Telemetry:
        return self.send(self.enc.sys_status_encode(0, 0, 0, 500, mv, -1, pct, 0, 0, 0, 0, 0, 0))

    def battery_status(self, cells: list[int], ext: tuple[int, ...] = (0, 0, 0, 0), pct: int = -1,
                       battery_id: int = 0) -> Telemetry:
        cells = list(cells) + [NO_CELL] * (10 - len(cells))
        return self.send(self.enc.battery_status_encode(battery_id, 0, 0, 32767, cells, -1, -1, -1, pct,
                                                        voltages_ext=ext))

    def close(self) -> None:
        self.tx.close()
        self.link.close()


@pytest.fixture
def rig():
    r = LinkRig()
    yield r
    r.close()


def test_the_voltage_is_unknown_before_any_battery_message(rig):
    assert math.isnan(rig.link.telemetry().battery_voltage)


def test_sys_status_voltage_battery_is_the_pack_voltage(rig):
    tel = rig.sys_status(11_340, pct=40)
    assert tel.battery_voltage == pytest.approx(11.34) and tel.battery == 40.0


def test_sys_status_unknown_voltage_keeps_the_last_reading(rig):
    rig.sys_status(11_100)
    assert rig.sys_status(NO_CELL).battery_voltage == pytest.approx(11.1)  # UINT16_MAX: not sent by autopilot
    assert rig.sys_status(0).battery_voltage == pytest.approx(11.1)  # ArduPilot without a battery monitor
    assert rig.link.stats.bad_data == 0  # "not sent" is not bad data


def test_battery_status_cells_are_summed_into_the_pack(rig):
    assert rig.battery_status([3_700, 3_710, 3_690]).battery_voltage == pytest.approx(11.1)


def test_battery_status_whole_pack_in_cell_0(rig):
    # common.xml: cell voltages not measured -> the pack in cell 0, the others UINT16_MAX
    assert rig.battery_status([14_800]).battery_voltage == pytest.approx(14.8)


def test_battery_status_pack_above_65_v_split_over_cells_0_and_1(rig):
    assert rig.battery_status([65_534, 4_466]).battery_voltage == pytest.approx(70.0)


def test_battery_status_voltages_ext_cells_11_to_14(rig):
    tel = rig.battery_status([3_600] * 10, ext=(3_600, 3_600, 0, 0))  # 12S: 0 in voltages_ext is "no cell"
    assert tel.battery_voltage == pytest.approx(12 * 3.6)


def test_battery_status_of_a_second_pack_is_not_the_primary(rig):
    rig.sys_status(11_100)
    assert rig.battery_status([4_000] * 6, battery_id=1).battery_voltage == pytest.approx(11.1)


def test_battery_status_without_any_cell_keeps_the_last_reading(rig):
    rig.battery_status([3_700] * 3)
    assert rig.battery_status([]).battery_voltage == pytest.approx(11.1)


@pytest.mark.parametrize("value", [math.nan, math.inf, -1, 70_000, "12000", None])
def test_garbage_sys_status_voltage_is_not_a_reading(value):
    assert sys_status_volts(value) is None or math.isnan(sys_status_volts(value))


@pytest.mark.parametrize("cells", [[math.nan, 3_700], [3_700, -5], "abc", 12])
def test_garbage_battery_status_cells_are_not_a_reading(cells):
    got = battery_status_volts(cells)
    assert got is None or math.isnan(got)


def test_the_link_drops_garbage_and_counts_it_never_raising(rig):
    """A hand-made message the way a broken decoder could deliver it reaches the handler, not the wire."""
    rig.sys_status(11_100)
    bad = rig.enc.battery_status_encode(0, 0, 0, 32767, [NO_CELL] * 10, -1, -1, -1, -1)
    bad.voltages = [float("nan"), 3_700]
    before = rig.link.stats.bad_data
    with rig.link._cond:
        rig.link._on_BATTERY_STATUS(bad, rig.clock.now())
    assert rig.link.stats.bad_data == before + 1
    assert rig.link.telemetry().battery_voltage == pytest.approx(11.1)


# ---------------------------------------------------------------------- the supervisor

CELLS = 3
CFG = SupervisorConfig(cue_lead_s=0.5, battery_cells=CELLS, battery_low_cell_v=3.5, battery_low_voltage_s=10.0)
LOW_V = 3.4 * CELLS  # 10.2 V: below 3.5 V a cell
OK_V = 3.8 * CELLS


@dataclass
class Vehicle:
    """Carries out the supervisor's actions and reports a pack voltage; the percentage stays healthy."""

    armed: bool = False
    mode: str = "STABILIZE"
    altitude: float = 0.0
    voltage: float = OK_V
    battery: float = 90.0
    landing: bool = False

    def apply(self, action: str) -> None:
        if action == "arm_takeoff" and not self.armed:
            self.armed, self.mode = True, "GUIDED"
        if self.armed and not self.landing:
            self.altitude = min(1.5, self.altitude + 0.5)
        if action == "land" and not self.landing:
            self.landing, self.mode = True, "LAND"
        if self.landing:
            self.altitude = max(0.0, self.altitude - 0.5)
            self.armed = self.altitude > 0.0

    def telemetry(self, t: float) -> Telemetry:
        return Telemetry(t=t, armed=self.armed, mode=self.mode, position=(0.0, 0.0, -self.altitude),
                         altitude=self.altitude, velocity=(0.0, 0.0, 0.0), attitude=(0.0, 0.0, 0.0),
                         battery=self.battery, heartbeat_age=0.1, link_ok=True, landed=self.altitude == 0.0,
                         battery_voltage=self.voltage)


class Mission:
    def __init__(self, config: SupervisorConfig = CFG, **vehicle) -> None:
        self.sup = Supervisor(config, FollowConfig())
        self.veh = Vehicle(**vehicle)
        self.t = 0.0

    def step(self):
        tr = VipTrack(t=self.t, distance=3.0, rate=0.0, variance=0.01, status="tracking", age=0.0)
        d = self.sup.update(self.t, track=tr, telemetry=self.veh.telemetry(self.t))
        self.veh.apply(d.action)
        self.t = round(self.t + DT, 6)
        return d

    def run(self, seconds: float):
        return [self.step() for _ in range(int(round(seconds / DT)))]

    def to_follow(self) -> "Mission":
        for _ in range(300):
            if self.step().state == "follow":
                return self
        raise AssertionError(f"never reached follow: {self.sup.transitions}")


def test_a_sustained_sag_lands_with_the_voltage_in_the_reason():
    m = Mission().to_follow()
    m.veh.voltage = LOW_V
    ds = m.run(9.5)
    assert all(d.state == "follow" for d in ds)  # not yet: the timer is 10 s
    ds = m.run(1.0)
    land = next(d for d in ds if d.state == "land")
    assert land.cause == "battery_low" and land.action == "hold"
    assert land.reason == "battery_low: pack 10.2 V (3.40 V/cell) below 3.50 V/cell for 10 s"
    assert m.sup.transitions[-1].state == "land"


def test_a_spike_shorter_than_the_timer_does_not_land_and_restarts_the_timer():
    m = Mission().to_follow()
    for _ in range(3):  # three 8 s sags under load, each recovering: 24 s low in all, never 10 s on end
        m.veh.voltage = LOW_V
        assert all(d.state == "follow" for d in m.run(8.0))
        m.veh.voltage = OK_V
        assert all(d.state == "follow" for d in m.run(0.5))
    m.veh.voltage = LOW_V
    assert all(d.state == "follow" for d in m.run(9.5))  # the timer restarted at the last recovery


def test_an_unknown_voltage_neither_lands_nor_clears_the_timer():
    m = Mission().to_follow()
    m.veh.voltage = LOW_V
    m.run(6.0)
    m.veh.voltage = math.nan  # a reading lost: proves neither recovery nor sag
    assert all(d.state == "follow" for d in m.run(6.0))
    m.veh.voltage = LOW_V
    d = m.step()
    assert d.state == "land" and "for 12 s" in d.reason


def test_nan_voltage_is_no_voltage_rule():
    m = Mission(voltage=math.nan).to_follow()
    assert all(d.state == "follow" for d in m.run(30.0))


def test_takeoff_refused_when_the_pack_is_already_low():
    m = Mission(voltage=LOW_V)
    ds = m.run(3.0)
    assert all(d.state == "preflight" and d.action == "none" for d in ds)
    assert ds[-1].reason == "not_ready: battery pack 10.2 V (3.40 V/cell) below 3.50 V/cell"
    assert not m.veh.armed
    m.veh.voltage = OK_V  # a charged pack: take-off goes ahead
    assert any(d.state == "takeoff" for d in m.run(1.0))


def test_takeoff_aborted_when_the_pack_reads_low_during_the_cue_lead():
    m = Mission()
    assert m.step().state == "takeoff"
    m.veh.voltage = LOW_V
    d = m.step()
    assert d.state == "preflight" and "V/cell" in d.reason and not m.veh.armed


@pytest.mark.parametrize("off", [dict(battery_cells=None), dict(battery_low_cell_v=None)])
def test_the_rule_is_off_without_a_cell_count_or_threshold(off):
    cfg = SupervisorConfig(cue_lead_s=0.5, **{**dict(battery_cells=CELLS, battery_low_cell_v=3.5), **off})
    m = Mission(cfg, voltage=LOW_V).to_follow()  # takes off: the rule does not apply
    assert all(d.state == "follow" for d in m.run(30.0))


def test_the_cell_count_scales_the_threshold():
    # 10.2 V is 2.55 V a cell on a 4S, so it lands; on a 2S it is 5.1 V a cell, nowhere near low
    m4 = Mission(SupervisorConfig(cue_lead_s=0.5, battery_cells=4, battery_low_voltage_s=0.0), voltage=4 * 3.8)
    m4.to_follow()
    m4.veh.voltage = LOW_V
    assert m4.step().state == "land"  # 0 s: the first low reading acts
    m2 = Mission(SupervisorConfig(cue_lead_s=0.5, battery_cells=2), voltage=LOW_V).to_follow()
    assert all(d.state == "follow" for d in m2.run(15.0))


def test_the_percentage_rule_is_unchanged_with_a_healthy_voltage():
    m = Mission().to_follow()
    m.veh.battery = 19.0
    d = m.step()
    assert d.state == "land" and d.reason == "battery_low: 19% below reserve 20%"


def test_the_builtin_pack_model_at_the_reserve_is_above_the_threshold():
    """The simulated vehicle's 3S V(p) (firmware_battery.py) reaches 3.5 V a cell only when empty: in the
    scenarios the percentage rule (20 %) acts first, as it did before the voltage rule."""
    assert volts(20.0) / 3 > 3.5 and volts(0.0) / 3 == pytest.approx(3.5)


# ---------------------------------------------------------------------- config

def test_defaults_documented_and_off_until_the_cells_are_known():
    cfg = SupervisorConfig()
    assert cfg.battery_low_cell_v == 3.5 and cfg.battery_cells is None and cfg.battery_low_voltage_s == 10.0


@pytest.mark.parametrize("key, value", [
    ("battery_low_cell_v", 5.0), ("battery_low_cell_v", 1.0), ("battery_low_cell_v", "low"),
    ("battery_cells", 0), ("battery_cells", 15), ("battery_cells", 3.5), ("battery_cells", True),
    ("battery_low_voltage_s", -1.0), ("battery_low_voltage_s", 500.0), ("battery_low_voltage_s", None),
])
def test_bad_values_are_config_errors_with_the_key_path(key, value):
    with pytest.raises(ConfigError) as exc:
        config_from_mapping({"safety": {"supervisor": {key: value}}})
    assert f"safety.supervisor.{key}" in str(exc.value)


def test_good_values_load_and_null_turns_the_rule_off():
    cfg = config_from_mapping({"safety": {"supervisor": {"battery_cells": 4, "battery_low_cell_v": 3.6,
                                                         "battery_low_voltage_s": 5}}})
    sup = cfg.safety.supervisor
    assert (sup.battery_cells, sup.battery_low_cell_v, sup.battery_low_voltage_s) == (4, 3.6, 5.0)
    off = config_from_mapping({"safety": {"supervisor": {"battery_low_cell_v": None}}})
    assert off.safety.supervisor.battery_low_cell_v is None


def test_a_supervisor_built_in_code_checks_its_section():
    with pytest.raises(ConfigError):
        Supervisor(SupervisorConfig(battery_cells=0))
    with pytest.raises(ConfigError):
        Supervisor(SupervisorConfig(battery_low_voltage_s=math.nan))
