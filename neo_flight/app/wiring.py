"""The composition root's factory: turns a FlightConfig into the flight's parts."""
from __future__ import annotations

from typing import Any

from neo_flight.config import FlightConfig, LinkConfig


def make_link(cfg: LinkConfig, **overrides: Any) -> Any:
    """The configured flight link, not yet connected."""
    if cfg.kind == "tello":
        from drivers.tello import TelloLink

        return TelloLink(cfg.tello_host, cfg.tello_command_port, cfg.tello_state_port, cfg.tello_bind_host,
                         command_expiry=cfg.command_expiry_s, stream_hz=cfg.stream_hz, **overrides)
    from drivers.mavlink import MavlinkLink

    return MavlinkLink.from_config(cfg, **overrides)


def make_perception(cfg: FlightConfig, **kw: Any) -> Any:
    """Perception with the configured networks (or the vest detector alone) and calibration."""
    from neo_flight.pipeline import Perception

    return Perception(cfg, calibration=cfg.estimation.calibration_file, **kw)


def make_cue_sinks(cfg: FlightConfig, link: Any = None) -> list:
    """Log, speech/tone and (when enabled) ground-station text sinks."""
    from safety.cues import default_sinks

    send_text = link.send_text if (link is not None and cfg.safety.cues.gcs_text) else None
    return [default_sinks(cfg.safety.cues, send_text=send_text)]
