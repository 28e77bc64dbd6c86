"""safety: obstacle zones around the VIP, cues to the VIP, the stop input, and the flight supervisor.

Imports only `neo_flight.types`/`errors`/`config`, numpy and the standard library; sinks
that need a link or a speaker are callables handed in by the app.
"""
from safety.cues import (
    CallableSink, CueFanout, CuePolicy, LogSink, SpeechSink, default_sinks, distance_words, phrase, state_phrase,
)
from safety.stop import KeyStopWatcher, StopFlag, StopInput, StopRequest, UdpStopListener, send_stop
from safety.supervisor import ACTIONS, STATES, Decision, StateTransition, Supervisor
from safety.zones import HazardZones, Transition, ZoneUpdate, classify

__all__ = [
    "HazardZones", "ZoneUpdate", "Transition", "classify",
    "CuePolicy", "phrase", "distance_words", "state_phrase",
    "LogSink", "SpeechSink", "CallableSink", "CueFanout", "default_sinks",
    "StopFlag", "StopRequest", "StopInput", "UdpStopListener", "KeyStopWatcher", "send_stop",
    "Supervisor", "Decision", "StateTransition", "STATES", "ACTIONS",
]
