"""The composition root: the follow mission loop, the wiring that builds its parts, the CLI and its
commands. Only this subpackage (and the simulator's runner through it) imports everything."""
from neo_flight.app.mission import FollowMission, MissionSummary, StepResult
from neo_flight.app.wiring import (
    CONFIGURED, make_camera, make_cue_sinks, make_depth_model, make_detector, make_link, make_mission, make_perception,
    make_reid, make_stop_input, make_vest_detector, make_vip_detector,
)

__all__ = ["FollowMission", "MissionSummary", "StepResult", "CONFIGURED", "make_camera", "make_cue_sinks",
           "make_depth_model", "make_detector", "make_link", "make_mission", "make_perception", "make_reid",
           "make_stop_input", "make_vest_detector", "make_vip_detector"]
