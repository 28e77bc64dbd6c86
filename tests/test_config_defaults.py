"""Each default and each check once: the links' keyword constructors take their defaults from `LinkConfig` and
run the config's validator; parts built from sections made in code are checked like YAML; `clear_m` is a
deprecated alias of `clear_frames`."""
from __future__ import annotations

import dataclasses
import logging
import math
import warnings

import pytest

from controllers.follow import FollowController
from controllers.kalman import VipFilter
from drivers.mavlink import MavlinkLink
from drivers.tello import TelloLink
from neo_flight.config import (FilterConfig, FollowConfig, LinkConfig, MavlinkConfig, TelloConfig, ZonesConfig,
                               config_from_mapping, validate_section)
from neo_flight.errors import ConfigError
from safety.zones import HazardZones

VFOV = 1.0


def _field(cfg: LinkConfig, path: str):
    obj = cfg
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


@pytest.mark.parametrize("cls", [MavlinkLink, TelloLink])
def test_every_keyword_names_a_real_config_field(cls):
    cfg = LinkConfig()
    for keyword, path in cls.KEYWORDS.items():
        _field(cfg, path)  # AttributeError names a keyword pointing nowhere


#: (MavlinkLink attribute, the LinkConfig field its default comes from).
MAVLINK_ATTRS = [
    ("command_expiry", "command_expiry_s"), ("heartbeat_timeout", "heartbeat_timeout_s"),
    ("telemetry_hz", "mavlink.telemetry_hz"), ("command_timeout", "mavlink.command_timeout_s"),
    ("command_retries", "mavlink.command_retries"), ("mode_timeout", "mavlink.mode_timeout_s"),
    ("arm_retry_interval", "mavlink.arm_retry_interval_s"), ("px4_prestream_s", "mavlink.px4_prestream_s"),
    ("startup_grace", "mavlink.startup_grace_s"), ("system_id", "system_id"), ("component_id", "component_id"),
    ("target_system", "target_system"),
]
TELLO_ATTRS = [
    ("command_expiry", "command_expiry_s"), ("state_timeout", "heartbeat_timeout_s"),
    ("response_timeout", "tello.response_timeout_s"), ("retries", "tello.retries"),
    ("keepalive_s", "tello.keepalive_s"), ("keepalive_window_s", "tello.keepalive_window_s"),
    ("takeoff_timeout", "tello.takeoff_timeout_s"), ("land_timeout", "tello.land_timeout_s"),
    ("evidence_s", "tello.evidence_s"), ("motor_stop_s", "tello.motor_stop_s"),
]


def test_mavlink_keyword_defaults_are_the_config_defaults():
    link = MavlinkLink("udpin:127.0.0.1:0")
    try:
        cfg = LinkConfig()
        for attr, path in MAVLINK_ATTRS:
            assert getattr(link, attr) == _field(cfg, path), attr
        assert link.stream_period <= 1.0 / cfg.stream_hz  # at least stream_hz (faster inside a short hold)
        assert link.config == dataclasses.replace(cfg, url="udpin:127.0.0.1:0")
    finally:
        link.close()


def test_tello_keyword_defaults_are_the_config_defaults():
    link = TelloLink("127.0.0.1", 9, 0, "127.0.0.1")
    try:
        cfg = LinkConfig()
        for attr, path in TELLO_ATTRS:
            assert getattr(link, attr) == _field(cfg, path), attr
        assert link.stream_period == pytest.approx(1.0 / cfg.stream_hz)
    finally:
        link.close()


def test_tello_from_config_takes_the_heartbeat_timeout_and_the_tello_timers():
    cfg = LinkConfig(kind="tello", tello_host="127.0.0.1", tello_command_port=9, tello_state_port=0,
                     tello_bind_host="127.0.0.1", heartbeat_timeout_s=2.2,
                     tello=TelloConfig(response_timeout_s=0.4, retries=1))
    link = TelloLink.from_config(cfg, evidence_s=1.0)
    try:
        assert (link.state_timeout, link.response_timeout, link.retries, link.evidence_s) == (2.2, 0.4, 1, 1.0)
    finally:
        link.close()


def test_mavlink_from_config_takes_the_mavlink_timers_and_overrides_win():
    cfg = LinkConfig(url="udpin:127.0.0.1:0", mavlink=MavlinkConfig(command_timeout_s=0.3, command_retries=7))
    link = MavlinkLink.from_config(cfg, command_retries=2, autopilot="px4")
    try:
        assert (link.command_timeout, link.command_retries, link.autopilot) == (0.3, 2, "px4")
    finally:
        link.close()


@pytest.mark.parametrize("make", [
    lambda **kw: MavlinkLink("udpin:127.0.0.1:0", **kw),
    lambda **kw: TelloLink("127.0.0.1", 9, 0, "127.0.0.1", **kw),
])
def test_both_links_refuse_a_slow_stream_with_the_configs_own_words(make):
    with pytest.raises(ConfigError) as exc:
        make(stream_hz=5.0)
    yaml_exc = pytest.raises(ConfigError, config_from_mapping, {"link": {"stream_hz": 5.0}})
    assert "link.stream_hz: got 5.0, expected >= 10.0" in exc.value.problems
    assert "link.stream_hz: got 5.0, expected >= 10.0" in yaml_exc.value.problems


@pytest.mark.parametrize("kw, needle", [
    ({"command_expiry": math.nan}, "link.command_expiry_s: got nan, expected a finite number"),
    ({"command_timeout": 0.0}, "link.mavlink.command_timeout_s: got 0.0, expected > 0.0"),
    ({"autopilot": "betaflight"}, "link.autopilot: got 'betaflight', expected one of auto, ardupilot, px4"),
    ({"target_system": "first"}, "link: target_system: got 'first', expected 1..255 or 'auto'"),
    ({"system_id": 0}, "link.system_id: got 0, expected >= 1"),
])
def test_mavlink_keywords_are_checked_by_the_config_rules(kw, needle):
    with pytest.raises(ConfigError) as exc:
        MavlinkLink("udpin:127.0.0.1:0", **kw)
    assert any(needle in p for p in exc.value.problems), exc.value.problems


def test_a_tello_keepalive_at_the_auto_land_time_is_refused():
    with pytest.raises(ConfigError, match="link.tello.keepalive_s: got 15.0, expected < 15.0"):
        TelloLink("127.0.0.1", 9, 0, "127.0.0.1", keepalive_s=15.0)


@pytest.mark.parametrize("cls, args", [(MavlinkLink, ("udpin:127.0.0.1:0",)), (TelloLink, ())])
def test_an_unknown_keyword_is_a_type_error(cls, args):
    with pytest.raises(TypeError, match="command_expiry_s"):
        cls(*args, command_expiry_s=0.5)  # the config's name, not the keyword's


def test_mavlink_target_system_none_means_auto():
    link = MavlinkLink("udpin:127.0.0.1:0", target_system=None)
    try:
        assert link.target_system is None and link.config.target_system == "auto"
    finally:
        link.close()


def test_parts_built_in_code_are_checked_like_yaml():
    with pytest.raises(ConfigError, match="follow.kp: got nan, expected a finite number"):
        FollowController(FollowConfig(kp=math.nan), vfov_rad=VFOV)
    with pytest.raises(ConfigError, match="filter.gate_chi2: got 0.0, expected > 0.0"):
        VipFilter(FilterConfig(gate_chi2=0.0))
    with pytest.raises(ConfigError, match="enter_k .3. cannot exceed enter_n .2."):
        HazardZones(ZonesConfig(enter_k=3, enter_n=2))


def test_validate_section_reports_nested_sections_with_their_path():
    cfg = LinkConfig(tello=TelloConfig(retries=-1), mavlink=MavlinkConfig(telemetry_hz=0.0))
    assert validate_section(cfg, "link") == ["link.mavlink.telemetry_hz: got 0.0, expected > 0.0",
                                             "link.tello.retries: got -1, expected >= 0"]


def test_clear_m_still_loads_as_clear_frames_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING), pytest.warns(DeprecationWarning, match="clear_frames"):
        cfg = config_from_mapping({"safety": {"zones": {"clear_m": 7}}})
    assert cfg.safety.zones.clear_frames == 7
    assert any("safety.zones.clear_m is deprecated" in r.getMessage() for r in caplog.records)


def test_clear_frames_loads_without_a_warning_and_wins_over_the_old_name():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert config_from_mapping({"safety": {"zones": {"clear_frames": 4}}}).safety.zones.clear_frames == 4
    with pytest.warns(DeprecationWarning):
        both = config_from_mapping({"safety": {"zones": {"clear_m": 9, "clear_frames": 4}}})
    assert both.safety.zones.clear_frames == 4


def test_the_old_attribute_reads_the_new_field_with_a_warning():
    with pytest.warns(DeprecationWarning):
        assert ZonesConfig(clear_frames=6).clear_m == 6


def test_parts_of_a_flight_come_from_its_sections():
    from neo_flight.config import FlightConfig, SupervisorConfig, VehicleConfig
    from safety.supervisor import Supervisor

    cfg = FlightConfig(follow=FollowConfig(d_target=3.5), vehicle=VehicleConfig(velocity_tau_s=0.5),
                       safety=dataclasses.replace(FlightConfig().safety, supervisor=SupervisorConfig(cue_lead_s=1.0)))
    ctrl = FollowController.from_config(cfg)
    assert (ctrl.config.d_target, ctrl.vehicle.velocity_tau_s, ctrl.pitch_rad) == (3.5, 0.5, cfg.camera.pitch_rad)
    sup = Supervisor.from_config(cfg)
    assert (sup.config.cue_lead_s, sup.follow.d_target) == (1.0, 3.5)
