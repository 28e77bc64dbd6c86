"""The renderer's z-buffer pieces: each body part's pixel rectangle and the ray/box slab test over it.

Per body, the camera rays' directions in the body frame (and their reciprocals) are computed once over the
rectangle covering all its parts, and the slab distances of all its parts along each body axis at once over
that rectangle; each part's test reads its own window of them: the same float operations on the same values
as computing them per part (so the same depth map, bit for bit), in a fraction of the numpy calls (the cost
of this code is the number of calls, not the pixels). Part rectangles are projected for all parts of a body
at once from the corners the renderer already moved into the camera frame.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from neo_flight.types import CameraIntrinsics

__all__ = ["NEAR", "project", "part_rects", "union_rect", "rects_overlap", "BodyRays", "cast_body"]

#: Near plane, m (points closer to the camera plane are clamped to it when projected).
NEAR = 0.05


def project(cam: np.ndarray, K: CameraIntrinsics) -> np.ndarray:
    """Pixel (u, v) of camera-frame points (..., 3), depth clamped at `NEAR`: u = fx x / z + cx, v = fy y / z + cy,
    both in one pass of each operation (the same products and sums as computing u and v apart)."""
    z = np.maximum(cam[..., 2:3], NEAR)
    uv = np.array([K.fx, K.fy]) * cam[..., :2]
    uv /= z
    uv += np.array([K.cx, K.cy])
    return uv


def part_rects(cam: np.ndarray, n_parts: int, Kd: CameraIntrinsics) -> list[tuple[int, int, int, int] | None]:
    """(c0, c1, r0, r1) depth-pixel rectangle of each part (8 camera-frame corners each, in order), None when
    the part is behind the camera or outside the depth map."""
    c = cam.reshape(n_parts, 8, 3)
    front = np.any(c[:, :, 2] > NEAR, axis=1).tolist()
    uv = project(c, Kd)
    (umin, vmin), (umax, vmax) = uv.min(axis=1).T.tolist(), uv.max(axis=1).T.tolist()
    out: list[tuple[int, int, int, int] | None] = []
    for i in range(n_parts):
        if not front[i]:
            out.append(None)
            continue
        c0, c1 = max(0, int(math.floor(umin[i]))), min(Kd.width, int(math.ceil(umax[i])))
        r0, r1 = max(0, int(math.floor(vmin[i]))), min(Kd.height, int(math.ceil(vmax[i])))
        out.append((c0, c1, r0, r1) if c1 > c0 and r1 > r0 else None)
    return out


def union_rect(a: tuple[int, int, int, int] | None, b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The (r0, r1, c0, c1) rectangle covering a (None: nothing) and b."""
    if a is None:
        return b
    return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))


def rects_overlap(a: tuple[int, int, int, int] | None, r0: int, r1: int, c0: int, c1: int) -> bool:
    return a is not None and r0 < a[1] and a[0] < r1 and c0 < a[3] and a[2] < c1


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


def _window(a: np.ndarray, i: int, rows: slice, cols: slice) -> np.ndarray:
    """Part i's window of a stacked (n, H or 1, W or 1) array: a length-1 axis (a row or a column kind) is kept."""
    return a[i, rows if a.shape[1] != 1 else slice(None), cols if a.shape[2] != 1 else slice(None)]


def cast_body(parts: Sequence[Any], body: Any, o: np.ndarray, rays: BodyRays,
              windows: Sequence[tuple[slice, slice]]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """Ray/box slab test of every part of one body, each over its window of `rays`: per part (hit mask, camera z
    of the hit as float32 with inf for a miss, vest hits or None).

    The per-axis slab distances of all parts are computed at once over the body's rectangle (a row or a column
    per part for a level camera), then each part takes its window of them: every value is the same float
    operation on the same operands as a per-part, per-window computation (products of one scalar with one
    ray component, minima and maxima in the same order), so the z-buffer is the same bit for bit, in a few
    numpy calls per body instead of some thirty per part.
    """
    n = len(parts)
    geo = np.array([p[:6] for p in parts], dtype=np.float64)  # a0 a1 b0 b1 h0 h1 per part
    tmin, tmax = [], []
    for k in range(3):
        inv = rays.inv[k][None]
        t1 = (geo[:, 2 * k] - o[k]).reshape(n, 1, 1) * inv
        t2 = (geo[:, 2 * k + 1] - o[k]).reshape(n, 1, 1) * inv
        tmin.append(np.minimum(t1, t2))
        tmax.append(np.maximum(t1, t2))
    near01 = np.maximum(tmin[0], tmin[1])  # max(max(tmin0, tmin1), tmin2): the order of the per-part test
    far01 = np.minimum(tmax[0], tmax[1])
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
    for i, (part, win) in enumerate(zip(parts, windows)):
        rows, cols = win
        tnear = np.maximum(_window(near01, i, rows, cols), _window(tmin[2], i, rows, cols))
        tfar = np.minimum(_window(far01, i, rows, cols), _window(tmax[2], i, rows, cols))
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        if tnear.shape != shape:  # every component a row (cannot happen: the vertical one is a column)
            tnear, tfar = np.broadcast_to(tnear, shape), np.broadcast_to(tfar, shape)
        hit = (tfar >= tnear) & (tnear > NEAR)
        if part[6]:
            # A wheel: a ring in the (a, h) plane of the part (tyre and rim, the spokes see-through).
            ca, ch = 0.5 * (part[0] + part[1]), 0.5 * (part[4] + part[5])
            r = 0.5 * min(part[1] - part[0], part[5] - part[4])
            pa = o[0] + tnear * rays.part(0, win)[0] - ca
            ph = o[2] + tnear * rays.part(2, win)[0] - ch
            rr = pa * pa + ph * ph
            # Entering through an end face (seen from ahead / behind) the tyre is a solid strip.
            t0w = _window(tmin[0], i, rows, cols)
            end_face = (t0w >= _window(tmin[1], i, rows, cols)) & (t0w >= _window(tmin[2], i, rows, cols))
            ring_ok = (rr <= r * r) & (rr >= (0.65 * r) ** 2)
            hit &= np.where(end_face, np.abs(ph) <= r, ring_ok)
        dz = np.where(hit, tnear, np.inf).astype(np.float32)
        vest_hit = None
        if part[8] and body.vest is not None:
            ph = o[2] + tnear * rays.part(2, win)[0]
            pb = o[1] + tnear * rays.part(1, win)[0]
            vest_hit = hit & (ph >= body.vest[0]) & (ph <= body.vest[1]) & (np.abs(pb) <= 0.5 * body.vest_width)
        out.append((hit, dz, vest_hit))
    return out
