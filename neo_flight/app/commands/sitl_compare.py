"""`neo-flight sitl compare URL`: measure a MAVLink copter's response figures (real firmware or simulated).

Every duration is measured on the autopilot's own clock (time_boot_ms of its messages), so the figures
mean the same at any SITL speedup and on a loaded machine. The rows are those the simulated vehicle is
tuned against (README, "Simulated vehicle against the real firmware"):
first position after boot, armable in GUIDED, take-off to 1.8 m, 1 m/s body step to 63 %, stop from 1 m/s
after a zero setpoint (time to < 0.1 m/s and distance travelled), last setpoint to < 0.05 m/s (the
autopilot's own velocity timeout), LAND to disarmed. Then a stop sweep (`STOP_SPEEDS`): from each speed, the
step's time to 63 %, and the stop's time to < 0.1 m/s and distance, which the stopping envelope's S_stop(v)
must bound at every speed the controller may fly (controllers/envelope.py).

PX4 flies a velocity setpoint only in OFFBOARD (it loiters after AUTO.TAKEOFF), so every step is preceded by
`_velocity_mode` (a zero stream until OFFBOARD shows, then 1 s of zero hover); and since PX4's answer to our
silence is its offboard-loss failsafe (Position, which without RC descends and lands), the sweep flies before
the guided-timeout row there, and that row is NaN when the speed never reads < 0.05 m/s within 10 s.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

from neo_flight.types import VelocityCommand

__all__ = ["Figures", "StopFigure", "measure", "format_table", "ROWS", "STOP_SPEEDS", "stop_speed_problem"]

#: Speeds of the stop sweep, m/s: walking speeds and the follow controller's 2 m/s limit.
STOP_SPEEDS = (0.5, 1.0, 1.4, 2.0)

#: (key, row label) in the order of the README table.
ROWS = (
    ("first_position_s", "first position after boot, s"),
    ("armable_s", "armable in GUIDED, s"),
    ("takeoff_s", "take-off to 1.8 m, s"),
    ("step63_s", "1 m/s body-velocity step, time to 63 %, s"),
    ("stop_s", "stop from 1 m/s after a zero setpoint, to < 0.1 m/s, s"),
    ("stop_distance_m", "distance travelled in that stop, m"),
    ("guided_timeout_s", "last setpoint to < 0.05 m/s (guided timeout), s"),
    ("land_to_disarm_s", "LAND to disarmed, s"),
)


@dataclass
class Figures:
    first_position_s: float = math.nan
    armable_s: float = math.nan
    takeoff_s: float = math.nan
    step63_s: float = math.nan
    stop_s: float = math.nan
    stop_distance_m: float = math.nan
    guided_timeout_s: float = math.nan
    land_to_disarm_s: float = math.nan
    speedup: float = math.nan
    stop_sweep: list["StopFigure"] = field(default_factory=list)


@dataclass
class StopFigure:
    """One speed of the stop sweep: step from hover to `speed_mps`, then a zero setpoint."""

    speed_mps: float
    step63_s: float = math.nan
    speed_at_stop_mps: float = math.nan
    stop_s: float = math.nan
    distance_m: float = math.nan


class _Probe:
    """Reads the link's telemetry against the autopilot's clock."""

    def __init__(self, link: Any, wall_limit_s: float) -> None:
        self.link = link
        self.wall_limit_s = wall_limit_s

    def t(self) -> float:
        t = self.link.autopilot_time_s
        return math.nan if t is None else t

    def speed(self) -> float:
        v = self.link.telemetry().velocity
        return math.hypot(v[0], v[1]) if math.isfinite(v[0]) else math.nan

    def until(self, pred: Callable[[], bool], every: Callable[[], None] | None = None,
              within_s: float = math.inf) -> float:
        """Autopilot time at which `pred` first holds (calling `every` meanwhile, at ~50 Hz); TimeoutError
        after `wall_limit_s` wall seconds, or after `within_s` seconds of the autopilot's clock."""
        deadline = time.monotonic() + self.wall_limit_s
        t_end = self.t() + within_s
        while time.monotonic() < deadline:
            if pred():
                return self.t()
            if self.t() > t_end:
                break
            if every is not None:
                every()
            time.sleep(0.01)
        raise TimeoutError("the vehicle did not get there in time")

    def hold_for(self, seconds: float, every: Callable[[], None] | None = None) -> None:
        t0 = self.t()
        self.until(lambda: self.t() - t0 >= seconds, every)


def _stream(link: Any, cmd: VelocityCommand, period_s: float) -> Callable[[], None]:
    """A sender of `cmd` as one plain setpoint every `period_s` of the autopilot's clock."""
    last = [-math.inf]

    def send() -> None:
        t = link.autopilot_time_s or 0.0
        if t - last[0] >= period_s:
            last[0] = t
            link.send_setpoint_once(cmd)
    return send


def _velocity_mode(p: _Probe) -> None:
    """PX4: be in OFFBOARD, hovering on a zero stream, before a step is timed (ArduPilot: nothing to do).

    PX4 flies a SET_POSITION_TARGET_LOCAL_NED only in OFFBOARD: in any other mode (AUTO.LOITER after its
    take-off, Position after its offboard-loss failsafe) mavlink_receiver publishes the message as proof of
    life (offboard_control_mode) but not as a trajectory setpoint, so a step sent from Hold never moves the
    vehicle. OFFBOARD is accepted only after about 1 s of >= 2 Hz setpoints: the link's own streamer
    (send_velocity, a zero command) provides them and asks for OFFBOARD; then 1 s of zero hover in it."""
    link = p.link
    if getattr(link, "autopilot", None) != "px4" or link.telemetry().mode == "OFFBOARD":
        return
    zero = VelocityCommand.zero()
    last = [-math.inf]

    def keep() -> None:
        t = p.t()
        if not t - last[0] < 0.1:
            last[0] = t
            link.send_velocity(zero)
    p.until(lambda: link.telemetry().mode == "OFFBOARD", keep)
    p.hold_for(1.0, _stream(link, zero, 0.1))


def _stop(p: _Probe) -> tuple[float, float]:
    """Zero setpoints from here on: (time to < 0.1 m/s, distance travelled until < 0.02 m/s), then 2 s of hover."""
    link = p.link
    pos0 = link.telemetry().position
    link.send_setpoint_once(VelocityCommand.zero())
    t0 = p.t()
    stop = _stream(link, VelocityCommand.zero(), 0.1)
    stop_s = p.until(lambda: p.speed() < 0.1, stop) - t0
    p.until(lambda: p.speed() < 0.02, stop)
    distance = math.dist(link.telemetry().position[:2], pos0[:2])
    p.hold_for(2.0, stop)
    return stop_s, distance


def _sweep_point(p: _Probe, v: float) -> StopFigure:
    """Step to v m/s forward, fly 3 s more at it, then stop (`_stop`)."""
    _velocity_mode(p)
    go = _stream(p.link, VelocityCommand(v, 0.0, 0.0, 0.0), 0.1)
    go()
    t0 = p.t()
    out = StopFigure(speed_mps=v)
    out.step63_s = p.until(lambda: p.speed() >= 0.63 * v, go) - t0
    p.hold_for(3.0, go)  # steady by then (the 1 m/s step settles within about 2 s)
    out.speed_at_stop_mps = p.speed()
    out.stop_s, out.distance_m = _stop(p)
    return out


def _flight(p: _Probe, f: Figures, alt: float, stop_speeds: Sequence[float]) -> None:
    link = p.link
    px4 = getattr(link, "autopilot", None) == "px4"
    one = VelocityCommand(1.0, 0.0, 0.0, 0.0)
    t0 = p.t()
    link.takeoff(alt)
    f.takeoff_s = p.until(lambda: link.telemetry().altitude >= alt - 0.1) - t0
    p.hold_for(3.0)
    _velocity_mode(p)  # PX4 loiters after its take-off and flies setpoints only in OFFBOARD
    go = _stream(link, one, 0.1)
    go()
    t0 = p.t()
    f.step63_s = p.until(lambda: p.speed() >= 0.63, go) - t0
    p.hold_for(3.0, go)
    f.stop_s, f.stop_distance_m = _stop(p)
    if px4:
        # PX4's answer to our silence is a failsafe, not a stop: it leaves OFFBOARD (COM_OF_LOSS_T) for
        # Position, which without RC descends and lands. So on PX4 the sweep flies before that row.
        for v in stop_speeds:
            f.stop_sweep.append(_sweep_point(p, v))
    go = _stream(link, one, 0.1)
    p.until(lambda: p.speed() >= 0.95, go)
    p.hold_for(2.0, go)
    t_last = p.t()
    link.send_setpoint_once(one)  # the last one: now only the autopilot's own timeout stops it
    if px4:
        try:  # SIH's velocity estimate in that descent may never read < 0.05 m/s: bounded, NaN then
            f.guided_timeout_s = p.until(lambda: p.speed() < 0.05, within_s=10.0) - t_last
        except TimeoutError:
            f.guided_timeout_s = math.nan
        if link.telemetry().pilot_override:
            link.acknowledge_override()  # the failsafe this row provoked on purpose, not a pilot
        if not link.telemetry().armed:
            return  # the failsafe already landed it: no LAND row
    else:
        f.guided_timeout_s = p.until(lambda: p.speed() < 0.05) - t_last
        p.hold_for(1.0, _stream(link, VelocityCommand.zero(), 0.1))
        for v in stop_speeds:
            f.stop_sweep.append(_sweep_point(p, v))
    t0 = p.t()
    link.land()
    f.land_to_disarm_s = p.until(lambda: not link.telemetry().armed) - t0


def stop_speed_problem(speeds: Sequence[float]) -> str | None:
    """Why `speeds` cannot be a stop sweep (each must lie in (0, 5] m/s), or None."""
    bad = [v for v in speeds if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v <= 5.0)]
    return f"stop sweep speeds must lie in (0, 5] m/s, got {bad}" if bad else None


def measure(url: str, *, autopilot: str = "auto", alt: float = 1.8, wall_limit_s: float = 180.0,
            link_factory: Callable[..., Any] | None = None, stop_speeds: Sequence[float] = STOP_SPEEDS) -> Figures:
    """Connect to a freshly started copter on `url`, fly the figures' manoeuvres and return them.

    `stop_speeds` (m/s, each in (0, 5]) are the stop sweep's speeds; empty: no sweep."""
    problem = stop_speed_problem(stop_speeds)
    if problem:
        raise ValueError(problem)
    if link_factory is None:
        from neo_flight.app.wiring import make_link
        from neo_flight.config import LinkConfig

        def link_factory(url: str, **settings: Any) -> Any:
            return make_link(LinkConfig(), url=url, **settings)

    f = Figures()
    # The firmware's own default hold (ArduCopter GUID_TIMEOUT 3 s, PX4 COM_OF_LOSS_T 1 s; the flight link
    # sets 0.1 s): the guided-timeout row measures the firmware's default, as the table did.
    link = link_factory(url, autopilot=autopilot, arm_retry_interval=0.2, startup_grace=60.0, telemetry_hz=50.0,
                        guided_timeout_s=1.0 if autopilot == "px4" else 3.0)
    try:
        link.connect(timeout=30.0)
        p = _Probe(link, wall_limit_s)
        w0, a0 = time.monotonic(), p.until(lambda: link.autopilot_time_s is not None)
        f.first_position_s = p.until(lambda: math.isfinite(link.telemetry().position[0]))
        link.arm(timeout=wall_limit_s)
        f.armable_s = p.t()
        _flight(p, f, alt, tuple(float(v) for v in stop_speeds))
        f.speedup = (p.t() - a0) / max(time.monotonic() - w0, 1e-6)
    finally:
        link.close()
    return f


def format_table(columns: dict[str, Figures]) -> str:
    """A Markdown table: one row per figure, one column per vehicle."""
    names = list(columns)
    out = ["| figure | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label in ROWS + (("speedup", "measured autopilot speedup (autopilot s / wall s)"),):
        cells = []
        for n in names:
            v = getattr(columns[n], key)
            cells.append("--" if not math.isfinite(v) else f"{v:.2f}")
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    speeds = sorted({s.speed_mps for fig in columns.values() for s in fig.stop_sweep})
    for v in speeds:
        for key, label in (("step63_s", f"step to {v:g} m/s, time to 63 %, s"),
                           ("stop_s", f"stop from {v:g} m/s, to < 0.1 m/s, s"),
                           ("distance_m", f"stop from {v:g} m/s, distance, m")):
            cells = []
            for n in names:
                hit = [s for s in columns[n].stop_sweep if s.speed_mps == v]
                x = getattr(hit[0], key) if hit else math.nan
                cells.append("--" if not math.isfinite(x) else f"{x:.2f}")
            out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _json_value(v: Any) -> Any:
    if isinstance(v, float):
        return None if not math.isfinite(v) else round(v, 3)
    if isinstance(v, list):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    return v


def to_json(figures: Figures) -> str:
    """The figures as JSON (NaN as null; the sweep as a list of objects)."""
    return json.dumps(_json_value(asdict(figures)), indent=2)
