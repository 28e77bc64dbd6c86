"""Shared command-line argument types and messages for the commands (sim, fly, eval, calibrate)."""
from __future__ import annotations

import argparse
import math
from typing import Any


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (rejects nan, inf, 0 and negatives)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give a finite number of seconds > 0 (e.g. 60)")
    return value


def add_force(parser: argparse.ArgumentParser) -> None:
    """`--force`: replace a non-empty --out folder that holds no finished run of this command."""
    parser.add_argument("--force", action="store_true",
                        help="replace the contents of a non-empty --out folder (a finished run of the same "
                             "command is replaced without it)")


def interrupted_line(mission: Any) -> str:
    """The truth after an interrupt: what the exit path sent and the vehicle's last known state."""
    from neo_flight.interrupt import describe_vehicle

    if mission is None:
        return "interrupted before the mission started: nothing was flown"
    report = getattr(mission, "exit_report", None)
    if report is not None:
        landed = not report.land_sent and report.confirmed  # the mission's own landing finished
        return f"interrupted: {'the mission landed the drone; ' if landed else ''}{report.describe()}"
    try:
        tel = mission.link.telemetry()
    except Exception:  # noqa: BLE001 - report what we know
        tel = None
    return f"interrupted: vehicle {describe_vehicle(tel)} when we exited"
