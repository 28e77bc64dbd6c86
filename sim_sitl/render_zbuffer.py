"""The renderer's z-buffer pieces: each body part's pixel rectangle and the ray/box slab test over it.

Per body, the camera rays' directions in the body frame (and their reciprocals) are computed once over the
rectangle covering all its parts, and each part's slab test reads its own slice of them: the same float
operations on the same values as computing them per part (so the same depth map, bit for bit), at half the
numpy calls. Part rectangles are projected for all parts of a body at once from the corners the renderer
already moved into the camera frame.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from neo_flight.types import CameraIntrinsics

__all__ = ["NEAR", "part_rects", "BodyRays", "cast_part"]

#: Near plane, m (points closer to the camera plane are clamped to it when projected).
NEAR = 0.05


def part_rects(cam: np.ndarray, n_parts: int, Kd: CameraIntrinsics) -> list[tuple[int, int, int, int] | None]:
    """(c0, c1, r0, r1) depth-pixel rectangle of each part (8 camera-frame corners each, in order), None when
    the part is behind the camera or outside the depth map."""
    c = cam.reshape(n_parts, 8, 3)
    front = np.any(c[:, :, 2] > NEAR, axis=1)
    z = np.maximum(c[:, :, 2], NEAR)
    u = Kd.fx * c[:, :, 0] / z + Kd.cx
    v = Kd.fy * c[:, :, 1] / z + Kd.cy
    umin, umax, vmin, vmax = u.min(axis=1).tolist(), u.max(axis=1).tolist(), v.min(axis=1).tolist(), v.max(axis=1).tolist()
    out: list[tuple[int, int, int, int] | None] = []
    for i in range(n_parts):
        if not front[i]:
            out.append(None)
            continue
        c0, c1 = max(0, int(math.floor(umin[i]))), min(Kd.width, int(math.ceil(umax[i])))
        r0, r1 = max(0, int(math.floor(vmin[i]))), min(Kd.height, int(math.ceil(vmax[i])))
        out.append((c0, c1, r0, r1) if c1 > c0 and r1 > r0 else None)
    return out


class BodyRays:
    """Ray directions in a body's frame over pixel rectangle `rect` = (r0, r1, c0, c1), and 1/direction.

    Direction component k is `M[k, 0] x + (M[k, 1] y + M[k, 2])`. Where `M[k, 1]` is exactly 0 (the body's
    horizontal axes seen by a level camera) it depends on the column only and is kept as one row; where
    `M[k, 0]` is exactly 0 (the vertical axis: the camera never rolls) on the row only, kept as one column.
    The values are the ones the full grid would hold (a product with an exact 0 adds nothing; only the sign
    of a zero direction could differ, and a zero direction is replaced by 1e-12 either way), and numpy's
    broadcasting combines them into the same per-pixel results at a fraction of the work.
    """

    def __init__(self, M: np.ndarray, xs: np.ndarray, ys: np.ndarray, rect: tuple[int, int, int, int]) -> None:
        r0, r1, c0, c1 = rect
        self.rect = rect
        self.shape = (r1 - r0, c1 - c0)
        self.d, self.inv, self.kind = [], [], []
        xr, yr = xs[c0:c1], ys[r0:r1]
        for k in range(3):
            if M[k, 1] == 0.0:
                d, kind = M[k, 0] * xr[None, :] + (M[k, 1] * yr[:1] + M[k, 2])[:, None], "row"
            elif M[k, 0] == 0.0:
                d, kind = (M[k, 1] * yr + M[k, 2])[:, None] + M[k, 0] * xr[:1][None, :], "col"
            else:
                d, kind = M[k, 0] * xr[None, :] + (M[k, 1] * yr + M[k, 2])[:, None], "full"
            d = np.where(np.abs(d) < 1e-12, 1e-12, d)
            self.d.append(d)
            self.inv.append(1.0 / d)
            self.kind.append(kind)

    def window(self, c0: int, c1: int, r0: int, r1: int) -> tuple[slice, slice]:
        return slice(r0 - self.rect[0], r1 - self.rect[0]), slice(c0 - self.rect[2], c1 - self.rect[2])

    def part(self, k: int, win: tuple[slice, slice]) -> tuple[np.ndarray, np.ndarray]:
        """(direction, 1/direction) of component k over a window (a row, a column or the full window)."""
        kind = self.kind[k]
        w = (slice(None), win[1]) if kind == "row" else (win[0], slice(None)) if kind == "col" else win
        return self.d[k][w], self.inv[k][w]


def cast_part(part: Sequence[Any], body: Any, o: np.ndarray, rays: BodyRays, win: tuple[slice, slice]):
    """Ray/box slab test of one part over its window of `rays`: camera z of the hit (inf = miss), vest hits."""
    lo = (part[0], part[2], part[4])
    hi = (part[1], part[3], part[5])
    tnear = tfar = None
    dirs, tmins = [], []
    for k in range(3):
        d, inv = rays.part(k, win)
        t1 = (lo[k] - o[k]) * inv
        t2 = (hi[k] - o[k]) * inv
        tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
        tmins.append(tmin)
        tnear = tmin if tnear is None else np.maximum(tnear, tmin)
        tfar = tmax if tfar is None else np.minimum(tfar, tmax)
        dirs.append(d)
    shape = (win[0].stop - win[0].start, win[1].stop - win[1].start)
    if tnear.shape != shape:  # every component a row (cannot happen: the vertical one is a column)
        tnear, tfar = np.broadcast_to(tnear, shape), np.broadcast_to(tfar, shape)
    hit = (tfar >= tnear) & (tnear > NEAR)
    if part[6]:
        # A wheel: a ring in the (a, h) plane of the part (tyre and rim, the spokes see-through).
        ca, ch = 0.5 * (part[0] + part[1]), 0.5 * (part[4] + part[5])
        r = 0.5 * min(part[1] - part[0], part[5] - part[4])
        pa = o[0] + tnear * dirs[0] - ca
        ph = o[2] + tnear * dirs[2] - ch
        rr = pa * pa + ph * ph
        # Entering through an end face (seen from ahead / behind) the tyre is a solid strip.
        end_face = (tmins[0] >= tmins[1]) & (tmins[0] >= tmins[2])
        ring_ok = (rr <= r * r) & (rr >= (0.65 * r) ** 2)
        hit &= np.where(end_face, np.abs(ph) <= r, ring_ok)
    dz = np.where(hit, tnear, np.inf).astype(np.float32)
    vest_hit = None
    if part[8] and body.vest is not None:
        ph = o[2] + tnear * dirs[2]
        pb = o[1] + tnear * dirs[1]
        vest_hit = hit & (ph >= body.vest[0]) & (ph <= body.vest[1]) & (np.abs(pb) <= 0.5 * body.vest_width)
    return dz, vest_hit
