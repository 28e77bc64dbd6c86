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
    from neo_flight.errors import ConfigError

    try:
        load_config(args.file)
    except ConfigError as exc:
        print(f"{args.file}: {len(exc.problems)} problem(s)")
        for p in exc.problems:
            print(f"  - {p}")
        return 1
    print(f"{args.file}: OK")
    return 0


def _show(args: argparse.Namespace) -> int:
    from neo_flight.config import config_to_mapping, load_config

    yaml.safe_dump(config_to_mapping(load_config(args.file)), sys.stdout, sort_keys=False)
    return 0
