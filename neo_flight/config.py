"""One YAML file describes a flight: typed sections with defaults and validation.

Every section is a dataclass; `load_config` checks every key (unknown keys, wrong
types, out-of-range values) and reports all problems at once in a `ConfigError`
whose lines name the key path, the value and what was expected.

Components (controllers, safety, drivers) take their own section object; this
module imports only yaml, the standard library and `neo_flight.errors`/`geometry`,
so every package may import it without a cycle.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from neo_flight.config_checks import check_estimation, check_link, check_supervisor
from neo_flight.config_fields import F  # noqa: F401 - re-exported (scenario.py uses F)
from neo_flight.config_link import MavlinkConfig, TelloConfig
from neo_flight.config_perception import (CameraConfig, EstimationConfig, ModelsConfig, RecalibrationConfig, VestConfig,
                                         validate_models, validate_vest)
from neo_flight.config_loading import RENAMED_KEYS, SECTION_VALIDATORS, checked_section, section_problems
from neo_flight.config_loading import _build  # noqa: F401 - re-exported (scenario.py)
from neo_flight.config_timing import PerceptionConfig, VehicleConfig
from neo_flight.errors import ConfigError
from neo_flight.link_url import LinkUrl, parse_link_url

__all__ = [
    "LinkUrl",
    "parse_link_url",
    "CameraConfig",
    "ModelsConfig",
    "VestConfig",
    "EstimationConfig",
    "RecalibrationConfig",
    "FilterConfig",
    "VehicleConfig",
    "PerceptionConfig",
    "FollowConfig",
    "ZonesConfig",
    "CuesConfig",
    "SupervisorConfig",
    "SafetyConfig",
    "LinkConfig",
    "MavlinkConfig",
    "TelloConfig",
    "RecorderConfig",
    "FlightConfig",
    "load_config",
    "config_from_mapping",
    "config_to_mapping",
    "default_config_path",
    "validate_section",
    "checked_section",
]


@dataclass(frozen=True)
class FilterConfig:
    """VIP distance Kalman filter."""

    accel_psd: float = F(0.5, lo=0.0, lo_open=True, doc="white-acceleration spectral density, m^2/s^3")
    variance_regression: float = F(0.01, lo=0.0, lo_open=True)
    variance_neo: float = F(0.04, lo=0.0, lo_open=True)
    variance_geometric: float = F(0.02, lo=0.0, lo_open=True)
    variance_vest_width: float = F(0.03, lo=0.0, lo_open=True)
    gate_chi2: float = F(9.0, lo=0.0, lo_open=True, doc="1-dof chi-square gate (9 = 3 sigma)")
    reinit_after: int = F(30, lo=1, doc="consecutive rejected frames (30 = 1 s at 30 FPS)")
    t_coast: float = F(0.5, lo=0.0, lo_open=True)
    t_lost: float = F(3.0, lo=0.0, lo_open=True)
    max_variance: float = F(2.5, lo=0.0, lo_open=True, doc="m^2: lost above this; 2.5 lets a 2 s dropout coast")
    nearest_window_s: float = F(1.0, lo=0.0, lo_open=True)
    initial_rate_variance: float = F(1.0, lo=0.0, lo_open=True)
    #: A reading below this fraction of the filtered distance is not credible for `nearest`.
    nearest_floor_ratio: float = F(0.5, lo=0.0, hi=1.0)
    #: Variance multiplier for measurements flagged unreliable (bent/seated/truncated box).
    unreliable_variance_scale: float = F(4.0, lo=1.0)
    #: ... and, on top, for a height reading that may read far while the heights are in doubt and the frame has
    #: another source (controllers/kalman.py, `update_measurements`).
    doubt_variance_scale: float = F(100.0, lo=1.0)
    #: Speed (m/s, 1 sigma) the VIP may have moved at since a stale depth map: a Neo reading on a
    #: map `age` s old gets variance + (depth_age_sigma_mps * age)^2.
    depth_age_sigma_mps: float = F(1.0, lo=0.0)
    #: "unwitnessed": Neo counts for `nearest` only while no height source or no width is live, or while the
    #: heights are in doubt with no stopped-VIP witness; "corroborated": while the heights are in doubt (or no
    #: height source and width are both live); "always": it always counts (controllers/kalman.py, VipFilter).
    nearest_neo: str = F("unwitnessed", choices=("unwitnessed", "corroborated", "always"))
    #: While the height sources are in doubt, `nearest` also counts where the VIP would be had they stopped when
    #: the doubt began (controllers/kalman.py, VipFilter).
    stop_witness: bool = True
    #: The height sources are in doubt while this share of their frames of the last window was flagged, or the
    #: last `neo_doubt_consecutive` frames were ...
    neo_doubt_fraction: float = F(0.8, lo=0.0, lo_open=True, hi=1.0)
    neo_doubt_window_s: float = F(0.5, lo=0.0, lo_open=True)
    neo_doubt_consecutive: int = F(5, lo=1)
    #: ... and Neo counts again for `nearest` ("corroborated") until this long after the doubt.
    neo_doubt_hold_s: float = F(1.0, lo=0.0)


@dataclass(frozen=True)
class FollowConfig:
    """Follow controller: distance band, FoV-constrained height, limits."""

    d_min: float = F(2.0, lo=2.0, hi=4.0, doc="paper safety bound: >= 2 m")
    d_max: float = F(4.0, lo=2.0, hi=4.0, doc="paper safety bound: <= 4 m")
    d_target: float = F(3.0, lo=2.0, hi=4.0)
    vip_height_m: float = F(1.7, lo=0.5, hi=2.5)
    visible_fraction: float = F(2.0 / 3.0, lo=0.0, hi=1.0)
    #: h' at d_min and d_max; None derives them from the FoV band (its midpoint, or 1.5 m flight height).
    h_near: float | None = None
    h_far: float | None = None
    kp: float = F(0.8, lo=0.0)
    ki: float = F(0.05, lo=0.0)
    kd: float = F(0.2, lo=0.0)
    integral_limit: float = F(1.0, lo=0.0)
    feed_forward: float = F(1.0, lo=0.0, hi=1.5)
    kp_alt: float = F(1.0, lo=0.0)
    yaw_kp: float = F(1.5, lo=0.0)
    max_speed: float = F(2.0, lo=0.0, lo_open=True, doc="m/s: outpaces a brisk 1.4 m/s walker with margin")
    max_accel: float = F(1.5, lo=0.0, lo_open=True)
    max_vz: float = F(0.5, lo=0.0, lo_open=True)
    max_yaw_rate: float = F(0.8, lo=0.0, lo_open=True)
    backoff_speed: float = F(0.5, lo=0.0, hi=0.5, lo_open=True)
    backoff_max_m: float = F(1.5, lo=0.0, hi=1.5, lo_open=True)
    coast_grace_s: float = F(0.3, lo=0.0)


@dataclass(frozen=True)
class ZonesConfig:
    """Obstacle bands around the VIP (paper §2)."""

    imminent_m: float = F(1.5, lo=0.0, lo_open=True)
    caution_m: float = F(5.5, lo=0.0, lo_open=True)
    hysteresis_m: float = F(0.2, lo=0.0)
    enter_k: int = F(2, lo=1)
    enter_n: int = F(3, lo=1)
    #: Lower or clear a hazard after this many consecutive frames without it (a frame count; the old key
    #: `clear_m` still loads, with a DeprecationWarning).
    clear_frames: int = F(5, lo=1)
    corridor_width_m: float | None = F(None, lo=0.0, lo_open=True)
    match_radius_m: float = F(1.0, lo=0.0, lo_open=True)
    method: str = F("neo", choices=("neo", "geometric", "regression"))
    #: An obstacle within this lateral offset of the VIP's path is "ahead", else left/right.
    ahead_half_width_m: float = F(0.5, lo=0.0)
    #: Keep the last VIP position this long while the VIP is unseen; then no hazards are measured.
    vip_hold_s: float = F(1.0, lo=0.0)
    #: A track becomes a hazard only once one of its detections scored this much (safety.zone_evidence).
    confirm_score: float = F(0.5, lo=0.0, hi=1.0)

    @property
    def clear_m(self) -> int:
        """Deprecated name of `clear_frames` (it was never metres)."""
        import warnings

        warnings.warn("ZonesConfig.clear_m is deprecated: read clear_frames", DeprecationWarning, stacklevel=2)
        return self.clear_frames


@dataclass(frozen=True)
class CuesConfig:
    """How hazards and state changes are told to the VIP."""

    repeat_interval_s: float = F(4.0, lo=0.0)
    min_gap_s: float = F(1.5, lo=0.0)
    speech: bool = True
    tone_fallback: bool = True
    tone_dir: str | None = None
    gcs_text: bool = True
    voice: str = "en"
    #: A standing imminent hazard is repeated at most this often (caution: repeat_interval_s).
    imminent_repeat_s: float = F(2.0, lo=0.0)
    #: Speech rate used to estimate how long an utterance lasts, words per second.
    speech_rate_wps: float = F(2.9, lo=0.0, lo_open=True)


@dataclass(frozen=True)
class SupervisorConfig:
    """Failsafes and interlocks."""

    takeoff_altitude_m: float = F(1.5, lo=0.3, hi=10.0)
    vip_lost_land_s: float = F(8.0, lo=0.0, lo_open=True)
    acquire_timeout_s: float = F(20.0, lo=0.0, lo_open=True)
    link_hold_s: float = F(1.5, lo=0.0, lo_open=True)
    link_land_s: float = F(8.0, lo=0.0, lo_open=True)
    battery_reserve_pct: float = F(20.0, lo=0.0, hi=100.0)
    #: Pack voltage rule (issue 12): a current-counting monitor (ArduPilot BATT_MONITOR 4) never shows a sagging
    #: pack in the percentage, so the voltage is watched too. Land when the pack stays below this many volts a
    #: cell for `battery_low_voltage_s`; refuse take-off when it already is. 3.5 V/cell is ArduPilot's own
    #: default: BATT_LOW_VOLT 10.5 V on Copter (AP_BattMonitor_Params.cpp DEFAULT_LOW_BATTERY_VOLTAGE) for
    #: its default 3S pack, and the failsafe-battery page of the Copter docs
    #: (https://ardupilot.org/copter/docs/failsafe-battery.html). null: no voltage rule.
    battery_low_cell_v: float | None = F(3.5, lo=2.5, hi=4.2, doc="V per cell; null: no voltage rule")
    #: Cells in series of the pack. null (the default): the voltage rule is off, because the count cannot be
    #: told safely from the voltage: ceil(V / 4.2) reads a 6S already down at 3.5 V a cell (21 V) as a full 5S,
    #: hiding exactly the low pack this rule is for. Set it for your pack (3 for ArduPilot SITL's 12.6 V default).
    battery_cells: int | None = F(None, lo=1, hi=14, doc="cells in series (MAVLink carries up to 14); null: off")
    #: The pack must stay below the threshold this long before we land, so a load spike (a climb, a gust)
    #: does not land the drone: ArduPilot's BATT_LOW_TIMER, default 10 s, range 0-120 s (same source). 0 acts
    #: on the first low reading. Take-off is refused at once: on the ground there is no load to sag under.
    battery_low_voltage_s: float = F(10.0, lo=0.0, hi=120.0, doc="s, like ArduPilot BATT_LOW_TIMER")
    geofence_radius_m: float = F(100.0, lo=0.0, lo_open=True)
    geofence_alt_m: float = F(10.0, lo=0.0, lo_open=True)
    stop_endpoint: str | None = "udp:127.0.0.1:14650"
    stop_key: bool = True
    #: Cue first, act after: seconds between the "taking off" / "landing" cue and the action.
    cue_lead_s: float = F(2.0, lo=0.0)
    #: Landing waits to stop and for the VIP to be >= d_min away, at most this long.
    land_wait_max_s: float = F(15.0, lo=0.0)
    stopped_speed_mps: float = F(0.3, lo=0.0, lo_open=True)
    #: Outside the geofence: hold, and land if still outside after this long.
    geofence_land_s: float = F(10.0, lo=0.0)
    takeoff_timeout_s: float = F(30.0, lo=0.0, lo_open=True)
    #: Modes we command; leaving them after being in them is a pilot override. Empty disables the check.
    # AUTO.LOITER: PX4 enters it by itself when its take-off ends, and the link's hold() asks for it
    commanded_modes: list[str] = F(factory=lambda: ["GUIDED", "GUIDED_NOGPS", "OFFBOARD", "LAND", "AUTO.LAND",
                                                    "TAKEOFF", "AUTO.TAKEOFF", "AUTO.LOITER"])


@dataclass(frozen=True)
class SafetyConfig:
    zones: ZonesConfig = F(factory=ZonesConfig)
    cues: CuesConfig = F(factory=CuesConfig)
    supervisor: SupervisorConfig = F(factory=SupervisorConfig)


@dataclass(frozen=True)
class LinkConfig:
    """The flight link: MAVLink autopilot or Tello."""

    kind: str = F("mavlink", choices=("mavlink", "tello"))
    url: str = "udpin:0.0.0.0:14540"
    autopilot: str = F("auto", choices=("auto", "ardupilot", "px4"))
    system_id: int = F(1, lo=1, hi=255, doc="our (companion) MAVLink system id: same as the vehicle's")
    component_id: int = F(191, lo=1, hi=255, doc="MAV_COMP_ID_ONBOARD_COMPUTER")
    target_system: int | str = F(1, lo=1, hi=255, doc="the vehicle's system id, or 'auto': the first vehicle heard")
    heartbeat_timeout_s: float = F(3.0, lo=0.0, lo_open=True)
    command_expiry_s: float = F(0.5, lo=0.0, lo_open=True)
    #: The firmware's own hold on our last setpoint when nothing more arrives (uplink blackout), set and verified
    #: at connect: ArduPilot GUID_TIMEOUT, PX4 COM_OF_LOSS_T (at least 0.5 s there; drivers/mavlink_params.py).
    #: The stopping envelope counts it (controllers/envelope.py, 1'), and the link streams at least 3 setpoints
    #: per hold. 0.1 s, ArduPilot's minimum: 0.5 s (= command_expiry_s) cost `default` half its time in band.
    guided_timeout_s: float = F(0.1, lo=0.1, hi=5.0, doc="s, ArduPilot GUID_TIMEOUT / PX4 COM_OF_LOSS_T, set at connect")
    stream_hz: float = F(10.0, lo=10.0, hi=50.0)
    signing_key: str | None = None
    tlog: str | None = None
    connect_timeout_s: float = F(30.0, lo=0.0, lo_open=True)
    arm_timeout_s: float = F(60.0, lo=0.0, lo_open=True)
    tello_host: str = "192.168.10.1"
    tello_command_port: int = F(8889, lo=1, hi=65535)
    tello_state_port: int = F(8890, lo=0, hi=65535, doc="0 = any free port")
    tello_bind_host: str = "0.0.0.0"
    #: The MAVLink link's protocol timers (command ACKs, modes, arming, telemetry rate, reconnects).
    mavlink: MavlinkConfig = F(factory=MavlinkConfig)
    #: The Tello SDK link's timers (answers, retries, keep-alive, take-off and landing evidence).
    tello: TelloConfig = F(factory=TelloConfig)


@dataclass(frozen=True)
class RecorderConfig:
    out_dir: str = "flights"
    save_frames: bool = False


@dataclass(frozen=True)
class FlightConfig:
    """A whole flight."""

    camera: CameraConfig = F(factory=CameraConfig)
    models: ModelsConfig = F(factory=ModelsConfig)
    vest: VestConfig = F(factory=VestConfig)
    estimation: EstimationConfig = F(factory=EstimationConfig)
    filter: FilterConfig = F(factory=FilterConfig)
    vehicle: VehicleConfig = F(factory=VehicleConfig)
    perception: PerceptionConfig = F(factory=PerceptionConfig)
    follow: FollowConfig = F(factory=FollowConfig)
    safety: SafetyConfig = F(factory=SafetyConfig)
    link: LinkConfig = F(factory=LinkConfig)
    recorder: RecorderConfig = F(factory=RecorderConfig)


# --------------------------------------------------------------------------- loading

def validate_section(obj: Any, path: str = "") -> list[str]:
    """Every problem of a section object built in code (empty when valid): each field's range, choices and
    finiteness, nested sections, then the section's cross-field rules; lines start with `path`."""
    return section_problems(obj, path)


def _validate_follow(c: FollowConfig) -> list[str]:
    out = []
    if c.d_min >= c.d_max:
        out.append(f"d_min ({c.d_min} m) must be below d_max ({c.d_max} m)")
    if not c.d_min <= c.d_target <= c.d_max:
        out.append(f"d_target ({c.d_target} m) must lie in [d_min, d_max] = [{c.d_min}, {c.d_max}] m")
    return out


def _validate_zones(c: ZonesConfig) -> list[str]:
    out = []
    if c.imminent_m >= c.caution_m:
        out.append(f"imminent_m ({c.imminent_m} m) must be below caution_m ({c.caution_m} m)")
    if c.enter_k > c.enter_n:
        out.append(f"enter_k ({c.enter_k}) cannot exceed enter_n ({c.enter_n})")
    return out


def _validate_flight(c: FlightConfig) -> list[str]:
    """Cross-section checks: the follow line must lie inside the camera's FoV band."""
    from neo_flight.geometry import camera_vfov_rad, follow_line_problems

    vfov = camera_vfov_rad(c.camera)
    return follow_line_problems(c.follow, vfov, c.camera.pitch_rad, prefix="follow")


RENAMED_KEYS[ZonesConfig] = {"clear_m": "clear_frames"}
SECTION_VALIDATORS.update({
    FollowConfig: _validate_follow,
    ZonesConfig: _validate_zones,
    ModelsConfig: validate_models,
    VestConfig: validate_vest,
    FlightConfig: _validate_flight,
    LinkConfig: check_link,
    EstimationConfig: check_estimation,
    SupervisorConfig: check_supervisor,
})


def config_from_mapping(data: Mapping[str, Any] | None, source: str | None = None) -> FlightConfig:
    """Build a `FlightConfig` from a parsed YAML mapping; raises `ConfigError` with every problem."""
    problems: list[str] = []
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"top level: got {type(data).__name__}, expected a mapping of sections", source)
    cfg = _build(FlightConfig, data, "", problems)
    if problems:
        raise ConfigError(problems, source)
    return cfg


def load_config(path: str | Path | None = None) -> FlightConfig:
    """Load and validate a flight YAML; None gives the defaults."""
    if path is None:
        return FlightConfig()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except IsADirectoryError as exc:
        raise ConfigError(f"{p} is a folder; give the path of a flight YAML file", str(p)) from exc
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}", str(p)) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not a text file (byte {exc.start} is not UTF-8); give a flight YAML file", str(p)) from exc
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        raise ConfigError(f"not valid YAML: {exc}", str(p)) from exc
    return config_from_mapping(data, str(p))


def config_to_mapping(cfg: Any) -> dict[str, Any]:
    """A plain mapping of a config object (for YAML output and logs)."""
    return dataclasses.asdict(cfg)


def default_config_path() -> Path:
    """The annotated default configuration shipped with the package."""
    return Path(__file__).with_name("default_config.yaml")
