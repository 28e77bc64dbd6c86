"""Keyword arguments of a link's constructor -> a checked `LinkConfig`.

The links keep their keyword constructors (`MavlinkLink(url, autopilot="px4")`, `TelloLink(host, port, ...)`),
but the defaults and the checks are the config's: a keyword only replaces one field of the `link` section
(or of its `mavlink` / `tello` subsection), and the result goes through `validate_section`, the same check
`load_config` runs on a YAML file. So `stream_hz < 10` is refused in one place for every link.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from neo_flight.config import LinkConfig, validate_section
from neo_flight.errors import ConfigError

__all__ = ["link_settings"]


def link_settings(owner: str, keywords: Mapping[str, str], given: Mapping[str, Any],
                  base: LinkConfig | None = None) -> LinkConfig:
    """`base` (default `LinkConfig()`) with each `given` keyword written to the field `keywords` names
    ("stream_hz", or "mavlink.command_timeout_s" for a subsection); raises TypeError for an unknown keyword
    (as Python does) and `ConfigError` listing every value the link's config rules refuse."""
    unknown = sorted(set(given) - set(keywords))
    if unknown:
        raise TypeError(f"{owner}() got unexpected keyword argument(s): {', '.join(unknown)} "
                        f"(known: {', '.join(sorted(keywords))})")
    cfg = base or LinkConfig()
    top: dict[str, Any] = {}
    sub: dict[str, dict[str, Any]] = {}
    for key, value in given.items():
        section, _, name = keywords[key].rpartition(".")
        if section:
            sub.setdefault(section, {})[name] = value
        else:
            top[name] = value
    for section, values in sub.items():
        top[section] = dataclasses.replace(getattr(cfg, section), **values)
    if top:
        cfg = dataclasses.replace(cfg, **top)
    problems = validate_section(cfg, "link")
    if problems:
        raise ConfigError(problems, owner)
    return cfg
