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

Ground contact (`neo_flight/estimation/ground_contact.py`, method "ground"): the obstacle's box
bottom against the VIP's feet, sigma `GROUND_SIGMA_LOG` = 0.11. It is folded into the result above
by the same inverse-variance mean when it agrees with it within `GATE_SIGMA`, and ignored when it
does not (a bottom row hidden or raised). When it disagrees with Geometric the result is marked
`consistent=False`: the box's size does not fit its class where its bottom meets the ground, the
mark of a false positive, and Neo then reads the ground under the box too, so Neo agreeing with
Geometric within Neo's wide gate is no evidence. Replayed over 15 realistic flights (issue 14):
wrong cues 26 -> 13 with the ground estimate, against the same imminent recall.

Neo outvoted: when Neo disagrees with Geometric (so the nearer, Neo, would be returned) and also with the
ground contact, while Geometric and the ground contact agree with each other, the two independent estimates
(a class-height prior, a ground-plane ratio) outvote the one, and their inverse-variance mean is returned,
consistent. A real depth network reads a bystander at 7.6 m 35 % short for seconds (`adversarial` seed 4,
realistic: "imminent, 1.5 m" for a person 7.6 m from the VIP). Replayed over the 60 realistic flights of
2026-12-24 (6 scenarios x seeds 0-9): wrong cues 18 -> 16, every imminent and caution episode cued as before;
`adversarial` strict precision 0.885 -> 0.920.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Sequence

from neo_flight.estimation.choice import NEO_TRUSTED_MAX_M
from neo_flight.estimation.ground_contact import GROUND_SIGMA_LOG
from neo_flight.types import ObjectEstimate

__all__ = ["fuse_estimate", "fuse_per_detection", "neo_sigma_log", "neo_variance_m2", "NEO_SIGMA_LOG",
           "NEO_SIGMA_GROWTH", "GEO_SIGMA_LOG", "GATE_SIGMA"]

NEO_SIGMA_LOG = 0.25
NEO_SIGMA_GROWTH = 0.5
GEO_SIGMA_LOG = 0.15
GATE_SIGMA = 2.5


def neo_sigma_log(distance: float) -> float:
    """Neo's log-distance error at `distance` (module doc)."""
    if distance <= NEO_TRUSTED_MAX_M:
        return NEO_SIGMA_LOG
    return NEO_SIGMA_LOG + NEO_SIGMA_GROWTH * math.log(distance / NEO_TRUSTED_MAX_M)


def neo_variance_m2(distance: float) -> float:
    """Neo's error model as a distance variance, m^2: (`neo_sigma_log(d)` * d)^2. The VIP filter weighs Neo's
    VIP readings with it (neo_flight/pipeline_scene.py), as the fusion here weighs Neo's obstacle readings."""
    d = float(distance)
    return (neo_sigma_log(d) * d) ** 2


def fuse_estimate(estimates: Sequence[ObjectEstimate], preferred: str = "neo") -> ObjectEstimate | None:
    """One estimate for one detected object: Neo and Geometric fused (module doc), else the preferred;
    then the ground-contact estimate folded in where it agrees."""
    if not estimates:
        return None
    ground = next((e for e in estimates if e.method == "ground"), None)
    rest = [e for e in estimates if e.method != "ground"]
    if not rest:
        return dataclasses.replace(ground, consistent=None)
    base = _fuse_neo_geometric(rest, preferred)
    if ground is None or ground.distance <= 0 or base.distance <= 0:
        return base
    if base.truncated:
        return _truncated_with_ground(rest, ground)
    geo = next((e for e in rest if e.method == "geometric" and e.distance > 0), None)
    if geo is not None and abs(math.log(geo.distance / ground.distance)) > GATE_SIGMA * math.hypot(
            GEO_SIGMA_LOG, GROUND_SIGMA_LOG):
        # the box's size does not fit its class where its bottom meets the ground: a false positive
        # (Neo then reads the ground under it too, so Neo agreeing with Geometric is no evidence)
        nearer = base if base.distance <= ground.distance else ground
        return dataclasses.replace(nearer, consistent=False)
    if geo is not None and base.method == "neo" and base.consistent is False and _disagrees(base, ground):
        return _with_ground(geo, ground)  # Neo outvoted by two estimates that agree (module doc)
    return _with_ground(base, ground)


def _disagrees(neo: ObjectEstimate, ground: ObjectEstimate) -> bool:
    """Whether Neo and the ground contact disagree beyond `GATE_SIGMA` of their combined log-distance error."""
    return abs(math.log(neo.distance / ground.distance)) > GATE_SIGMA * math.hypot(
        neo_sigma_log(neo.distance), GROUND_SIGMA_LOG)


def _truncated_with_ground(rest: Sequence[ObjectEstimate], ground: ObjectEstimate) -> ObjectEstimate:
    """A box cut by the frame's side: its height may be whole but its width is not, and Neo's LT
    reads whatever part is in view. The ground contact of the visible part still holds (a box cut
    at the bottom gives none), so Neo and it are fused as above; Geometric stays an upper bound."""
    by_method = {e.method: e for e in rest}
    neo, geo = by_method.get("neo"), by_method.get("geometric")
    out = ground
    if neo is not None and neo.distance > 0:
        fused = _with_ground(neo, ground)
        out = fused if fused is not neo else (neo if neo.distance <= ground.distance else ground)
    if geo is not None and 0 < geo.distance < out.distance:
        out = geo
    return dataclasses.replace(out, consistent=True)


def _sigma_of(est: ObjectEstimate) -> float:
    """Log-distance error of an estimate that Neo/Geometric fusion returned."""
    if est.method == "neo":
        return neo_sigma_log(est.distance)
    if est.method == "geometric":
        return GEO_SIGMA_LOG
    if est.method == "fused":
        sn = neo_sigma_log(est.distance)
        return 1.0 / math.sqrt(1.0 / (sn * sn) + 1.0 / (GEO_SIGMA_LOG * GEO_SIGMA_LOG))
    return NEO_SIGMA_LOG


def _with_ground(base: ObjectEstimate, ground: ObjectEstimate) -> ObjectEstimate:
    """Inverse-variance mean in log distance of `base` and the ground-contact estimate when they agree
    within `GATE_SIGMA`; `base` unchanged otherwise (a bottom row hidden or not on the ground)."""
    sb, sg = _sigma_of(base), GROUND_SIGMA_LOG
    lb, lg = math.log(base.distance), math.log(ground.distance)
    if abs(lb - lg) > GATE_SIGMA * math.hypot(sb, sg):
        return base
    wb, wg = 1.0 / (sb * sb), 1.0 / (sg * sg)
    d = math.exp((wb * lb + wg * lg) / (wb + wg))
    k = d / base.distance
    pos = tuple(c * k for c in base.position)
    span = None if base.span_x is None else (base.span_x[0] * k, base.span_x[1] * k)
    return dataclasses.replace(base, method="fused", distance=d, position=pos, span_x=span,
                               consistent=True if base.consistent is None else base.consistent)


def _fuse_neo_geometric(estimates: Sequence[ObjectEstimate], preferred: str) -> ObjectEstimate:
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
