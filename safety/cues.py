"""What to tell the VIP, when, and through which sinks.

`CuePolicy` turns zone updates and supervisor state changes into `Cue`s and releases
at most one utterance at a time through `next(t)`: an imminent hazard preempts
anything lower (the sinks cut the current utterance), a new or escalated hazard is
cued at once, a standing hazard is repeated no more often than its interval, and a
minimum gap separates utterances otherwise. Priority: imminent hazard > warning state
cue ("guidance lost, please stop", "landing") > caution hazard > info state cue
("following").

Sinks are callables `sink(cue)`: `LogSink`, `SpeechSink` (espeak-ng when installed,
else a WAV tone pattern per level), `CallableSink` (e.g. the link's `send_text`), and
`CueFanout`, which delivers to several sinks and survives one that raises.
"""
from __future__ import annotations

import logging
import math
import shutil
import subprocess
import tempfile
import wave
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from neo_flight.config import CuesConfig
from neo_flight.types import Cue, Hazard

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

    def __init__(self, config: CuesConfig | None = None) -> None:
        self.config = config or CuesConfig()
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
            due = h.id in urgent or last is None or t - last >= interval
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


# ---------------------------------------------------------------------- sinks

_SEVERITY = {"imminent": "critical", "warning": "warning", "caution": "notice", "info": "info"}


class LogSink:
    """Writes every cue to the log (the console when the CLI configured logging)."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.log = logger or logging.getLogger("neo_flight.cues")

    def __call__(self, cue: Cue) -> None:
        lvl = logging.WARNING if cue.level in ("imminent", "warning") else logging.INFO
        self.log.log(lvl, "cue [%s] %s", cue.level, cue.text)


class CallableSink:
    """Hands each cue's text and a severity name to a callable (the app binds `link.send_text`)."""

    def __init__(self, fn: Callable[[str, str], object], *, with_severity: bool = True, max_len: int | None = 50) -> None:
        self.fn = fn
        self.with_severity = with_severity
        #: MAVLink STATUSTEXT holds 50 characters.
        self.max_len = max_len

    def __call__(self, cue: Cue) -> None:
        text = cue.text if self.max_len is None else cue.text[: self.max_len]
        if self.with_severity:
            self.fn(text, _SEVERITY.get(cue.level, "info"))
        else:
            self.fn(text)  # type: ignore[call-arg]


#: Tone pattern per level: list of (frequency_hz, seconds); frequency 0 is a pause.
TONE_PATTERNS: dict[str, list[tuple[float, float]]] = {
    "imminent": [(1400, 0.09), (0, 0.05)] * 4,
    "caution": [(880, 0.15), (0, 0.12)] * 2,
    "warning": [(520, 0.25), (0, 0.05), (780, 0.35)],
    "info": [(660, 0.12)],
}


def write_tone(path: str | Path, pattern: Sequence[tuple[float, float]], rate: int = 16000) -> Path:
    """Write a 16-bit mono WAV of beeps (5 ms fades so they do not click)."""
    chunks = []
    fade = int(0.005 * rate)
    for freq, seconds in pattern:
        n = max(1, int(seconds * rate))
        if freq <= 0:
            chunks.append(np.zeros(n))
            continue
        x = np.sin(2 * np.pi * freq * np.arange(n) / rate)
        ramp = np.ones(n)
        k = min(fade, n // 2)
        if k:
            ramp[:k] = np.linspace(0, 1, k)
            ramp[-k:] = np.linspace(1, 0, k)
        chunks.append(0.6 * x * ramp)
    pcm = (np.concatenate(chunks) * 32767).astype("<i2")
    path = Path(path)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())
    return path


class SpeechSink:
    """Speaks cues with espeak-ng when installed; otherwise plays (aplay) or writes a tone WAV per level.

    Never blocks: each utterance is a child process; a new cue cuts the one still
    running (the policy only hands a new cue over when the last one is done or is
    preempted by an imminent hazard). `mode` is "espeak-ng", "tone" or "off".
    """

    def __init__(self, config: CuesConfig | None = None, *, tone_dir: str | Path | None = None) -> None:
        self.config = config or CuesConfig()
        self.espeak = shutil.which("espeak-ng") if self.config.speech else None
        self.aplay = shutil.which("aplay")
        self._proc: subprocess.Popen | None = None
        self._tone_dir = Path(tone_dir or self.config.tone_dir) if (tone_dir or self.config.tone_dir) else None
        self._tones: dict[str, Path] = {}
        #: Path of the last tone handed out (tone mode), for logs and tests.
        self.last_tone: Path | None = None
        if not self.config.speech:
            self.mode = "off"
        elif self.espeak:
            self.mode = "espeak-ng"
        elif self.config.tone_fallback:
            self.mode = "tone"
            log.info("espeak-ng not found: cues become tone patterns%s", "" if self.aplay else " (written, no aplay to play them)")
        else:
            self.mode = "off"

    def __call__(self, cue: Cue) -> None:
        if self.mode == "off":
            return
        if self.mode == "espeak-ng":
            self._spawn([self.espeak, "-v", self.config.voice, "--", cue.text])
            return
        path = self.tone_path(cue.level)
        self.last_tone = path
        if self.aplay:
            self._spawn([self.aplay, "-q", str(path)])

    def tone_path(self, level: str) -> Path:
        """The WAV for a level, generated on first use."""
        path = self._tones.get(level)
        if path is None:
            if self._tone_dir is None:
                self._tone_dir = Path(tempfile.mkdtemp(prefix="neoflight-tones-"))
            self._tone_dir.mkdir(parents=True, exist_ok=True)
            pattern = TONE_PATTERNS.get(level, TONE_PATTERNS["info"])
            path = write_tone(self._tone_dir / f"cue_{level}.wav", pattern)
            self._tones[level] = path
        return path

    def _spawn(self, argv: list[str]) -> None:
        self._stop_current()
        self._proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )

    def _stop_current(self) -> None:
        p = self._proc
        if p is not None and p.poll() is None:
            p.terminate()  # cut the utterance still running; reaped below
            try:
                p.wait(timeout=0.05)
            except subprocess.TimeoutExpired:
                p.kill()
        self._proc = None

    def close(self) -> None:
        """Stop any utterance still running."""
        self._stop_current()


class CueFanout:
    """Delivers each cue to every sink; a sink that raises is logged and counted, the rest still get it."""

    def __init__(self, sinks: Iterable[Callable[[Cue], object]]) -> None:
        self.sinks = list(sinks)
        #: Failures per sink index.
        self.failures: dict[int, int] = {}

    def __call__(self, cue: Cue) -> int:
        delivered = 0
        for i, sink in enumerate(self.sinks):
            try:
                sink(cue)
                delivered += 1
            except Exception as exc:  # one broken speaker must not silence the others
                self.failures[i] = self.failures.get(i, 0) + 1
                log.warning("cue sink %s failed on %r: %s", _name(sink), cue.text, exc)
        return delivered

    def close(self) -> None:
        for sink in self.sinks:
            close = getattr(sink, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:
                    log.warning("closing cue sink %s failed: %s", _name(sink), exc)


def _name(sink: object) -> str:
    return getattr(sink, "__name__", type(sink).__name__)


def default_sinks(config: CuesConfig | None = None, send_text: Callable[[str, str], object] | None = None) -> CueFanout:
    """Log + speech/tone (when `speech`) + ground-station text (when `gcs_text` and a sender is given)."""
    config = config or CuesConfig()
    sinks: list[Callable[[Cue], object]] = [LogSink()]
    if config.speech:
        sinks.append(SpeechSink(config))
    if config.gcs_text and send_text is not None:
        sinks.append(CallableSink(send_text))
    return CueFanout(sinks)

