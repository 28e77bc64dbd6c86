"""What to tell the VIP, when, and through which sinks.

`CuePolicy` turns zone updates and supervisor state changes into `Cue`s and releases
at most one utterance at a time through `next(t)`: an imminent hazard preempts
anything lower (the sinks cut the current utterance), a new or escalated hazard is
cued at once, a standing hazard is repeated no more often than its interval, and a
minimum gap separates utterances otherwise. Priority: imminent hazard > warning state
cue ("guidance lost, please stop", "landing") > caution hazard > info state cue
("following").

Sinks (`safety/cue_sinks.py`, re-exported here) are callables `sink(cue)`: `LogSink`,
`SpeechSink` (espeak-ng when installed, else a WAV tone pattern per level), `CallableSink` (e.g.
the link's `send_text`), and `CueFanout`, which delivers to several sinks and survives one that
raises.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from neo_flight.config import CuesConfig, checked_section
from neo_flight.types import Cue, Hazard
from safety.cue_sinks import (  # noqa: F401 (the sinks' names stay importable from here)
    TONE_PATTERNS, CallableSink, CueFanout, LogSink, SpeechSink, default_sinks, write_tone)

__all__ = [
    "CuePolicy",
    "phrase",
    "distance_words",
    "number_words",
    "state_phrase",
    "cue_priority",
    "LogSink",
    "SpeechSink",
    "CallableSink",
    "CueFanout",
    "default_sinks",
    "write_tone",
    "TONE_PATTERNS",
]

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------- phrasing

_ONES = ("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
         "fifteen sixteen seventeen eighteen nineteen").split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()


def number_words(n: int) -> str:
    """0..999 in English words ("twenty one")."""
    n = int(n)
    if n < 0:
        return "minus " + number_words(-n)
    if n < 20:
        return _ONES[n]
    if n < 100:
        tens, ones = divmod(n, 10)
        return _TENS[tens] + ("" if ones == 0 else " " + _ONES[ones])
    if n < 1000:
        hundreds, rest = divmod(n, 100)
        return _ONES[hundreds] + " hundred" + ("" if rest == 0 else " and " + number_words(rest))
    return str(n)


def distance_words(metres: float) -> str:
    """A distance as a person hears it: half metres below 2 m, whole metres from 2 m."""
    if not math.isfinite(metres) or metres < 0.25:
        return "very close"
    if metres < 1.75:  # rounds to 0.5, 1 or 1.5
        halves = int(math.floor(metres * 2.0 + 0.5))
        whole, half = divmod(halves, 2)
        if whole == 0:
            return "half a metre"
        if half:
            return f"{number_words(whole)} and a half metres"
        return "one metre" if whole == 1 else f"{number_words(whole)} metres"
    return f"{number_words(int(math.floor(metres + 0.5)))} metres"


def phrase(hazard: Hazard) -> str:
    """Spoken text for a hazard: "car ahead right, one metre", "bicycle ahead, four metres"."""
    name = hazard.class_name.replace("_", " ").strip() or "obstacle"
    if hazard.side == "ahead":
        where = "ahead"
    elif hazard.ahead >= 0.5:
        where = f"ahead {hazard.side}"
    else:
        where = f"on your {hazard.side}"  # abeam: beside rather than in front
    return f"{name} {where}, {distance_words(hazard.distance_to_vip)}"


#: Supervisor cause code (the reason's prefix before ":") -> (text, level) for each state.
_STATE_CAUSE_PHRASES: dict[tuple[str, str], tuple[str, str]] = {
    ("land", "battery_low"): ("battery low, landing", "warning"),
    ("land", "operator_stop"): ("stopping, landing", "warning"),
    ("land", "link_lost"): ("link lost, landing", "warning"),
    ("land", "vip_lost"): ("guidance lost, landing", "warning"),
    ("land", "identity_ambiguous"): ("guidance lost, landing", "warning"),
    ("land", "geofence"): ("boundary reached, landing", "warning"),
    ("land", "acquire_timeout"): ("cannot find you, landing", "warning"),
    ("hold", "link_lost"): ("link lost, please stop", "warning"),
    ("hold", "geofence"): ("boundary reached, please stop", "warning"),
    ("hold", "vip_lost"): ("guidance lost, please stop", "warning"),
    ("hold", "vip_coasting"): ("guidance lost, please stop", "warning"),
    ("hold", "identity_ambiguous"): ("guidance lost, please stop", "warning"),
    ("preflight", "operator_stop"): ("stopping", "warning"),
}
_STATE_PHRASES: dict[str, tuple[str, str]] = {
    "preflight": ("ready", "info"),
    "takeoff": ("taking off, please stand still", "warning"),
    "acquire": ("looking for you", "info"),
    "follow": ("following", "info"),
    "hold": ("guidance lost, please stop", "warning"),
    "land": ("landing", "warning"),
    "landed": ("landed", "info"),
    "emergency": ("pilot has control, please stop", "warning"),
}


def state_phrase(state: str, reason: str = "") -> tuple[str, str]:
    """(text, level) to say when the supervisor enters `state` for `reason` ("cause: details")."""
    cause = reason.split(":", 1)[0].strip() if reason else ""
    hit = _STATE_CAUSE_PHRASES.get((state, cause))
    if hit is not None:
        return hit
    return _STATE_PHRASES.get(state, (state.replace("_", " "), "info"))


def cue_priority(cue: Cue) -> int:
    """Larger speaks first: imminent 3, warning 2, caution 1, info 0."""
    return {"imminent": 3, "warning": 2, "caution": 1}.get(cue.level, 0)


# ---------------------------------------------------------------------- policy

@dataclass
class _Spoken:
    t: float
    until: float
    priority: int


class CuePolicy:
    """Chooses which cue to say and when; `next(t)` releases at most one utterance at a time."""

    def __init__(self, config: CuesConfig | None = None, *, bands_m: tuple[float, float] = (1.5, 5.5)) -> None:
        self.config = checked_section(config or CuesConfig(), "safety.cues")
        #: (imminent, caution) outer edges, m (the zones' bands): a standing hazard is repeated only
        #: while its distance lies inside its level's band, not in the zones' hysteresis margin.
        self.bands_m = (float(bands_m[0]), float(bands_m[1]))
        self._hazard_pending: dict[int, Cue] = {}
        self._state_pending: Cue | None = None
        self._last_said: dict[int, float] = {}
        self._last_level: dict[int, str] = {}
        self._speaking: _Spoken | None = None
        #: Counters: queued, spoken, preempted, dropped_stale.
        self.stats: dict[str, int] = {"queued": 0, "spoken": 0, "preempted": 0, "dropped_stale": 0}

    # -------------------------------------------------------------- inputs
    def on_zones(self, t: float, update) -> list[Cue]:
        """Queue cues for a `ZoneUpdate`: new/escalated hazards at once, standing ones when due."""
        present = {h.id: h for h in update.hazards}
        for hid in [h for h in self._hazard_pending if h not in present]:
            del self._hazard_pending[hid]  # cleared before it was said
            self.stats["dropped_stale"] += 1
        for hid in [h for h in self._last_said if h not in present]:
            del self._last_said[hid]
            self._last_level.pop(hid, None)
        urgent = {tr.hazard.id for tr in update.transitions if tr.kind in ("raised", "escalated")}
        out: list[Cue] = []
        for h in update.hazards:
            interval = self.config.imminent_repeat_s if h.level == "imminent" else self.config.repeat_interval_s
            last = self._last_said.get(h.id)
            due = h.id in urgent or last is None or (t - last >= interval and self._in_band(h))
            if h.level == "imminent" and self._last_level.get(h.id) not in (None, "imminent"):
                due = True  # escalated since it was last said
            if not due:
                continue
            pending = self._hazard_pending.get(h.id)
            cue = Cue(t, phrase(h), "hazard", h.level, h.id)
            if pending is not None and pending.level == cue.level and h.id not in urgent:
                # Already waiting: refresh the words (distance) but keep its place in the queue.
                self._hazard_pending[h.id] = Cue(pending.t, cue.text, "hazard", cue.level, h.id)
                continue
            self._hazard_pending[h.id] = cue
            self.stats["queued"] += 1
            out.append(cue)
        return out

    def _in_band(self, h: Hazard) -> bool:
        """Whether the hazard's distance lies inside its own level's band (issue 14: a repeat names a
        distance, and "five metres" said of an object the zones keep by hysteresis at 5.7 m is wrong)."""
        return h.distance_to_vip <= (self.bands_m[0] if h.level == "imminent" else self.bands_m[1])

    def on_state(self, t: float, state: str, reason: str = "") -> list[Cue]:
        """Queue the cue for a supervisor state change (the newest state supersedes a pending one)."""
        text, level = state_phrase(state, reason)
        cue = Cue(t, text, "state", level)
        self._state_pending = cue
        self.stats["queued"] += 1
        return [cue]

    def say(self, t: float, text: str, level: str = "info") -> Cue:
        """Queue a free-form state cue (e.g. "stop received")."""
        cue = Cue(t, text, "state", level)
        self._state_pending = cue
        self.stats["queued"] += 1
        return cue

    # -------------------------------------------------------------- output
    @property
    def pending(self) -> list[Cue]:
        """Waiting cues, the one `next` would give first first."""
        cues = list(self._hazard_pending.values())
        if self._state_pending is not None:
            cues.append(self._state_pending)
        return sorted(cues, key=self._order)

    @property
    def speaking(self) -> bool:
        return self._speaking is not None

    def busy(self, t: float) -> bool:
        """True while the last utterance (or the gap after it) is still running."""
        return self._speaking is not None and t < self._speaking.until

    def next(self, t: float) -> Cue | None:
        """The cue to say now, or None (busy, or nothing waiting)."""
        best = None
        for cue in self._hazard_pending.values():
            if best is None or self._order(cue) < self._order(best):
                best = cue
        if self._state_pending is not None and (best is None or self._order(self._state_pending) < self._order(best)):
            best = self._state_pending
        if best is None:
            return None
        prio = cue_priority(best)
        if self.busy(t):
            # Only an imminent hazard may cut in, and only over something less urgent.
            if not (best.level == "imminent" and prio > self._speaking.priority):
                return None
            self.stats["preempted"] += 1
        if best.kind == "hazard":
            del self._hazard_pending[best.hazard_id]
            self._last_said[best.hazard_id] = t
            self._last_level[best.hazard_id] = best.level
        else:
            self._state_pending = None
        duration = len(best.text.split()) / self.config.speech_rate_wps + 0.3
        self._speaking = _Spoken(t, t + max(self.config.min_gap_s, duration), prio)
        self.stats["spoken"] += 1
        return Cue(t, best.text, best.kind, best.level, best.hazard_id)

    @staticmethod
    def _order(cue: Cue) -> tuple:
        return (-cue_priority(cue), cue.t, cue.hazard_id or 0)
