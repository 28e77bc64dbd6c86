"""sim_sitl: the simulator — world, renderer, simulated perception, scenarios (and vehicles, runner).

Exports of the world/renderer/perception/scenario part (import the submodules for the rest):
`World`, `WorldState`, `Scenario`, `load_scenario`, `list_scenarios`, `Renderer`, `RenderResult`,
`GroundTruthObject`, `DronePose`, `SimDetector`, `SimDepthModel`.
"""
from sim_sitl.render import DronePose, GroundTruthObject, Renderer, RenderResult
from sim_sitl.scenario import Fault, Scenario, list_scenarios, load_scenario
from sim_sitl.sim_perception import DepthParams, DetectorParams, PerceptionParams, SimDepthModel, SimDetector
from sim_sitl.world import World, WorldSpec, WorldState

__all__ = [
    "World",
    "WorldSpec",
    "WorldState",
    "Scenario",
    "Fault",
    "load_scenario",
    "list_scenarios",
    "Renderer",
    "RenderResult",
    "GroundTruthObject",
    "DronePose",
    "SimDetector",
    "SimDepthModel",
    "DetectorParams",
    "DepthParams",
    "PerceptionParams",
]
