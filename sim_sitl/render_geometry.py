"""Body geometry the renderer needs every frame, memoised: the parts' corners and the footprint / vest
corners in the world frame depend only on a body's pose, size and posture, and most bodies (parked
obstacles, a walking person's limbs between posture changes) keep those from frame to frame. A memoised
value is the one the renderer would compute (the same operations on the same inputs)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from sim_sitl.world import Body

__all__ = ["BodyGeometry"]

#: Entries kept per memo before it is cleared (a bending or sitting VIP makes new keys every frame).
_MAX_ENTRIES = 512


def _body_axes(body: Body) -> np.ndarray:
    """Rows: the body's a (heading), b (right) and h (up) axes in world NED."""
    c, s = math.cos(body.yaw), math.sin(body.yaw)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, -1.0]])


def _corners(part: Sequence[float]) -> np.ndarray:
    a0, a1, b0, b1, h0, h1 = part[:6]
    return np.array([[a, b, h] for a in (a0, a1) for b in (b0, b1) for h in (h0, h1)], dtype=float)


class BodyGeometry:
    """Memoised world-frame corners of bodies (one per renderer)."""

    def __init__(self) -> None:
        self._corner_cache: dict = {}
        self._foot_cache: dict = {}

    def world_corners(self, body: Body, parts: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(axes, centre, world NED corners of every part) of a body, memoised on its pose and parts: parked
        obstacles and a walking person's unchanged limbs are not rebuilt every frame."""
        key = (body.center[0], body.center[1], body.yaw, tuple(tuple(p[:6]) for p in parts))
        hit = self._corner_cache.get(key)
        if hit is None:
            axes = _body_axes(body)
            C = np.array([body.center[0], body.center[1], 0.0])
            all_c = np.concatenate([_corners(p) for p in parts])
            hit = (axes, C, C + all_c @ axes)
            if len(self._corner_cache) >= _MAX_ENTRIES:
                self._corner_cache.clear()
            self._corner_cache[key] = hit
        return hit

    def footprint_and_vest(self, body: Body, axes: np.ndarray, C: np.ndarray) -> tuple:
        """World footprint corners (north, east) and world vest corners (None without a vest), memoised on
        the body's pose and size like `world_corners`."""
        key = (body.center[0], body.center[1], body.yaw, body.length, body.width, body.vest, body.vest_width)
        hit = self._foot_cache.get(key)
        if hit is None:
            L, W = body.length, body.width
            foot = np.array([[a, b] for a in (-L / 2, L / 2) for b in (-W / 2, W / 2)])
            vest_w = None
            if body.vest is not None:
                vpart = (-0.5 * L, 0.5 * L, -0.5 * body.vest_width, 0.5 * body.vest_width, body.vest[0], body.vest[1])
                vest_w = C + _corners(vpart) @ axes
            hit = (C[:2] + foot @ axes[:2, :2], vest_w)
            if len(self._foot_cache) >= _MAX_ENTRIES:
                self._foot_cache.clear()
            self._foot_cache[key] = hit
        return hit
