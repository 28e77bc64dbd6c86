"""Neo/Geometric fusion for obstacles, each estimator with its own error model (issue 14).

Both estimators give a forward distance to the same box. Their errors are roughly multiplicative,
so they are compared and combined in log distance:

- Neo (the depth network's score through the calibrated line): sigma `NEO_SIGMA_LOG` inside its
  trusted range (`NEO_TRUSTED_MAX_M`, the 2-4 m calibration range and a margin), growing with
  log distance beyond it by `NEO_SIGMA_GROWTH` (the affine-ambiguous inverse depth bends the score
  at range). `NEO_SIGMA_LOG` = 0.25 is PyDNet's relative error against LiDAR on real KITTI frames
  (abs_rel 0.27, `sim_sitl/realistic/fit_pydnet.py`); the paper's Neo errors at 2-4 m are smaller.
- Geometric (pinhole with a class-height prior): sigma `GEO_SIGMA_LOG` = 0.15, the spread of real
  heights around the prior (adults 1.5-1.9 m around 1.65, cars 1.4-1.8 around 1.70). A box cut by
  the frame edge under-states the height, so its Geometric distance is only an upper bound.

`fuse_estimate`: untruncated, the two agree when |log N - log G| <= `GATE_SIGMA` combined sigmas;
then the inverse-variance mean in log distance is returned. When they disagree, the nearer is
returned (errs on the side of a warning) and marked `consistent=False`: the hazard zones do not
confirm a track on such frames (a false positive - a box with nothing of its size behind it - is
the usual cause: Neo reads the ground under a small box that Geometric places far away).
Truncated: Neo, capped by the Geometric bound.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Sequence

from neo_flight.estimation.choice import NEO_TRUSTED_MAX_M
from neo_flight.types import ObjectEstimate

__all__ = ["fuse_estimate", "fuse_per_detection", "neo_sigma_log", "NEO_SIGMA_LOG", "NEO_SIGMA_GROWTH",
           "GEO_SIGMA_LOG", "GATE_SIGMA"]

NEO_SIGMA_LOG = 0.25
NEO_SIGMA_GROWTH = 0.5
GEO_SIGMA_LOG = 0.15
GATE_SIGMA = 2.5


def neo_sigma_log(distance: float) -> float:
    """Neo's log-distance error at `distance` (module doc)."""
    if distance <= NEO_TRUSTED_MAX_M:
        return NEO_SIGMA_LOG
    return NEO_SIGMA_LOG + NEO_SIGMA_GROWTH * math.log(distance / NEO_TRUSTED_MAX_M)


def fuse_estimate(estimates: Sequence[ObjectEstimate], preferred: str = "neo") -> ObjectEstimate | None:
    """One estimate for one detected object: Neo and Geometric fused (module doc), else the preferred."""
    if not estimates:
        return None
    by_method = {e.method: e for e in estimates}
    neo, geo = by_method.get("neo"), by_method.get("geometric")
    if neo is None or geo is None or neo.distance <= 0 or geo.distance <= 0:
        return by_method.get(preferred) or estimates[0]
    if neo.truncated or geo.truncated:
        if neo.distance <= geo.distance:
            return dataclasses.replace(neo, consistent=True)
        return dataclasses.replace(geo, consistent=True)
    ln, lg = math.log(neo.distance), math.log(geo.distance)
    sn, sg = neo_sigma_log(neo.distance), GEO_SIGMA_LOG
    if abs(ln - lg) > GATE_SIGMA * math.hypot(sn, sg):
        nearer = neo if neo.distance <= geo.distance else geo
        return dataclasses.replace(nearer, consistent=False)
    wn, wg = 1.0 / (sn * sn), 1.0 / (sg * sg)
    d = math.exp((wn * ln + wg * lg) / (wn + wg))
    base = neo if wn >= wg else geo
    k = d / base.distance
    pos = tuple(c * k for c in base.position)
    span = None if base.span_x is None else (base.span_x[0] * k, base.span_x[1] * k)
    return dataclasses.replace(base, method="fused", distance=d, position=pos, span_x=span, consistent=True)


def fuse_per_detection(estimates: Iterable[ObjectEstimate], preferred: str = "neo") -> list[ObjectEstimate]:
    """`fuse_estimate` for every detection in a scene (estimates grouped by their detection)."""
    groups: dict[int, list[ObjectEstimate]] = {}
    for e in estimates:
        groups.setdefault(id(e.detection), []).append(e)
    out = []
    for group in groups.values():
        fused = fuse_estimate(group, preferred)
        if fused is not None:
            out.append(fused)
    return out
