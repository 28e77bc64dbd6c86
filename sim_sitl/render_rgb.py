"""The renderer's RGB frame (`Renderer.render(..., rgb=True)`): ground and backdrop textures, then the bodies.

Ground and backdrop are shaded at a quarter of the frame size and upscaled (smooth textures; this is the RGB
frame's cost); bodies and the vest are painted at full size, far to near (painter's algorithm), each body's
parts far to near.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from sim_sitl.render import VEST_BGR, DronePose, body_parts
from sim_sitl.render_geometry import _body_axes, _corners
from sim_sitl.render_zbuffer import NEAR as _NEAR
from sim_sitl.world import WorldState

if TYPE_CHECKING:
    from sim_sitl.render import Renderer

__all__ = ["paint_rgb"]


def paint_rgb(r: "Renderer", pose: DronePose, ws: WorldState, R: np.ndarray, P: np.ndarray, objects, bodies) -> np.ndarray:
    """The BGR frame of `Renderer.render(rgb=True)`: textured ground and backdrop at a quarter size, upscaled,
    then the bodies' parts painted far to near with OpenCV polygons."""
    K, Kh = r.intrinsics, r._half
    light = ws.lighting
    row_depth, row_ground, ground_t = r._rows(Kh, pose, light.backdrop_m, r.max_depth_m)
    xs = (np.arange(Kh.width, dtype=np.float32) + 0.5 - Kh.cx) / Kh.fx
    ys = ((np.arange(Kh.height, dtype=np.float32) + 0.5 - Kh.cy) / Kh.fy)
    img = np.empty((Kh.height, Kh.width, 3), dtype=np.float32)
    g_rows = np.flatnonzero(row_ground)
    b_rows = np.flatnonzero(~row_ground)
    if b_rows.size:
        tex = r._backdrop_tex[b_rows]
        amp = 0.5 * light.texture_contrast * 2.0
        shade = (1.0 - amp + 2 * amp * tex)[..., None]
        img[b_rows] = shade * np.asarray(light.backdrop_bgr, dtype=np.float32)
        # The sky above the backdrop's top edge (4 m tall background).
        alt = -float(P[2])
        top_angle = math.atan2(4.0 - alt, light.backdrop_m)
        sky = np.flatnonzero(np.arctan(ys) + pose.camera_pitch < -top_angle)
        sky = np.intersect1d(sky, b_rows)
        img[sky] = np.asarray(light.sky_bgr, dtype=np.float32)
    if g_rows.size:
        t = ground_t[g_rows].astype(np.float32)[:, None]
        yy = ys[g_rows][:, None]
        dn = R[0, 0] * xs[None, :] + (R[1, 0] * yy + R[2, 0])
        de = R[0, 1] * xs[None, :] + (R[1, 1] * yy + R[2, 1])
        n = P[0] + t * dn
        e = P[1] + t * de
        tile = 0.6
        checker = (np.floor(n / tile) + np.floor(e / tile)) % 2.0
        fade = np.exp(-t / 30.0)  # distant texture washes out
        shade = 1.0 + light.texture_contrast * (2.0 * checker - 1.0) * fade
        img[g_rows] = shade[..., None] * np.asarray(light.ground_bgr, dtype=np.float32)
    small = np.clip(img, 0, 255).astype(np.uint8)
    out = cv2.resize(small, (K.width, K.height), interpolation=cv2.INTER_LINEAR)
    # Bodies far to near (painter's algorithm), each body's parts far to near.
    order = sorted(range(len(bodies)), key=lambda i: -objects[i].center_distance)
    for i in order:
        body = bodies[i]
        if objects[i].full_box is None or objects[i].full_box.clipped(K.width, K.height) is None:
            continue
        axes = _body_axes(body)
        C = np.array([body.center[0], body.center[1], 0.0])
        drawn = []
        for part in body_parts(body):
            cam = (C + _corners(part) @ axes - P) @ R.T
            if np.any(cam[:, 2] <= _NEAR):
                continue
            drawn.append((float(cam[:, 2].mean()), part, cam))
            if part[8] and body.vest is not None:
                vp = (part[0], part[1], -0.5 * body.vest_width, 0.5 * body.vest_width, body.vest[0], body.vest[1],
                      False, VEST_BGR, False)
                vcam = (C + _corners(vp) @ axes - P) @ R.T
                drawn.append((float(cam[:, 2].mean()) - 1e-3, vp, vcam))
        for _, part, cam in sorted(drawn, key=lambda d: -d[0]):
            u = K.fx * cam[:, 0] / cam[:, 2] + K.cx
            v = K.fy * cam[:, 1] / cam[:, 2] + K.cy
            pts = np.stack([u, v], axis=1)
            if part[6]:
                cx_, cy_ = 0.5 * (u.min() + u.max()), 0.5 * (v.min() + v.max())
                ax = (max(1, int(0.5 * (u.max() - u.min()))), max(1, int(0.5 * (v.max() - v.min()))))
                th = max(2, int(0.25 * min(ax)))
                cv2.ellipse(out, (int(cx_), int(cy_)), ax, 0.0, 0.0, 360.0, part[7], th, cv2.LINE_AA)
                continue
            hull = cv2.convexHull(pts.astype(np.float32)).astype(np.int32)
            cv2.fillConvexPoly(out, hull, part[7], cv2.LINE_AA)
    gain = light.brightness * np.asarray(light.tint, dtype=np.float64)
    if not np.allclose(gain, 1.0):
        out = cv2.transform(out, np.diag(gain))
    return out
