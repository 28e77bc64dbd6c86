"""Cue sinks: where a cue goes once the policy releases it (split from safety/cues.py).

`LogSink`, `SpeechSink` (espeak-ng when installed, else a WAV tone pattern per level),
`CallableSink` (e.g. the link's `send_text`), and `CueFanout`, which delivers to several sinks and
survives one that raises. `safety.cues` re-exports every name here.
"""
from __future__ import annotations

import logging
import shutil
import subprocess
import tempfile
import wave
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from neo_flight.config import CuesConfig
from neo_flight.types import Cue

__all__ = ["LogSink", "SpeechSink", "CallableSink", "CueFanout", "default_sinks", "write_tone", "TONE_PATTERNS"]

log = logging.getLogger("safety.cues")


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

