"""Checks on a flight configuration beyond types and ranges: names the code knows, values that would
make a flight misbehave, links that cannot open, files that are not there.

Two kinds:
- section validators (`check_link`, `check_estimation`, `check_supervisor`): plain problems, run by
  `load_config` for every command, so `fly` and `sim` refuse what would fail in flight;
- environment checks (`environment_problems`): files on disk and onnxruntime providers; these depend on the
  machine, so only `neo-flight config check` runs them (a missing provider is a warning there, since configs
  are often checked off the drone; an error only when none of the listed providers exists).

Imports only the standard library, `neo_flight.errors` and `neo_flight.link_url` (config.py imports this module).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from neo_flight.errors import ConfigError
from neo_flight.link_url import parse_link_url

__all__ = ["VIP_METHODS", "OBSTACLE_METHODS", "REGRESSION_FEATURES", "REGRESSION_KEYS", "check_link",
           "check_estimation", "check_supervisor", "environment_problems"]

#: Estimators the pipeline runs on the VIP (neo_flight/pipeline.py) and on obstacles (no regression: it is
#: fitted on the VIP's vest box only).
VIP_METHODS = ("regression", "neo", "geometric", "vest_width")
OBSTACLE_METHODS = ("neo", "geometric")
#: neo_flight.estimation.regression.REGRESSION_FEATURES (a test keeps the two equal).
REGRESSION_FEATURES = ("w", "h", "area")
#: Coefficients of `estimation.regression`: d = a*w + b*h + c*area + intercept.
REGRESSION_KEYS = ("a", "b", "c", "intercept")


def _unknown(names: list[str], known: tuple[str, ...], key: str) -> list[str]:
    bad = [n for n in names if n not in known]
    out = [f"{key}: unknown name(s) {', '.join(map(repr, bad))} (known: {', '.join(known)})"] if bad else []
    if len(set(names)) != len(names):
        out.append(f"{key}: {names!r} names a method twice")
    return out


def check_link(c: Any) -> list[str]:
    """LinkConfig: a MAVLink URL must parse the way mavutil reads it; target_system is 1..255 or 'auto'."""
    out = []
    ts = c.target_system
    if isinstance(ts, str) and ts.strip().lower() != "auto":
        out.append(f"target_system: got {ts!r}, expected 1..255 or 'auto' (the first vehicle heard)")
    if c.kind != "mavlink":
        return out
    try:
        parse_link_url(c.url)
    except ConfigError as exc:
        out += [f"url: {p}" for p in exc.problems]
    return out


def check_estimation(c: Any) -> list[str]:
    """EstimationConfig: known method and feature names, positive heights and Neo slope, a usable regression."""
    out = _unknown(list(c.vip_methods), VIP_METHODS, "vip_methods")
    if not c.vip_methods:
        out.append("vip_methods: empty; name at least one of " + ", ".join(VIP_METHODS))
    out += _unknown(list(c.obstacle_methods), OBSTACLE_METHODS, "obstacle_methods")
    out += _unknown(list(c.regression_features), REGRESSION_FEATURES, "regression_features")
    if not c.regression_features:
        out.append("regression_features: empty; name at least one of " + ", ".join(REGRESSION_FEATURES))
    for name, h in sorted(c.class_heights.items()):
        if h is not None and h <= 0:
            out.append(f"class_heights.{name}: got {h!r}, expected a height > 0 m (a person is about 1.7 m)")
    if c.neo_m is not None and c.neo_m <= 0:
        out.append(f"neo_m: got {c.neo_m!r}, expected > 0 (0 makes every distance the constant neo_s; "
                   f"recalibrate with `neo-flight calibrate`)")
    if (c.neo_m is None) != (c.neo_s is None):
        out.append("neo_m and neo_s: give both or neither")
    if c.regression is not None:
        out += _regression_problems(c.regression)
    if c.vest_width_min_samples > c.vest_width_window:
        out.append(f"vest_width_min_samples ({c.vest_width_min_samples}) must not exceed vest_width_window "
                   f"({c.vest_width_window}): the vest-width source would never read")
    return out


def _regression_problems(reg: dict) -> list[str]:
    bad = [k for k in reg if k not in REGRESSION_KEYS]
    out = [f"regression: unknown coefficient(s) {', '.join(map(repr, bad))} (known: {', '.join(REGRESSION_KEYS)})"] \
        if bad else []
    if all(not reg.get(k) for k in ("a", "b", "c")):
        out.append("regression: a, b and c are all 0, so every box gives the same distance; "
                   "fit one with `neo-flight calibrate`")
    return out


def check_supervisor(c: Any) -> list[str]:
    """SupervisorConfig: the stop endpoint must be udp:HOST:PORT (safety.stop.parse_endpoint's form)."""
    ep = c.stop_endpoint
    if ep is None:
        return []
    why = None
    try:
        url = parse_link_url(ep)
        if url.scheme != "udp" or not ep.lower().startswith("udp:"):
            why = "the scheme must be udp:"
        elif not url.host:
            why = "the host is missing"
    except ConfigError as exc:
        why = exc.problems[0].split("; write it")[0]
    if why:
        return [f"stop_endpoint: {ep!r} does not parse ({why}); write udp:HOST:PORT, e.g. udp:127.0.0.1:14650, "
                f"or null to disable the UDP stop"]
    return []


def environment_problems(cfg: Any) -> tuple[list[str], list[str]]:
    """(errors, warnings) about files and onnxruntime providers, for `config check`."""
    errors: list[str] = []
    for key, value in (("models.detector", cfg.models.detector), ("models.depth", cfg.models.depth),
                       ("models.reid", cfg.models.reid),
                       ("estimation.calibration_file", cfg.estimation.calibration_file)):
        if value and not Path(value).is_file():
            what = "is a folder, not a file" if Path(value).is_dir() else "does not exist"
            errors.append(f"{key}: {value} {what} (relative paths are read from the folder you run neo-flight in)")
    warnings, perr = _provider_problems(list(cfg.models.providers))
    return errors + perr, warnings


def _provider_problems(requested: list[str]) -> tuple[list[str], list[str]]:
    """(warnings, errors): a listed provider missing here warns; none of them available is an error."""
    try:
        import onnxruntime as ort
    except ImportError:
        return ["models.providers: onnxruntime is not installed here, so providers were not checked"], []
    available = list(ort.get_available_providers())
    missing = [p for p in requested if p not in available]
    if requested and len(missing) == len(requested):
        return [], [f"models.providers: none of {', '.join(requested)} is available on this machine "
                    f"(available: {', '.join(available)}); list one of those, e.g. CPUExecutionProvider"]
    return [f"models.providers: {p} is not available on this machine (available: {', '.join(available)}); "
            f"fine if the drone's computer has it" for p in missing], []
