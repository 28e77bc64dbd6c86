"""One composition root (issue 11): only neo_flight/app/wiring.py turns a config into parts.

The structural check reads every product module's calls by AST; the behavioural checks build parts
through the wiring and look at what they do (a real Tello emulator on loopback, real ONNX graphs).
"""
from __future__ import annotations

import ast
import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from neo_flight.app import wiring
from neo_flight.config import FlightConfig, LinkConfig
from neo_flight.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
WIRING = "neo_flight/app/wiring.py"
#: The parts' classes and builders: a call to any of them (or to `X.from_config` of one) builds a part.
PART_CLASSES = {"MavlinkLink", "TelloLink", "OnnxYoloDetector", "TiledDetector", "OnnxDepthModel", "VestDetector",
                "OnnxReidEmbedder", "Perception", "FollowMission", "StopInput"}
PART_BUILDERS = {"open_camera", "detector_from_config", "depth_from_config", "reid_from_config",
                 "vest_from_config"}
#: Their own packages, whose from_config does the per-part mapping (and the tests) are not counted.
OWN_PACKAGES = ("drivers/", "neo_flight/perception/", "tests/")


def part_calls(source: str) -> list[tuple[int, str]]:
    """(line, name) of every call in `source` that builds a part (import aliases resolved)."""
    tree = ast.parse(source)
    alias = {a.asname: a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
             for a in n.names if a.asname}
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        fn = node.func
        if isinstance(fn, ast.Attribute) and fn.attr == "from_config":
            owner = fn.value.id if isinstance(fn.value, ast.Name) else getattr(fn.value, "attr", "")
            owner = alias.get(owner, owner)
            if owner in PART_CLASSES:
                found.append((node.lineno, f"{owner}.from_config"))
            continue
        name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
        name = alias.get(name, name)
        if name in PART_CLASSES or name in PART_BUILDERS:
            found.append((node.lineno, name))
    return found


def test_part_calls_sees_constructors_helpers_and_aliases():
    src = ("from drivers.mavlink import MavlinkLink as M\nimport drivers.tello as t\n"
           "a = M('udpin:x')\nb = t.TelloLink.from_config(cfg)\nc = detector_from_config(m)\n"
           "d = isinstance(a, M)\ne = wiring.make_link(cfg)\n")
    assert part_calls(src) == [(3, "MavlinkLink"), (4, "TelloLink.from_config"), (5, "detector_from_config")]


def test_exactly_one_module_builds_the_parts():
    builders = {}
    for package in ("neo_flight", "drivers", "controllers", "safety", "sim_sitl"):
        for f in sorted((ROOT / package).rglob("*.py")):
            rel = str(f.relative_to(ROOT))
            if rel.startswith(OWN_PACKAGES):
                continue
            calls = part_calls(f.read_text(encoding="utf-8"))
            if calls:
                builders[rel] = calls
    assert list(builders) == [WIRING], "only the wiring module builds parts; also found:\n" + "\n".join(
        f"{rel}:{line}: {name}" for rel, calls in builders.items() if rel != WIRING for line, name in calls)


# ------------------------------------------------------------------------------------------------ links
class _OffsetClock:
    """The monotonic clock, `offset` seconds ahead: ages a link's last state packet without waiting."""

    def __init__(self) -> None:
        self.offset = 0.0

    def now(self) -> float:
        return time.monotonic() + self.offset

    def sleep(self, dt: float) -> None:
        time.sleep(max(0.0, dt))


def test_tello_state_timeout_is_the_configured_heartbeat_timeout():
    """Issue 11: `fly` built the TelloLink by hand and lost link.heartbeat_timeout_s (3 s became the
    link's own 1.5 s). Through the wiring, a link whose last state packet is 2 s old is still up
    with a 3 s timeout, and down once it is 3.5 s old."""
    from sim_sitl.tello_vehicle import TelloVehicle

    vehicle = TelloVehicle("127.0.0.1", 0, 0, auto_land_s=15.0)
    clock = _OffsetClock()
    cfg = LinkConfig(kind="tello", tello_host="127.0.0.1", tello_command_port=vehicle.command_port,
                     tello_state_port=0, tello_bind_host="127.0.0.1", heartbeat_timeout_s=3.0)
    link = wiring.make_link(cfg, clock=clock)
    try:
        assert type(link).__name__ == "TelloLink" and link.state_timeout == 3.0
        vehicle.state_port = link.state_port
        vehicle.start()
        link.connect(timeout=10.0)
        assert link.telemetry().link_ok
        vehicle.close()  # no more state packets
        time.sleep(0.3)  # any packet in flight has landed
        clock.offset = 2.0
        tel = link.telemetry()
        assert 2.0 <= tel.heartbeat_age < 3.0 and tel.link_ok, tel
        clock.offset = 3.5
        assert not link.telemetry().link_ok
    finally:
        link.close()
        vehicle.close()


def test_mavlink_link_takes_the_link_section_and_overrides():
    cfg = LinkConfig(url="udpin:127.0.0.1:0", stream_hz=20.0, command_expiry_s=0.3, autopilot="px4")
    link = wiring.make_link(cfg, tlog=None)
    try:
        assert type(link).__name__ == "MavlinkLink"
        assert (link.config.stream_hz, link.config.command_expiry_s, link.config.autopilot) == (20.0, 0.3, "px4")
        assert link.config.url == "udpin:127.0.0.1:0"
    finally:
        link.close()


def test_tello_link_refuses_overrides_it_cannot_take():
    with pytest.raises(ConfigError, match="tello_"):
        wiring.make_link(LinkConfig(kind="tello"), url="udpin:0.0.0.0:1")


# ------------------------------------------------------------------------------------------- perception
def test_perception_gets_the_configured_models(tmp_path):
    from neo_flight.perception import tiny_graphs as tg

    det = tg.save(tg.bright_box_yolov8(names=["person", "car"], cls=1), tmp_path / "d.onnx")
    depth = tg.save(tg.channel_mean_depth("monodepth2", size=(256, 80)), tmp_path / "m.onnx")
    cfg = FlightConfig()
    cfg = dataclasses.replace(cfg, models=dataclasses.replace(cfg.models, detector=str(det), depth=str(depth),
                                                              detector_tile_px=320))
    p = wiring.make_perception(cfg)
    try:
        assert type(p.detector).__name__ == "TiledDetector" and type(p.detector.detector).__name__ == "OnnxYoloDetector"
        assert type(p.depth_model).__name__ == "OnnxDepthModel" and p.depth_schedule is not None
        assert type(p.vip_detector).__name__ == "VestDetector" and p.reid is None
        img = np.zeros((720, 1280, 3), np.uint8)
        img[200:400, 900:1100] = 255  # the bright-box graph's "car"
        from neo_flight.types import Frame

        scene = p.process(Frame(img, 0.0, 0))
        assert any(o.detection.class_name == "car" for o in scene.obstacles)
    finally:
        p.close()


def test_perception_parts_handed_in_win_and_none_means_absent():
    class Det:
        def detect(self, frame):
            return []

    det = Det()
    cfg = FlightConfig()
    p = wiring.make_perception(dataclasses.replace(cfg, models=dataclasses.replace(cfg.models, vip_detector="detector")),
                               detector=det, depth_model=None)
    assert p.detector is det and p.vip_detector is det and p.depth_model is None and p.depth_schedule is None


def test_models_config_runs_the_config_checks():
    with pytest.raises(ConfigError, match="detector_conf"):
        wiring.models_config(detector="x.onnx", detector_conf=5.0)
    assert wiring.models_config(detector=None).detector is None  # None: not given


def test_stop_input_without_keys_or_udp_listens_to_nothing():
    stop = wiring.make_stop_input(FlightConfig(), keys=False, udp=False)
    assert stop.udp is None and stop.keys is None and not stop.stopped
