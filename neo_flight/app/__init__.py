"""The composition root: the follow mission loop, the wiring that builds its parts, the CLI and its
commands. Only this subpackage (and the simulator's runner through it) imports everything."""
from neo_flight.app.mission import FollowMission, MissionSummary, StepResult
from neo_flight.app.wiring import make_cue_sinks, make_link, make_perception

__all__ = ["FollowMission", "MissionSummary", "StepResult", "make_cue_sinks", "make_link", "make_perception"]
