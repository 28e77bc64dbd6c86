"""The checker for a scenario's `expect` block, applied to a run's metrics (the runner's tests and campaigns).

Outcomes. A run's `failsafe.outcome` (sim_sitl.metrics) says how the run ENDED: `landed_disarmed`,
`landed` (still armed) or `ended_in_<state>` (cut while airborne). The runner asks the mission to stop
when the scenario's time is up, so a flight that went perfectly also ends `landed_disarmed`. An
expectation's outcome is therefore read together with WHY the drone first landed:

* the *landing cause* is the cause code (text before ':') of the first `failsafe.events` entry
  after acquisition whose state is `land`, `landed` or `emergency`; `None` when it never got there.
* `completed`: the VIP was acquired (a `follow` event) and followed to the scenario's end with no
  failsafe landing: the landing cause is `None` (run cut while following or holding: outcome
  `ended_in_follow` / `ended_in_hold`) or `operator_stop` (the runner's end-of-scenario stop), and a
  landing that happened ended `landed_disarmed`.
* `landed`: a failsafe (any cause other than `operator_stop`) landed the drone and it ended
  `landed_disarmed`.

`failsafe: KEYWORD`: for `landed`, the landing event's reason contains KEYWORD (e.g. `link` in
`link_lost: silent 8.1 s ...`); for `completed`, some event's reason contains it (a failsafe that was
survived, e.g. a hold). `min_time_in_band_frac` reads `follow.time_in_band_frac`; `min_recalibrations`
reads `recalibrations`; `never_follow` reads `identity.followed` (object id -> frames in which the box
the mission took for its VIP was a stranger's; see `sim_sitl.metrics`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from sim_sitl.scenario import Expectation

__all__ = ["ExpectResult", "check_expect", "landing_event", "OUTCOME_RULES"]

#: What each expected outcome means (the module docstring has the full rule).
OUTCOME_RULES: Mapping[str, str] = {
    "completed": "acquired; no landing, or only the runner's operator_stop one; a landing ends landed_disarmed",
    "landed": "acquired; first landing by a failsafe (cause other than operator_stop); ends landed_disarmed",
}
_LANDING_STATES = ("land", "landed", "emergency")
_ENDED_AIRBORNE_OK = ("ended_in_follow", "ended_in_hold")


@dataclass(frozen=True)
class ExpectResult:
    """Whether a run met its scenario's expectations; `failures` says which did not, and by how much."""

    passed: bool
    failures: list[str] = field(default_factory=list)

    def __bool__(self) -> bool:
        return self.passed


def landing_event(events: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The first event after acquisition (the first `follow`) whose state is land/landed/emergency."""
    acquired = False
    for e in events:
        if e.get("state") == "follow":
            acquired = True
        elif acquired and e.get("state") in _LANDING_STATES:
            return e
    return None


def _cause(event: Mapping[str, Any] | None) -> str | None:
    if event is None:
        return None
    return str(event.get("reason", "")).split(":", 1)[0].strip()


def _outcome_failures(expect: Expectation, metrics: Mapping[str, Any]) -> list[str]:
    fs = metrics.get("failsafe") or {}
    events = list(fs.get("events") or [])
    outcome = fs.get("outcome")
    if not any(e.get("state") == "follow" for e in events):
        return [f"outcome: expected {expect.outcome}, but the VIP was never acquired (run outcome {outcome})"]
    land = landing_event(events)
    cause = _cause(land)
    out: list[str] = []
    if expect.outcome == "completed":
        if cause not in (None, "operator_stop"):
            out.append(f"outcome: expected completed, but a failsafe landed the drone at t={land['t']:.1f} s "
                       f"({land.get('reason', '')})")
        elif cause is None and outcome not in _ENDED_AIRBORNE_OK:
            out.append(f"outcome: expected completed, run ended {outcome}")
        elif cause is not None and outcome != "landed_disarmed":
            out.append(f"outcome: expected completed (then landed_disarmed), run ended {outcome}")
    else:  # landed
        if cause in (None, "operator_stop"):
            out.append(f"outcome: expected a failsafe landing, got {'none' if cause is None else 'only the end-of-run stop'}"
                       f" (run outcome {outcome})")
        elif outcome != "landed_disarmed":
            out.append(f"outcome: expected landed_disarmed after the {cause} landing, run ended {outcome}")
    if expect.failsafe:
        key = expect.failsafe.lower()
        if expect.outcome == "landed":
            if land is not None and key not in str(land.get("reason", "")).lower():
                out.append(f"failsafe: expected a landing for {expect.failsafe!r}, got {land.get('reason', '')!r}")
        elif not any(key in str(e.get("reason", "")).lower() for e in events):
            out.append(f"failsafe: no event's reason mentions {expect.failsafe!r}")
    return out


def check_expect(expect: Expectation, metrics: Mapping[str, Any]) -> ExpectResult:
    """Check one run's metrics (the metrics.json mapping) against a scenario's `expect` block."""
    failures = _outcome_failures(expect, metrics)
    if expect.min_time_in_band_frac is not None:
        frac = (metrics.get("follow") or {}).get("time_in_band_frac")
        if frac is None or frac < expect.min_time_in_band_frac:
            failures.append(f"min_time_in_band_frac: expected >= {expect.min_time_in_band_frac:g}, got {frac}")
    if expect.min_recalibrations:
        n = metrics.get("recalibrations")
        if n is None or n < expect.min_recalibrations:
            failures.append(f"min_recalibrations: expected >= {expect.min_recalibrations}, got {n}")
    if expect.never_follow:
        ident = metrics.get("identity")
        if not isinstance(ident, Mapping) or "followed" not in ident:
            failures.append("never_follow: the metrics have no identity.followed block to check")
        else:
            for oid in expect.never_follow:
                n = int((ident["followed"] or {}).get(oid, 0))
                if n > 0:
                    failures.append(f"never_follow: the mission followed {oid} in {n} frame(s)")
    return ExpectResult(not failures, failures)
