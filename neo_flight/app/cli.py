"""`neo-flight` command line. Each sub-command lives in `neo_flight/app/commands/<name>.py`,
exposing `register(subparsers)`; heavy imports happen inside each command's run function."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from neo_flight import __version__
from neo_flight.errors import NeoFlightError

#: (module under neo_flight.app.commands) in the order `--help` lists them.
COMMAND_MODULES = (
    "sim",
    "campaign",
    "fly",
    "calibrate",
    "eval",
    "bench",
    "sitl",
    "replay",
    "config_cmd",
    "models",
    "tune_vest",
    "perceive",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="neo-flight",
        description="Assistive drone flight stack: follow a visually impaired person and warn of obstacles.",
    )
    parser.add_argument("--version", action="version", version=f"neo-flight {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"neo_flight.app.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"neo_flight.app.commands.{name}":
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except NeoFlightError as exc:
        print(f"neo-flight {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"neo-flight {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
