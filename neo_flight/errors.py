"""NeoFlight's exception types. Messages tell the operator what to do."""
from __future__ import annotations


class NeoFlightError(Exception):
    """Base of every error NeoFlight raises on purpose."""


class InvalidInputError(NeoFlightError, ValueError):
    """A value entering the system at a boundary is malformed (NaN, empty box, wrong shape)."""


class ConfigError(NeoFlightError):
    """A configuration file or value is invalid; `problems` lists every problem found."""

    def __init__(self, problems: list[str] | str, source: str | None = None) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.source = source
        head = f"invalid configuration{f' in {source}' if source else ''}"
        super().__init__(head + ":\n  - " + "\n  - ".join(self.problems))


class EstimationError(NeoFlightError, ValueError):
    """A distance cannot be estimated from this input (empty region, unknown class)."""


class CalibrationError(NeoFlightError):
    """Calibration data cannot produce coefficients (too few distinct distances, no valid pair)."""


class ModelError(NeoFlightError):
    """A model file is missing, unreadable, or not of the expected layout."""


class PerceptionError(NeoFlightError):
    """Perception failed on a frame."""


class LinkError(NeoFlightError):
    """A flight link failed. Subclasses say how."""


class LinkTimeout(LinkError):
    """The vehicle did not answer in time."""


class CommandRejected(LinkError):
    """The vehicle refused a command; `result` holds its result code."""

    def __init__(self, message: str, result: int | None = None) -> None:
        self.result = result
        super().__init__(message)


class NotConnected(LinkError):
    """The link is not connected (call connect() first, or the link was closed)."""


class LinkLost(LinkError):
    """The connection to the vehicle dropped; the link is reconnecting (watch telemetry().link_ok)."""


class CameraError(NeoFlightError):
    """A camera source cannot be opened or read."""


class ScenarioError(NeoFlightError):
    """A simulator scenario file is invalid."""
