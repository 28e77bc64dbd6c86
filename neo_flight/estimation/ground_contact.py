"""Ground-contact distance of an obstacle, measured against the VIP's feet (issue 14).

An object standing on the ground touches it at its box's bottom row. For a camera at height h
above flat ground, pitched down by beta, a ground point seen at row v lies at forward depth
z = h / tan(beta + atan((v - cy) / fy)) (the monocular range cue of Stein, Mano and Shashua,
"Vision-based ACC with a single camera", IV 2003). The VIP stands on the same ground at a distance
the vest-based estimators know well (Regression and Geometric: 3-4 % error, safety.zone_reference),
so h need not come from telemetry: the ratio of the two rows' tangents places the obstacle,

    z_o = z_vip * tan(a_vip) / tan(a_o),    a = beta + atan((v_bottom - cy) / fy).

No class-height prior enters, and an error in the assumed pitch shifts both angles alike, so it
cancels for obstacles near the VIP's own depth (the ones a hazard is about).

A vehicle touches the ground at its tyres, set back from its bumper (the surface a person walks
into, and the nearest surface the other estimators read) by its overhang: passenger cars' front and
rear overhangs are typically 0.8-1.0 m, so `VEHICLE_OVERHANG_M` (the low end) is taken off a
vehicle's ground-contact distance (seen end-on; side-on this reads near, the side a warning errs on).

While the VIP bends or sits (the reference check's foreshortening), the ratio scales from the vest-width
source instead of the height-based ones: the feet stay on the ground, and the width is right where the heights
read far (`feet_references`). Without it no obstacle had a ground contact through a sit, and a parked car
6.4 m from a seated VIP, read 50 % short by Neo against Geometric's 11 m, was cued "imminent, one metre"
(`adversarial` seed 28, realistic); over seeds 0-29, wrong cues 16 -> 11, caution episodes cued 58 -> 60 of 60.

Not used when either bottom row touches the frame edge (cut off: not the ground contact), when a
row lies near the horizon (the tangent goes to zero and the range blows up), or when the VIP has
no person box (the vest's bottom is not the feet).
"""
from __future__ import annotations

import math
from typing import Sequence

from neo_flight.types import Box, CameraIntrinsics, Detection, ObjectEstimate

__all__ = ["feet_references", "ground_contact_distance", "ground_contact_estimates", "vip_feet_distance", "GROUND_SIGMA_LOG",
           "MIN_DEPRESSION_RAD", "VEHICLE_OVERHANG_M", "VEHICLE_CLASSES"]

#: Log-distance error of the ratio estimate: a few pixels of box-bottom jitter on each of the two
#: boxes at the 60-200 px below the horizon the bottoms sit at 2-8 m, plus the VIP reference's own
#: 3-4 %. Measured on the realistic profile: standard deviation 0.11 against the true range.
GROUND_SIGMA_LOG = 0.11
#: A bottom row must lie at least this far below the horizon, rad (~3 deg: 35 px at fy 680).
MIN_DEPRESSION_RAD = 0.05
#: Distance from a vehicle's tyre contact to its bumper, m (module doc).
VEHICLE_OVERHANG_M = 0.8
#: Detector classes that are vehicles (tyres set back from the body).
VEHICLE_CLASSES = ("car", "truck", "bus")
#: VIP estimators whose distances come from the vest (known size): the reference for the ratio.
_VEST_METHODS = ("regression", "geometric", "vest_width")
#: The height-based ones: a bend or a sit makes them read far; the vest's width does not (estimation/vest_width.py).
_HEIGHT_METHODS = ("regression", "geometric")


def _depression(row: float, intr: CameraIntrinsics, pitch_rad: float) -> float:
    return pitch_rad + math.atan((row - intr.cy) / intr.fy)


def feet_references(vip_estimates: Sequence[ObjectEstimate], *,
                    heights_may_read_far: bool) -> tuple[ObjectEstimate, ...]:
    """The VIP estimates the ratio scales from: the height-based ones (Regression, Geometric), unless the frame's
    vest box may make them read far (a bend, a sit, a cut box), then the vest width's, which such a posture does
    not fool (a turn, which fools the width, leaves the heights in use)."""
    if not heights_may_read_far:
        return tuple(e for e in vip_estimates if e.method in _HEIGHT_METHODS)
    return tuple(e for e in vip_estimates if e.method not in _HEIGHT_METHODS and e.method in _VEST_METHODS)


def vip_feet_distance(vip_estimates: Sequence[ObjectEstimate]) -> float | None:
    """The VIP's distance for the ratio: the mean of the untruncated vest-based estimates, or None."""
    ds = [e.distance for e in vip_estimates if e.method in _VEST_METHODS and not e.truncated
          and math.isfinite(e.distance) and e.distance > 0.0]
    return sum(ds) / len(ds) if ds else None


def ground_contact_distance(box: Box, vip_person_box: Box, vip_distance: float, intr: CameraIntrinsics,
                            pitch_rad: float = 0.0, class_name: str = "") -> float | None:
    """Forward depth of the ground point under `box` (module doc), or None where it does not apply."""
    if not (math.isfinite(vip_distance) and vip_distance > 0.0):
        return None
    edge = intr.height - 2.0
    if box.y2 >= edge or vip_person_box.y2 >= edge:
        return None
    a_vip = _depression(vip_person_box.y2, intr, pitch_rad)
    a_obj = _depression(box.y2, intr, pitch_rad)
    if a_vip < MIN_DEPRESSION_RAD or a_obj < MIN_DEPRESSION_RAD or a_vip >= 1.5 or a_obj >= 1.5:
        return None
    z = vip_distance * math.tan(a_vip) / math.tan(a_obj)
    if class_name.lower() in VEHICLE_CLASSES:
        z = max(0.5 * z, z - VEHICLE_OVERHANG_M)
    return z


def ground_contact_estimates(obstacles: Sequence[ObjectEstimate], vip_person_box: Box | None,
                             vip_estimates: Sequence[ObjectEstimate], intr: CameraIntrinsics,
                             pitch_rad: float = 0.0, *, make=None) -> list[ObjectEstimate]:
    """One "ground" estimate per detected obstacle where the ratio applies; `make(det, method, z)`
    builds the estimate (the pipeline's own `object_estimate`, so positions are placed alike)."""
    if vip_person_box is None or make is None:
        return []
    z_vip = vip_feet_distance(vip_estimates)
    if z_vip is None:
        return []
    out: list[ObjectEstimate] = []
    seen: set[int] = set()
    for est in obstacles:
        det: Detection = est.detection
        if id(det) in seen:
            continue
        seen.add(id(det))
        z = ground_contact_distance(det.box, vip_person_box, z_vip, intr, pitch_rad, det.class_name)
        if z is not None:
            out.append(make(det, "ground", z))
    return out
