"""The composition root's factory: the only code that turns a `FlightConfig` into the flight's parts.

Every command (`fly`, `sim`, `perceive`, `bench`, `eval`, `models check`, `tune-vest`) and the
simulator's runner build their parts here; the drivers' and perception's own `from_config` do the
per-part mapping of a config section to a constructor. A caller that has a part of its own (the
simulator: its vehicle's link address, its simulated detector and depth model, its truth hook)
hands it in as an override; whatever is not handed in is built from the config.

`CONFIGURED` is the default of every model override: "build it from the config". `None` means
"no such part" (e.g. `depth_model=None`: no depth network, so no Neo estimates).
"""
from __future__ import annotations

import dataclasses
import logging
from typing import IO, TYPE_CHECKING, Any, Callable, Sequence

from neo_flight.config import FlightConfig, LinkConfig, ModelsConfig, VestConfig
from neo_flight.config_timing import airframe_warning
from neo_flight.types import Clock, Cue, Frame

if TYPE_CHECKING:  # the parts' own packages, imported where a part is built (start-up stays cheap)
    from drivers.camera import Camera
    from drivers.link import FlightLink
    from neo_flight.app.mission import FollowMission
    from neo_flight.pipeline import Perception
    from neo_flight.recorder import FlightRecorder
    from safety.stop import StopInput

__all__ = ["CONFIGURED", "make_camera", "make_cue_sinks", "make_depth_model", "make_detector", "make_link",
           "make_mission", "make_perception", "make_reid", "make_stop_input", "make_vest_detector",
           "make_vip_detector", "models_config"]

log = logging.getLogger(__name__)


class _Configured:
    """The sentinel type of `CONFIGURED`."""

    _instance: "_Configured | None" = None

    def __new__(cls) -> "_Configured":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "CONFIGURED"


#: "Build this part from the config" (the default of every override below).
CONFIGURED: Any = _Configured()


# ---------------------------------------------------------------------------------------------- I/O
def make_camera(cfg: FlightConfig, *, clock: Clock | None = None) -> "Camera":
    """The camera `camera.source` names (device, URL, video file, image folder or the Tello stream)."""
    from drivers.camera import open_camera

    return open_camera(cfg.camera, clock=clock)


def make_link(cfg: LinkConfig, **overrides: Any) -> "FlightLink":
    """The configured flight link, not yet connected, always through the driver's `from_config`.

    MAVLink: `overrides` are `MavlinkLink.from_config`'s (url, clock, lockstep, idle, tlog, autopilot...).
    Tello: only `clock`; where it flies (host, ports) is part of `cfg` (replace those fields for a
    simulated Tello)."""
    if cfg.kind == "tello":
        from drivers.tello import TelloLink

        unknown = set(overrides) - {"clock"}
        if unknown:
            from neo_flight.errors import ConfigError

            raise ConfigError(f"a Tello link takes only a clock override, got {sorted(unknown)}: set the "
                              f"link section's tello_* keys instead")
        return TelloLink.from_config(cfg, **overrides)
    from drivers.mavlink import MavlinkLink

    return MavlinkLink.from_config(cfg, **overrides)


def make_stop_input(cfg: FlightConfig, *, stdin: IO[str] | None = None, keys: bool = True,
                    udp: bool = True) -> "StopInput":
    """The VIP's stop input, started: the stop key on `stdin` (when `safety.supervisor.stop_key` and
    `keys`) and the UDP stop endpoint (when configured and `udp`)."""
    from safety.stop import StopInput

    sup = cfg.safety.supervisor if keys else dataclasses.replace(cfg.safety.supervisor, stop_key=False)
    return StopInput(sup, stdin=stdin if sup.stop_key else None, **({} if udp else {"endpoint": None})).start()


def make_cue_sinks(cfg: FlightConfig, link: Any = None) -> list:
    """Log, speech/tone and (when `safety.cues.gcs_text` and the link can send text) ground-station sinks."""
    from safety.cues import default_sinks

    send_text = link.send_text if (link is not None and cfg.safety.cues.gcs_text) else None
    return [default_sinks(cfg.safety.cues, send_text=send_text)]


# ------------------------------------------------------------------------------------------- models
def models_config(base: ModelsConfig | None = None, **fields: Any) -> ModelsConfig:
    """A `models` section from `base` (default: the defaults) with `fields` replaced (None values are
    left out: "not given"); the config's own checks run on the result."""
    from neo_flight.config import validate_section
    from neo_flight.errors import ConfigError

    given = {k: v for k, v in fields.items() if v is not None}
    models = dataclasses.replace(base or ModelsConfig(), **given)
    problems = validate_section(models, "models")
    if problems:
        raise ConfigError(problems)
    return models


def make_detector(models: ModelsConfig) -> Any:
    """The ONNX detector `models.detector` names (tiled when `detector_tile_px`), or None without one."""
    from neo_flight.perception.from_config import detector_from_config

    return detector_from_config(models)


def make_depth_model(models: ModelsConfig) -> Any:
    """The ONNX depth network `models.depth` names, or None without one."""
    from neo_flight.perception.from_config import depth_from_config

    return depth_from_config(models)


def make_reid(models: ModelsConfig) -> Any:
    """The re-ID embedder `models.reid` names, or None without one."""
    from neo_flight.perception.from_config import reid_from_config

    return reid_from_config(models)


def make_vest_detector(vest: VestConfig) -> Any:
    """The hazard-vest colour detector with the `vest` section's thresholds."""
    from neo_flight.perception.from_config import vest_from_config

    return vest_from_config(vest)


def make_vip_detector(cfg: FlightConfig, detector: Any) -> Any:
    """What finds the VIP: the vest detector (`models.vip_detector: vest`) or the detector's VIP class."""
    if cfg.models.vip_detector == "vest":
        return make_vest_detector(cfg.vest)
    return detector


def make_perception(cfg: FlightConfig, *, detector: Any = CONFIGURED, vip_detector: Any = CONFIGURED,
                    depth_model: Any = CONFIGURED, reid: Any = CONFIGURED, calibration: Any = CONFIGURED,
                    intrinsics: Any = None, clock: Clock | None = None) -> "Perception":
    """Perception with the configured networks, vest detector, re-ID and calibration; each part may be
    handed in instead (None: no such part). `calibration` CONFIGURED reads `estimation.calibration_file`."""
    from neo_flight.pipeline import Perception

    m = cfg.models
    if detector is CONFIGURED:
        detector = make_detector(m)
    if vip_detector is CONFIGURED:
        vip_detector = make_vip_detector(cfg, detector)
    if depth_model is CONFIGURED:
        depth_model = make_depth_model(m)
    if reid is CONFIGURED:
        reid = make_reid(m)
    if calibration is CONFIGURED:
        calibration = cfg.estimation.calibration_file
    return Perception(cfg, detector=detector, vip_detector=vip_detector, depth_model=depth_model, reid=reid,
                      calibration=calibration, intrinsics=intrinsics, clock=clock)


# ------------------------------------------------------------------------------------------ mission
def make_mission(cfg: FlightConfig, *, perception: Any, link: Any, camera: Any = None, clock: Clock | None = None,
                 recorder: "FlightRecorder | None" = None, cue_sinks: Sequence[Callable[[Cue], Any]] | None = None,
                 stop_input: Any = None, lockstep: bool = False, dry_run: bool = False,
                 truth_hook: Callable[[Frame], dict] | None = None, frame_saver: Any = None,
                 publisher: Callable[..., None] | None = None) -> "FollowMission":
    """The follow mission over the given parts; `cue_sinks` None: `make_cue_sinks(cfg, link)`.
    The simulator hands in its own link, clock, sinks and truth hook here."""
    from neo_flight.app.mission import FollowMission

    warning = airframe_warning(cfg.vehicle, getattr(link, "autopilot", None))
    if warning:
        log.warning(warning)
    sinks = make_cue_sinks(cfg, link) if cue_sinks is None else list(cue_sinks)
    return FollowMission(cfg, perception=perception, link=link, camera=camera, clock=clock, recorder=recorder,
                         cue_sinks=sinks, stop_input=stop_input, lockstep=lockstep, dry_run=dry_run,
                         truth_hook=truth_hook, frame_saver=frame_saver, publisher=publisher)
