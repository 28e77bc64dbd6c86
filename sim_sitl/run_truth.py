"""The simulator's records: per-frame truth for the flight log (true VIP distance, heights, object boxes
and distances) and the run's extra metrics.

`SimRunner` mixes this in; it reads the runner's world state, drone pose, mission, vehicle and link.
Everything here only observes: nothing it computes feeds back into the flight.
"""
from __future__ import annotations

import math
from typing import Any

from neo_flight.types import Frame
from sim_sitl.metrics import min_setpoint_rate, recalibration_effect
from sim_sitl.render import RenderResult
from sim_sitl.strict_cues import footprint_distance
from sim_sitl.world import WorldState

__all__ = ["TruthRecorder", "DRONE_RADIUS_M"]

#: The drone's propeller radius for collision checks, m.
DRONE_RADIUS_M = 0.15


class TruthRecorder:
    """The per-frame `truth` record and the extra metrics of a simulated flight (a mixin of `SimRunner`)."""

    def _truth(self, frame: Frame) -> dict:
        render: RenderResult | None = frame.meta.get("truth") if frame.meta else None
        ws = self._world_state
        if render is None or ws is None:
            return {}
        pos, yaw = self._drone_pose()
        vip = ws.vip
        alt = -pos[2]
        gt_vip = render.vip()
        d_range = math.hypot(vip.position[0] - pos[0], vip.position[1] - pos[1]) - 0.5 * vip.body.length
        mission = self.mission
        spec_h = self.scenario.world.vip.height_m
        h_target = h_band = None
        if mission is not None:
            try:
                h_target = mission.controller.target_offset(d_range)
                h_band = list(mission.controller.band(d_range))
            except Exception:  # an empty band very close: no target to compare against
                h_target = None
        objects = []
        vip_xz = _ground_point(gt_vip) if gt_vip is not None else None
        bodies = {b.object_id: b for b in ws.bodies()}
        for o in render.objects:
            if o.is_vip:
                continue
            rec = {"id": o.object_id, "class": o.class_name, "box": o.box.as_tuple() if o.box else None,
                   "distance_cam": o.distance, "is_vip": False, "truncated": o.truncated}
            if o.object_id in bodies:  # issue 14: the strict scorer's true hazard distance
                rec["footprint_distance_to_vip"] = footprint_distance(vip.position, bodies[o.object_id])
            if vip_xz is not None:
                ox, oz = _ground_point(o)
                rec["distance_to_vip"] = math.hypot(ox - vip_xz[0], oz - vip_xz[1])
                rec["ahead"] = oz - vip_xz[1]
                rec["lateral"] = ox - vip_xz[0]
            else:
                rec["distance_to_vip"] = math.inf
                rec["ahead"] = -1.0
            objects.append(rec)
        truth = {
            "vip_distance": d_range,
            "vip_distance_cam": gt_vip.distance if gt_vip is not None and gt_vip.box is not None else None,
            "vip_visible": bool(gt_vip is not None and gt_vip.box is not None),
            "vip_box": gt_vip.box.as_tuple() if gt_vip is not None and gt_vip.box is not None else None,
            "h_offset": alt - spec_h,
            "h_target": h_target,
            "h_band": h_band,
            "drone": [pos[0], pos[1], pos[2], yaw],
            "vip": [vip.position[0], vip.position[1]],
            "airborne": alt > 0.2,
            "objects": objects,
            "setpoints": self._setpoints_received(),
            "collision": self._collision(pos, ws),
            "scene": render.scene,
            "scenario_t": self._scenario_t(),
        }
        if frame.index == 0 or frame.index % 300 == 0:
            truth["world_objects"] = [{"id": o.object_id, "class": o.body.class_name,
                                       "position": [o.position[0], o.position[1]]} for o in ws.obstacles]
        return truth

    def _setpoints_received(self) -> int | None:
        """Velocity setpoints the vehicle has received (MAVLink targets or Tello rc commands)."""
        stats = getattr(self.vehicle, "stats", None)
        if isinstance(stats, dict):
            return stats.get("rc")
        if stats is None:  # an external autopilot: count what the link sent
            return getattr(getattr(self.link, "stats", None), "setpoints_sent", None)
        return getattr(stats, "setpoints", None)

    @staticmethod
    def _collision(pos: tuple[float, float, float], ws: WorldState) -> bool:
        alt = -pos[2]
        for b in ws.bodies():
            if alt > b.height + DRONE_RADIUS_M:
                continue
            c, s = math.cos(b.yaw), math.sin(b.yaw)
            dn, de = pos[0] - b.center[0], pos[1] - b.center[1]
            along, across = c * dn + s * de, -s * dn + c * de
            if abs(along) <= 0.5 * b.length + DRONE_RADIUS_M and abs(across) <= 0.5 * b.width + DRONE_RADIUS_M:
                return True
        return False

    # ------------------------------------------------------------------ the run's extra metrics
    def _extra(self, records: list[dict]) -> dict:
        frames = [r for r in records if r.get("type") == "frame"]
        recal = sum(1 for r in frames if r.get("recalibrated"))
        t_follow = next((r["t"] for r in frames if r.get("state") == "follow"), None)
        return {
            "recalibrations": recal,
            "frames": len(frames),
            "acquired_at_s": t_follow,
            "vehicle": self.opts.vehicle,
            "perception": self.opts.perception,
            "mission_errors": dict(self.mission.errors) if self.mission else {},
            "setpoint_rate_min_hz": min_setpoint_rate(frames),
            **self._recalibration_block(records),
            **({"autopilot_clock": self.external.clock_report()} if self.external is not None else {}),
        }

    def _recalibration_block(self, records: list[dict]) -> dict:
        """Neo before/after its refit, for scenarios whose lighting changes."""
        changes = [k for k in self.scenario.world.lighting if k.t_s > 0]
        if not changes:
            return {}
        first = min(changes, key=lambda k: k.t_s)
        return {"recalibration": recalibration_effect(records, first.t_s, first.t_s + first.transition_s)}


def _ground_point(o: Any) -> tuple[float, float]:
    """(x right, z forward) of an object's nearest surface on the ground, camera frame (as the
    estimators place it: along the box-centre bearing at the nearest-surface distance)."""
    if abs(o.bearing) < 1.2:
        return (o.distance * math.tan(o.bearing), o.distance)
    return (o.position_cam[0], o.distance)  # far off-axis or behind: the body centre's lateral offset
