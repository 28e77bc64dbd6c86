"""`neo-flight config check FILE` and `neo-flight config show`."""
from __future__ import annotations

import argparse
import sys

import yaml


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="check or show a flight configuration")
    csub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    c = csub.add_parser("check", help="validate a flight YAML and list every problem")
    c.add_argument("file", help="flight configuration YAML")
    c.set_defaults(func=_check)
    s = csub.add_parser("show", help="print the configuration with defaults filled in")
    s.add_argument("file", nargs="?", help="flight configuration YAML (default: built-in defaults)")
    s.set_defaults(func=_show)


def _check(args: argparse.Namespace) -> int:
    from neo_flight.config import load_config
    from neo_flight.config_checks import environment_problems
    from neo_flight.errors import ConfigError

    try:
        cfg = load_config(args.file)
    except ConfigError as exc:
        print(f"{args.file}: {len(exc.problems)} problem(s)")
        for p in exc.problems:
            print(f"  - {p}")
        return 1
    errors, warnings = environment_problems(cfg)
    errors += _calibration_problems(cfg.estimation.calibration_file)
    for w in warnings:
        print(f"{args.file}: warning: {w}")
    if errors:
        print(f"{args.file}: {len(errors)} problem(s)")
        for p in errors:
            print(f"  - {p}")
        return 1
    print(f"{args.file}: OK" + (f" ({len(warnings)} warning(s))" if warnings else ""))
    return 0


def _calibration_problems(path: str | None) -> list[str]:
    """A calibration file that exists must also load (its own problems, one line each)."""
    from pathlib import Path

    from neo_flight.calibration_file import read_calibration
    from neo_flight.errors import CalibrationError

    if not path or not Path(path).is_file():
        return []  # a missing file is reported by environment_problems
    try:
        read_calibration(path)
    except CalibrationError as exc:
        return [f"estimation.calibration_file: {line.strip().lstrip('- ')}" for line in str(exc).splitlines()
                if line.strip()]
    return []


def _show(args: argparse.Namespace) -> int:
    from neo_flight.config import config_to_mapping, load_config

    from neo_flight.errors import ConfigError

    try:
        cfg = load_config(args.file)
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    yaml.safe_dump(config_to_mapping(cfg), sys.stdout, sort_keys=False)
    return 0
