"""`neo-flight sim --vehicle external`: a real autopilot (ArduCopter or PX4 SITL, or any MAVLink copter).

The world is anchored at the drone's pose once the autopilot has one. Real firmware sends no position
until its EKF has an origin (ArduCopter SITL: about 40 s at speedup 1, see ../shared/sitl/README.md in the
project's test material), so `wait_for_pose` waits for a finite position (saying so on the progress line)
before the mission is made; the mission's timers ("VIP never acquired", acquisition) therefore count
from the moment the vehicle is ready, not from process start.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any, Callable

from neo_flight.app import wiring
from neo_flight.config import LinkConfig
from neo_flight.errors import LinkTimeout, ScenarioError
from sim_sitl.firmware_battery import FirmwareBattery
from sim_sitl.relay import LinkRelay

__all__ = ["ExternalVehicle", "WAITING_FOR_POSITION", "MAX_LATE_FRACTION"]

log = logging.getLogger(__name__)

#: A run whose frames fall more than LATE_S behind the autopilot's clock (a quarter of a second: as much
#: added delay as a slow perception pipeline) more often than this has not flown the scenario as written
#: (the machine could not keep up): it fails instead of reporting figures.
MAX_LATE_FRACTION = 0.05
LATE_S = 0.25
#: The progress line's state while the autopilot has no position yet.
WAITING_FOR_POSITION = "waiting for the autopilot's position"


class ExternalVehicle:
    """The link to an external autopilot and the anchoring of the simulated world to its pose."""

    def __init__(self, link_cfg: LinkConfig, *, url: str | None, autopilot: str | None, clock: Any,
                 tlog: str | None, start: tuple[float, float, float], relay: bool = False,
                 battery: tuple[float, float] | None = None) -> None:
        overrides: dict[str, Any] = {"clock": clock, "tlog": tlog if tlog else link_cfg.tlog}
        #: Between the link and the autopilot when the scenario has link faults (sim_sitl/relay.py).
        self.relay = LinkRelay(url or link_cfg.url, clock) if relay else None
        if self.relay is not None:
            overrides["url"] = self.relay.url
        elif url:
            overrides["url"] = url
        if autopilot:
            overrides["autopilot"] = autopilot
        self.link = wiring.make_link(dataclasses.replace(link_cfg, kind="mavlink"), **overrides)
        self._clock = clock
        self._start = start
        self.origin: tuple[float, float, float] | None = None
        self._last: tuple[tuple[float, float, float], float] | None = None
        self.waited_s = 0.0
        self.frames = 0
        self.late_frames = 0
        self.worst_late_s = 0.0
        #: (start %, reserve %) when the scenario has battery faults: sim_sitl/firmware_battery.py, set at anchoring.
        self._battery_plan = battery
        self.battery: FirmwareBattery | None = None

    @staticmethod
    def _valid(tel: Any) -> bool:
        return all(math.isfinite(v) for v in tel.position) and math.isfinite(tel.yaw) and tel.link_ok

    def wait_for_pose(self, timeout_s: float, progress: Callable[[str, float], None] | None = None,
                      settle_s: float = 1.0, settle_m: float = 0.1) -> float:
        """Block until the autopilot reports a valid pose that has settled (moved less than `settle_m` for
        `settle_s`: the first EKF positions after the origin still jump), then anchor the world there."""
        t0 = self._clock.now()
        since: tuple[float, tuple[float, float]] | None = None
        while True:
            tel = self.link.telemetry()
            now = self._clock.now()
            waited = now - t0
            if self._valid(tel):
                here = (tel.position[0], tel.position[1])
                if since is None or math.dist(here, since[1]) > settle_m:
                    since = (now, here)
                elif now - since[0] >= settle_s:
                    self._anchor(tel)
                    self.waited_s = waited
                    log.info("autopilot position after %.1f s: world anchored", waited)
                    self._start_battery()
                    return waited
            else:
                since = None
            if waited > timeout_s:
                raise LinkTimeout(
                    f"the autopilot sent no position within {timeout_s:.0f} s of connecting ({tel.mode}, "
                    f"{tel.last_status_text or 'no status text'}): check its GPS/EKF (SITL needs a home "
                    "position) and that LOCAL_POSITION_NED is streamed")
            if progress is not None:
                progress(WAITING_FOR_POSITION, waited)
            self._clock.sleep(0.1)

    @staticmethod
    def battery_plan(scenario: Any, cfg: Any) -> tuple[float, float] | None:
        """(start %, reserve %) for a scenario with battery faults or a part-charged pack; None otherwise."""
        if scenario.drone.battery_pct >= 100.0 and not any(f.kind == "battery_sag" for f in scenario.faults):
            return None
        return float(scenario.drone.battery_pct), float(cfg.safety.supervisor.battery_reserve_pct)

    def _start_battery(self) -> None:
        if self._battery_plan is None:
            return
        if self.link.autopilot != "ardupilot":
            raise ScenarioError(f"battery faults on an external {self.link.autopilot} vehicle are not supported: "
                                "they drive ArduPilot SITL's SIM_BATT_VOLTAGE (use ArduCopter SITL)")
        self.battery = FirmwareBattery(self.link, *self._battery_plan)
        self.battery.start()

    def sag_battery(self, drop_pct: float) -> None:
        """A scenario battery_sag step: the firmware's voltage sags (sim_sitl/firmware_battery.py)."""
        if self.battery is not None:
            self.battery.sag(drop_pct)

    def _anchor(self, tel: Any) -> None:
        """The autopilot's pose now is the scenario's start pose: remember where that was in its frame."""
        self.origin = (tel.position[0], tel.position[1], tel.yaw - self._start[2])

    def pose(self) -> tuple[tuple[float, float, float], float]:
        """The drone's pose in the scenario's frame (anchored: the start pose is the first valid pose)."""
        tel = self.link.telemetry()
        if self.battery is not None:
            self.battery.service()
        if self.origin is None:
            if not self._valid(tel):
                n0, e0, yaw0 = self._start
                return (n0, e0, 0.0), yaw0
            self._anchor(tel)
        if not self._valid(tel) and self._last is not None:
            return self._last  # a gap in the autopilot's estimate: keep the last pose it gave
        an, ae, oyaw = self.origin  # the anchor point in the autopilot's frame, and the heading offset
        n0, e0, _ = self._start
        c, s = math.cos(-oyaw), math.sin(-oyaw)
        dn, de = tel.position[0] - an, tel.position[1] - ae
        self._last = ((n0 + c * dn - s * de, e0 + s * dn + c * de, tel.position[2]), tel.yaw - oyaw)
        return self._last

    # ------------------------------------------------------------------ keeping up with the autopilot
    def frame_late(self, late_s: float, period_s: float) -> None:
        """The runner reached a frame `late_s` after its time on the autopilot's clock."""
        self.frames += 1
        self.worst_late_s = max(self.worst_late_s, late_s)
        if late_s > max(LATE_S, period_s):
            self.late_frames += 1

    def clock_report(self) -> dict:
        clock = self._clock
        return {"rate": round(float(getattr(clock, "rate", 1.0)), 3), "late_frames": self.late_frames,
                "worst_late_s": round(self.worst_late_s, 3), "waited_for_position_s": round(self.waited_s, 2),
                **({"firmware_battery": self.battery.report()} if self.battery is not None else {})}

    def check_kept_up(self, frames: int | None = None) -> None:
        """Raise when too many frames were late against the autopilot's clock (see MAX_LATE_FRACTION)."""
        n = frames if frames is not None else self.frames
        if n and self.late_frames / n > MAX_LATE_FRACTION:
            raise ScenarioError(
                f"this machine could not keep up with the autopilot's clock: {self.late_frames} of {n} frames "
                f"were more than {LATE_S:.2f} s late (worst {self.worst_late_s:.2f} s, autopilot running at "
                f"{getattr(self._clock, 'rate', 1.0):.2f}x wall time); the figures would describe a different "
                "experiment. Run the SITL at a lower --speedup or on a less loaded machine")

    def close(self) -> None:
        if self.relay is not None:
            self.relay.close()
