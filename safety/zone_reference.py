"""Where the VIP stands, for the hazard zones (issue 14): the point every obstacle is measured from.

The zones measure an obstacle's distance to the VIP, so the VIP's own position error goes straight
into every hazard distance. The VIP has three estimators (paper §3): Regression and Geometric read
the vest box, whose real size is known; Neo reads the depth network under the person box, whose
scale error is shared with nothing the VIP wears. Measured on the realistic profile (seeds 0-2 of
`default` and `obstacles`, ~6,500 following frames, against the true range): Regression -3.3 %
median, 3.3 % median absolute deviation; Geometric +2.2 %, 4.1 %; Neo -4.7 %, 8.8 %; the mean of
Regression and Geometric -0.7 %, 3.2 %. So the reference is the vest-based pair's mean (one of them
when only one is there), and Neo only when neither is.

The estimators measure the nearest surface the camera sees: the VIP's back. Hazard distances run
from the VIP's body (the strict scorer and a person both mean the body, not its rear surface), so
the reference is moved forward by half an adult's chest depth along the line of sight.
"""
from __future__ import annotations

import math
from typing import Sequence

from neo_flight.types import ObjectEstimate

__all__ = ["vest_reference_reliable", "vip_reference", "VIP_HALF_DEPTH_M", "VEST_METHODS"]

#: Half an adult's chest depth, m (ANSUR II chest depth: about 0.24-0.26 m for adults).
VIP_HALF_DEPTH_M = 0.125
#: VIP estimators that read the vest, whose true size is known (most credible first).
VEST_METHODS = ("regression", "geometric")


def _ground(est: ObjectEstimate) -> tuple[float, float] | None:
    x, _, z = est.position
    if not (math.isfinite(x) and math.isfinite(z)) or z <= 0.0:
        return None
    return float(x), float(z)


def vest_reference_reliable(heights_may_read_far: bool | None, reference_reliable: bool = True) -> bool:
    """Whether the vest-based estimates place the VIP (`vip_reference`'s `reliable`): the reference check passed
    and the frame's vest box may not make the height sources read far. The second catches a sit after the
    reference check rebased on it (`pipeline_identity.REBASE_S`): the check passes the seated boxes again while
    the vest is still foreshortened, and the heights placed a seated VIP 1.4 m too far, next to a parked car
    then cued "imminent" (`adversarial` seed 9, realistic). A turn fails the check and keeps Neo and the width
    (side-on, the VIP's own person box can lose its vest and pass for a bystander; placed by the heights, it was
    cued "person ahead, very close" on `turns`). None (an older log): the reference check's verdict alone."""
    return bool(reference_reliable) and not heights_may_read_far


def vip_reference(estimates: ObjectEstimate | Sequence[ObjectEstimate] | None,
                  half_depth_m: float = VIP_HALF_DEPTH_M, reliable: bool = True) -> tuple[float, float] | None:
    """(x, z) of the VIP's body centre on the camera's ground plane, or None (module doc).

    A single estimate is taken as it is (plus the half depth); a sequence (a scene's
    `vip_estimates`) is reduced to the vest-based estimators' mean, else whatever finite one is left.
    `reliable=False` (the VIP bends or sits: the vest box's shape no longer gives its distance,
    paper §5.6) puts Neo, which reads the person's depth whatever the posture, first.
    """
    if estimates is None:
        return None
    ests = [estimates] if isinstance(estimates, ObjectEstimate) else list(estimates)
    # a vest cut by the frame edge looks smaller, so its size-based distances read too far
    points = {e.method: p for e in ests if (p := _ground(e)) is not None
              and not (e.truncated and e.method in VEST_METHODS)}
    if not points:
        return None
    vest = [points[m] for m in VEST_METHODS if m in points]
    others = [p for m, p in points.items() if m not in VEST_METHODS]
    chosen = (vest or others) if reliable else (others or vest)
    x = sum(p[0] for p in chosen) / len(chosen)
    z = sum(p[1] for p in chosen) / len(chosen)
    if half_depth_m > 0.0:
        # along the line of sight: the body lies behind the surface the camera sees
        k = 1.0 + half_depth_m / math.hypot(x, z)
        x, z = x * k, z * k
    return x, z
