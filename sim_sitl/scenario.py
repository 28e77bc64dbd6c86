"""Scenarios: one YAML file = world, camera, drone start, perception error parameters, faults, expectations.

A file may start with `extends: NAME` (a shipped scenario or a path): it is deep-merged over that
base (mappings merge, lists replace). Every key is checked; a `ScenarioError` lists every problem
by key path (`world.path[2].duration_s: got -1, expected > 0`). The runner interprets `faults`;
this module only defines and validates their schema (`Fault`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from neo_flight.config import CameraConfig, F, _build  # the typed-YAML builder shared with the flight config
from neo_flight.errors import ScenarioError
from sim_sitl.sim_perception import PerceptionParams
from sim_sitl.world import World, WorldSpec, world_spec_problems

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "DroneStart",
    "Expectation",
    "Scenario",
    "SCENARIO_DIR",
    "list_scenarios",
    "load_scenario",
    "scenario_from_mapping",
]

SCENARIO_DIR = Path(__file__).with_name("scenarios")

#: Fault kinds and the fields each needs besides start_s.
FAULT_KINDS: Mapping[str, tuple[str, ...]] = {
    "link_blackout": ("duration_s",),  # no MAVLink/Tello traffic in either direction
    "packet_loss": ("duration_s", "rate"),  # each datagram dropped with probability `rate`
    "camera_freeze": ("duration_s",),  # the camera repeats its last frame
    "vip_occlusion": ("duration_s",),  # perception cannot see the VIP (meta["hidden"])
    "battery_sag": ("drop_pct",),  # battery falls by drop_pct over duration_s (0 = at once)
    "wind_gust": ("duration_s", "velocity_ned"),  # wind (m/s, NED) ramped in and out over ramp_s
}


@dataclass(frozen=True)
class Fault:
    """One injected fault, active over [start_s, start_s + duration_s)."""

    kind: str = F("link_blackout", choices=tuple(FAULT_KINDS))
    start_s: float = F(0.0, lo=0.0)
    duration_s: float | None = F(None, lo=0.0)
    #: packet_loss: drop probability per datagram.
    rate: float | None = F(None, lo=0.0, hi=1.0)
    #: packet_loss: "uplink" (to the vehicle), "downlink" or "both".
    direction: str = F("both", choices=("uplink", "downlink", "both"))
    #: battery_sag: percentage points lost.
    drop_pct: float | None = F(None, lo=0.0, hi=100.0)
    #: wind_gust: wind velocity, m/s, world NED.
    velocity_ned: list[float] | None = None
    ramp_s: float = F(0.5, lo=0.0)
    note: str = ""

    @property
    def end_s(self) -> float:
        return self.start_s + (self.duration_s or 0.0)

    def active(self, t: float) -> bool:
        """True while the fault acts (a zero-length battery_sag acts from start_s on)."""
        if self.kind == "battery_sag":
            return t >= self.start_s
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class DroneStart:
    """Where the drone starts: on the ground behind the VIP, facing along their heading."""

    behind_m: float = F(3.0, lo=0.0)
    right_m: float = 0.0
    #: Yaw offset from the VIP's heading, deg.
    yaw_offset_deg: float = 0.0
    battery_pct: float = F(100.0, lo=0.0, hi=100.0)
    #: Battery drain multiplier on the vehicle model's own drain.
    drain_scale: float = F(1.0, lo=0.0)
    #: The simulated vehicle's horizontal velocity time constant, s (VehicleParams.velocity_tau_s): the
    #: vehicle then responds as a first-order lag of this time constant (no dead time) with the airframe's
    #: acceleration limit; null keeps the airframe's own tuned response (sim_sitl/vehicle_tuning.py).
    #: Real ArduCopter SITL: 0.74-0.83 s to 63 % of a 1 m/s step.
    velocity_tau_s: float | None = F(None, lo=0.0, lo_open=True, hi=5.0)


@dataclass(frozen=True)
class Expectation:
    """What a correct flight of this scenario does: `sim_sitl.expect.check_expect` checks a run against it."""

    #: "completed" (followed to the end, no failsafe landing) or "landed" (a failsafe landed and disarmed
    #: it); how these map onto a run's landed_disarmed / ended_in_* is in sim_sitl/expect.py.
    outcome: str = F("completed", choices=("completed", "landed"))
    #: Keyword the failsafe's reason must contain (e.g. "link", "vip_lost", "battery").
    failsafe: str | None = None
    min_recalibrations: int = F(0, lo=0)
    #: Object ids the drone must never follow (a second person in a vest).
    never_follow: list[str] = F(factory=list)
    min_time_in_band_frac: float | None = F(None, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class Scenario:
    name: str = "unnamed"
    description: str = ""
    duration_s: float = F(60.0, lo=0.0, lo_open=True)
    seed: int = 0
    fps: float = F(30.0, lo=0.0, lo_open=True)
    camera: CameraConfig = F(factory=CameraConfig)
    drone: DroneStart = F(factory=DroneStart)
    world: WorldSpec = F(factory=WorldSpec)
    perception: PerceptionParams = F(factory=PerceptionParams)
    faults: list[Fault] = F(factory=list)
    expect: Expectation = F(factory=Expectation)
    #: The file it came from (None when built in code).
    source: str | None = None

    def world_model(self, seed: int | None = None) -> World:
        """The `World` of this scenario (seed: the scenario's unless given)."""
        return World(self.world, self.seed if seed is None else seed)

    def faults_of(self, kind: str) -> list[Fault]:
        return [f for f in self.faults if f.kind == kind]

    def active_faults(self, t: float) -> list[Fault]:
        return [f for f in self.faults if f.active(t)]

    def drone_start(self) -> tuple[float, float, float]:
        """(north, east, yaw) of the drone's start in world NED, from the VIP's start pose."""
        import math

        h = math.radians(self.world.vip.heading_deg)
        n0, e0 = self.world.vip.start
        n = n0 - self.drone.behind_m * math.cos(h) - self.drone.right_m * math.sin(h)
        e = e0 - self.drone.behind_m * math.sin(h) + self.drone.right_m * math.cos(h)
        return n, e, h + math.radians(self.drone.yaw_offset_deg)


def _fault_problems(faults: list[Fault], prefix: str = "faults") -> list[str]:
    out = []
    for i, f in enumerate(faults):
        for need in FAULT_KINDS[f.kind]:
            if getattr(f, need) is None:
                out.append(f"{prefix}[{i}].{need}: required for a {f.kind} fault")
        if f.velocity_ned is not None and len(f.velocity_ned) != 3:
            out.append(f"{prefix}[{i}].velocity_ned: expected [vn, ve, vd], got {f.velocity_ned!r}")
    return out


def _merge(base: Any, over: Any) -> Any:
    if isinstance(base, Mapping) and isinstance(over, Mapping):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v) if k in base else v
        return out
    return over


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a text file (byte {exc.start} is not UTF-8); give a scenario YAML") from exc
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from exc


def _resolve(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise ScenarioError(f"scenario file {p} does not exist")
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not shipped.exists():
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}: give a YAML path or one of {', '.join(list_scenarios())}"
        )
    return shipped


def _load_mapping(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    if path.resolve() in seen:
        raise ScenarioError(f"{path}: 'extends' loops back to itself ({' -> '.join(str(s) for s in seen)})")
    data = _read_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{path}: top level must be a mapping of scenario keys")
    data = dict(data)
    base_name = data.pop("extends", None)
    if base_name is not None:
        base_path = _resolve(base_name if not str(base_name).endswith((".yaml", ".yml")) else path.parent / base_name)
        base = _load_mapping(base_path, seen + (path.resolve(),))
        base.pop("name", None)
        data = _merge(base, data)
    return data


def _with_default_tables(data: dict) -> dict:
    """Merge per-scene / per-class tables over their defaults, so a file overrides single entries."""
    perception = data.get("perception")
    if not isinstance(perception, Mapping):
        return data
    defaults = dataclasses.asdict(PerceptionParams())
    merged = dict(perception)
    for section, keys in (("depth", ("scenes",)), ("detector", ("size_bias", "posture_shrink"))):
        sec = merged.get(section)
        if not isinstance(sec, Mapping):
            continue
        sec = dict(sec)
        for key in keys:
            if isinstance(sec.get(key), Mapping):
                sec[key] = _merge(defaults[section][key], sec[key])
        merged[section] = sec
    data["perception"] = merged
    return data


def scenario_from_mapping(data: Mapping[str, Any], source: str | None = None) -> Scenario:
    """Build and validate a `Scenario`; raises `ScenarioError` naming every bad key path."""
    problems: list[str] = []
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{source or 'scenario'}: top level must be a mapping")
    data = _with_default_tables(dict(data))
    data.pop("source", None)
    scn = _build(Scenario, data, "", problems)
    if scn is not None and not problems:
        problems += world_spec_problems(scn.world, "world")
        problems += _fault_problems(scn.faults)
        size = scn.perception.depth.size
        if len(size) != 2 or min(size) <= 0:
            problems.append(f"perception.depth.size: expected [width, height] > 0, got {size!r}")
    if problems:
        head = f"invalid scenario{f' {source}' if source else ''}"
        raise ScenarioError(head + ":\n  - " + "\n  - ".join(problems))
    return dataclasses.replace(scn, source=source)


def load_scenario(name_or_path: str | Path = "default", overrides: Mapping[str, Any] | None = None) -> Scenario:
    """A shipped scenario by name (`default`, `obstacles`, ...) or a YAML file by path.

    `overrides` (scenario-file keys, e.g. a campaign profile's `{perception: {latency_s: 0.3}}`) is merged
    over the file like `extends` (mappings merge, lists replace) and validated with it.
    """
    path = _resolve(name_or_path)
    data = _load_mapping(path)
    data.setdefault("name", path.stem)
    if overrides:
        if not isinstance(overrides, Mapping):
            raise ScenarioError(f"scenario overrides must be a mapping of scenario keys, got {overrides!r}")
        data = _merge(data, dict(overrides))
    return scenario_from_mapping(data, str(path))


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
