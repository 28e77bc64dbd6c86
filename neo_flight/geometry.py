"""Pure geometry shared by config validation and the controllers: the FoV height band."""
from __future__ import annotations

import math
from typing import Any

from neo_flight.types import CameraIntrinsics

__all__ = [
    "offset_band",
    "default_follow_line",
    "follow_line",
    "follow_line_problems",
    "camera_intrinsics",
    "camera_vfov_rad",
    "PAPER_FLIGHT_HEIGHT_M",
]

#: The paper flies the drone 1.5 m above the ground.
PAPER_FLIGHT_HEIGHT_M = 1.5


def offset_band(
    d: float, vfov_rad: float, pitch_rad: float, vip_height_m: float, visible_fraction: float = 2.0 / 3.0
) -> tuple[float, float]:
    """Admissible h' (drone height minus VIP height) at horizontal distance d.

    The head must be in view and at least the upper `visible_fraction` of the VIP. With the camera pitched
    beta below the horizon (positive down) and half the vertical FoV theta = vfov/2, a point h below the
    camera at distance d is seen at atan(h / d) below the horizon, and is in view while
    beta - theta <= atan(h / d) <= beta + theta. The head is h' below the camera, the lowest point that must
    be seen (visible_fraction v of the VIP height H down from the head) h' + v H below it, so

        d tan(beta - theta) <= h' <= d tan(beta + theta) - v H

    lo > hi means no height works at this distance. Reference: the NeoARCADE paper's Eq. 1,
    tan(f / 2) = h' / d (head on the FoV's edge), is the head-visibility edge of this band, the left one for
    a level camera (beta = 0: |h'| = d tan theta); DESIGN.md "Control" states the band.
    """
    half = 0.5 * vfov_rad
    lo = d * math.tan(pitch_rad - half)
    hi = d * math.tan(pitch_rad + half) - visible_fraction * vip_height_m
    return lo, hi


def camera_intrinsics(camera: Any) -> CameraIntrinsics:
    """Intrinsics from a `CameraConfig` (explicit fx/fy win over the FoV)."""
    if camera.fx is not None:
        fy = camera.fy if camera.fy is not None else camera.fx
        cx = camera.cx if camera.cx is not None else 0.5 * camera.width
        cy = camera.cy if camera.cy is not None else 0.5 * camera.height
        return CameraIntrinsics(camera.width, camera.height, camera.fx, fy, cx, cy)
    return CameraIntrinsics.from_fov(camera.width, camera.height, camera.fov_deg, camera.fov_axis)


def camera_vfov_rad(camera: Any) -> float:
    return camera_intrinsics(camera).vfov_rad


def default_follow_line(follow: Any, vfov_rad: float, pitch_rad: float) -> tuple[float, float]:
    """(h_near, h_far) derived from the band: the paper's 1.5 m flight height where it lies
    inside the band at both ends, else each end's band midpoint."""
    h = PAPER_FLIGHT_HEIGHT_M - follow.vip_height_m
    ends = []
    for d in (follow.d_min, follow.d_max):
        lo, hi = offset_band(d, vfov_rad, pitch_rad, follow.vip_height_m, follow.visible_fraction)
        ends.append((lo, hi))
    if all(lo <= h <= hi for lo, hi in ends):
        return h, h
    return tuple(0.5 * (lo + hi) for lo, hi in ends)  # type: ignore[return-value]


def follow_line(follow: Any, vfov_rad: float, pitch_rad: float) -> tuple[float, float]:
    """(h_near, h_far): configured endpoints, or the defaults from the band."""
    dn, df = default_follow_line(follow, vfov_rad, pitch_rad)
    return (
        follow.h_near if follow.h_near is not None else dn,
        follow.h_far if follow.h_far is not None else df,
    )


def follow_line_problems(follow: Any, vfov_rad: float, pitch_rad: float, prefix: str = "follow") -> list[str]:
    """Why the follow line does not fit the camera's FoV band (empty when it fits).

    The band edges and the line are affine in d, so checking both ends covers the segment.
    """
    out = []
    h_near, h_far = follow_line(follow, vfov_rad, pitch_rad)
    for name, d, h in (("h_near", follow.d_min, h_near), ("h_far", follow.d_max, h_far)):
        lo, hi = offset_band(d, vfov_rad, pitch_rad, follow.vip_height_m, follow.visible_fraction)
        if lo > hi:
            out.append(
                f"{prefix}: no height keeps the VIP in view at d = {d} m "
                f"(band [{lo:.2f}, {hi:.2f}] m is empty for vfov {math.degrees(vfov_rad):.1f} deg)"
            )
        elif not lo <= h <= hi:
            out.append(
                f"{prefix}.{name}: h' = {h:.2f} m at d = {d} m lies outside the FoV band "
                f"[{lo:.2f}, {hi:.2f}] m (vfov {math.degrees(vfov_rad):.1f} deg, pitch "
                f"{math.degrees(pitch_rad):.1f} deg, VIP {follow.vip_height_m} m)"
            )
    return out
