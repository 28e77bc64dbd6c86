"""Renderer: projected boxes, depth, z-buffer occlusion, truncation, RGB vest."""
import math

import cv2
import numpy as np
import pytest

from neo_flight.config import VestConfig
from neo_flight.types import CameraIntrinsics
from sim_sitl.render import DronePose, Renderer
from sim_sitl.world import LightingKey, ObstacleSpec, VipSpec, World, WorldSpec

K = CameraIntrinsics.from_fov(960, 720, 82.6)
ALT = 1.5
VIP_DEPTH = VipSpec().depth_m


def _scene(obstacles=(), scene="AM_Simple", vip_start=(0.0, 0.0)):
    return World(WorldSpec(vip=VipSpec(start=list(vip_start)), obstacles=list(obstacles),
                           lighting=[LightingKey(0.0, scene)])).at(0.0)


def _behind(d):
    """Drone pose looking north with the VIP's back d metres ahead."""
    return DronePose((-d - VIP_DEPTH / 2, 0.0, -ALT), 0.0)


@pytest.mark.parametrize("d", [2.0, 3.0, 4.0])
def test_vip_box_and_distance_follow_the_pinhole_model(d):
    res = Renderer(K, (1024, 320)).render(0.0, _behind(d), _scene())
    vip = res.vip()
    assert vip.distance == pytest.approx(d)
    assert vip.bearing == pytest.approx(0.0, abs=1e-9)
    # Head top (1.70 m) and feet near depth d (head and legs sit up to 3 cm deeper than the back of
    # the torso); the camera is at 1.5 m.
    assert vip.full_box.y1 - K.cy == pytest.approx(K.fy * (ALT - 1.70) / d, rel=0.02)
    assert vip.full_box.y2 - K.cy == pytest.approx(K.fy * ALT / d, rel=0.02)
    assert vip.full_box.width == pytest.approx(K.fx * 0.45 / d, abs=1e-6)
    vt, vb = vip.vest_full_box.y1, vip.vest_full_box.y2
    # The vest (0.63 m) is a band around the torso: seen from above its shoulder line, up to 2 % taller.
    assert vb - vt == pytest.approx(K.fy * 0.63 / d, rel=0.02) and vb - vt >= K.fy * 0.63 / d
    assert vip.occluded_fraction == pytest.approx(0.0, abs=0.02)
    assert vip.truncated == (vip.full_box.y2 > K.height)


def test_depth_map_is_true_camera_depth():
    r = Renderer(K, (1024, 320))
    res = r.render(0.0, _behind(3.0), _scene())
    Kd = res.depth_intrinsics
    vest = res.vip().vest_box.scaled(Kd.width / K.width, Kd.height / K.height)
    cx, cy = (int(v) for v in vest.center)
    assert res.depth[cy, cx] == pytest.approx(3.0, abs=1e-4)
    assert res.ids[cy, cx] == 0 and res.vest_mask[cy, cx]
    # A ground pixel at the bottom-left corner: depth = altitude * fy / (v - cy) for a level camera.
    v = Kd.height - 1
    assert res.depth[v, 0] == pytest.approx(ALT * Kd.fy / (v + 0.5 - Kd.cy), rel=1e-5)
    assert res.ids[v, 0] == -1
    assert res.depth.shape == (320, 1024) and res.depth.dtype == np.float32


def test_vip_hides_what_is_right_in_front_of_them():
    hidden = ObstacleSpec(id="b", kind="bystander", position=[2.0, 0.0], height_m=1.6)
    res = Renderer(K, (640, 192)).render(0.0, _behind(3.0), _scene([hidden]))
    b, vip = res.get("b"), res.vip()
    assert b.occluded_fraction > 0.9
    assert vip.occluded_fraction < 0.01
    assert b.distance == pytest.approx(3.0 + VIP_DEPTH + 2.0 - VIP_DEPTH / 2 - 0.14, abs=1e-6)


def test_partly_hidden_object_box_shrinks_to_its_visible_side():
    # A car side-on behind the VIP, its left end (0.2 m east) hidden behind the VIP's body.
    car = ObstacleSpec(id="c", kind="car", position=[4.0, 2.3], yaw_deg=90.0, height_m=1.45)
    res = Renderer(K, (1024, 320)).render(0.0, _behind(2.0), _scene([car]))
    c, vip = res.get("c"), res.vip()
    assert 0.02 < c.occluded_fraction < 0.5
    assert c.box.x1 > c.full_box.x1 + 5  # left edge moved in to the VIP's right side
    assert c.box.x1 == pytest.approx(vip.box.x2, abs=3.0)
    assert c.box.x2 == pytest.approx(min(c.full_box.x2, K.width))
    assert vip.occluded_fraction < 0.01


def test_frame_edge_truncates_boxes():
    # A bystander 3 m ahead, 2 m right: the right frame edge (35 deg half-FoV) cuts through them.
    b = ObstacleSpec(id="b", kind="bystander", position=[0.0, 2.2], height_m=1.75)
    res = Renderer(K, (1024, 320)).render(0.0, DronePose((-3.0, 0.0, -ALT), 0.0), _scene([b], vip_start=(-20.0, 0.0)))
    o = res.get("b")
    assert o.truncated
    assert o.full_box.x2 > K.width and o.box.x2 == K.width
    assert o.box.width < o.full_box.width
    assert o.box.x1 == pytest.approx(o.full_box.x1)


def test_objects_behind_the_camera_have_no_box():
    res = Renderer(K).render(0.0, DronePose((5.0, 0.0, -ALT), 0.0), _scene())
    vip = res.vip()
    assert vip.box is None and vip.distance < 0


def test_camera_pitch_moves_objects_up_in_the_image():
    r = Renderer(K, (640, 192))
    level = r.render(0.0, _behind(3.0), _scene()).vip().full_box
    pitched = r.render(0.0, DronePose(_behind(3.0).position, 0.0, math.radians(10)), _scene()).vip().full_box
    assert pitched.y1 < level.y1 and pitched.y2 < level.y2


def _vest_pixels_match(image, box, ranges):
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    x1, y1, x2, y2 = (int(round(v)) for v in box.as_tuple())
    patch = hsv[y1 + 3:y2 - 3, x1 + 3:x2 - 3].reshape(-1, 3)
    ok = np.zeros(len(patch), bool)
    for r in ranges:
        ok |= np.all((patch >= r[:3]) & (patch <= r[3:]), axis=1)
    return ok.mean()


@pytest.mark.parametrize("scene", ["AM_Simple", "AM_Complex", "PM_Complex"])
def test_rendered_vest_is_inside_the_vest_colour_ranges(scene):
    res = Renderer(K, (640, 192)).render(0.0, _behind(3.0), _scene(scene=scene), rgb=True)
    assert res.image.shape == (720, 960, 3) and res.image.dtype == np.uint8
    ranges = np.array(VestConfig().hsv_ranges)
    assert _vest_pixels_match(res.image, res.vip().vest_box, ranges) > 0.95
    # And almost nothing else in the frame is vest-coloured.
    hsv = cv2.cvtColor(res.image, cv2.COLOR_BGR2HSV)
    inside = np.zeros(hsv.shape[:2], bool)
    for r in ranges:
        inside |= np.all((hsv >= r[:3]) & (hsv <= r[3:]), axis=2)
    vb = res.vip().vest_box
    inside[int(vb.y1):int(vb.y2) + 1, int(vb.x1):int(vb.x2) + 1] = False
    assert inside.mean() < 0.002


@pytest.mark.parametrize("scene,d", [("AM_Simple", 2.0), ("AM_Complex", 3.0), ("PM_Complex", 4.0)])
def test_vest_detector_finds_the_rendered_vest(scene, d):
    vest_mod = pytest.importorskip("neo_flight.perception.vest")
    extras = [ObstacleSpec(id="car", kind="car", position=[3.0, -2.5]), ObstacleSpec(id="bike", kind="bicycle", position=[1.0, 1.5])]
    res = Renderer(K, (640, 192)).render(0.0, _behind(d), _scene(extras, scene=scene), rgb=True)
    dets = vest_mod.VestDetector().detect(res.to_frame(0))
    assert dets, "VestDetector found no vest in the rendered frame"
    assert dets[0].box.iou(res.vip().vest_box) > 0.8


def test_second_vest_person_is_rendered_and_separable():
    other = ObstacleSpec(id="v2", kind="bystander", position=[1.0, -1.6], hi_vis_vest=True, height_m=1.76)
    res = Renderer(K, (640, 192)).render(0.0, _behind(3.0), _scene([other]), rgb=True)
    o = res.get("v2")
    assert o.hi_vis_vest and o.vest_box is not None
    assert o.vest_box.iou(res.vip().vest_box) == 0.0
    ranges = np.array(VestConfig().hsv_ranges)
    assert _vest_pixels_match(res.image, o.vest_box, ranges) > 0.9


# ---------------------------------------------------------------------------- the z-buffer, bit for bit
def _reference_zbuffer(r: Renderer, pose: DronePose, ws):
    """The renderer's depth / ids / vest maps computed the plain way: every part on its own, over its own pixel
    window, with the full per-pixel ray directions (no row/column sharing, no stacking of parts)."""
    from sim_sitl.render import _rotation, body_parts
    from sim_sitl.render_geometry import _body_axes, _corners
    from sim_sitl.render_zbuffer import NEAR, part_rects

    Kd, (Wd, Hd) = r.depth_intrinsics, r.depth_size
    R, P = _rotation(pose), np.asarray(pose.position, dtype=float)
    row_depth, row_ground, _ = Renderer._rows(Kd, pose, ws.lighting.backdrop_m, r.max_depth_m)
    depth = np.broadcast_to(row_depth.astype(np.float32)[:, None], (Hd, Wd)).copy()
    ids = np.broadcast_to(np.where(row_ground, -1, -2).astype(np.int16)[:, None], (Hd, Wd)).copy()
    vest = np.zeros((Hd, Wd), dtype=bool)
    xs = (np.arange(Wd, dtype=np.float64) + 0.5 - Kd.cx) / Kd.fx
    ys = (np.arange(Hd, dtype=np.float64) + 0.5 - Kd.cy) / Kd.fy
    for idx, body in enumerate(ws.bodies()):
        parts, axes = body_parts(body), _body_axes(body)
        C = np.array([body.center[0], body.center[1], 0.0])
        cam = (C + np.concatenate([_corners(p) for p in parts]) @ axes - P) @ R.T
        o, M = axes @ (P - C), axes @ R.T
        for part, rect in zip(parts, part_rects(cam, len(parts), Kd)):
            if rect is None:
                continue
            c0, c1, r0, r1 = rect
            x, y = xs[None, c0:c1], ys[r0:r1, None]
            d = [np.broadcast_to(M[k, 0] * x + (M[k, 1] * y + M[k, 2]), (r1 - r0, c1 - c0)) for k in range(3)]
            d = [np.where(np.abs(dk) < 1e-12, 1e-12, dk) for dk in d]
            t1 = [(part[2 * k] - o[k]) * (1.0 / d[k]) for k in range(3)]
            t2 = [(part[2 * k + 1] - o[k]) * (1.0 / d[k]) for k in range(3)]
            tmin = [np.minimum(a, b) for a, b in zip(t1, t2)]
            tnear = np.maximum(np.maximum(tmin[0], tmin[1]), tmin[2])
            tfar = np.minimum(np.minimum(*[np.maximum(a, b) for a, b in zip(t1[:2], t2[:2])]),
                              np.maximum(t1[2], t2[2]))
            hit = (tfar >= tnear) & (tnear > NEAR)
            if part[6]:
                ca, ch = 0.5 * (part[0] + part[1]), 0.5 * (part[4] + part[5])
                rad = 0.5 * min(part[1] - part[0], part[5] - part[4])
                pa, ph = o[0] + tnear * d[0] - ca, o[2] + tnear * d[2] - ch
                rr = pa * pa + ph * ph
                end_face = (tmin[0] >= tmin[1]) & (tmin[0] >= tmin[2])
                hit &= np.where(end_face, np.abs(ph) <= rad, (rr <= rad * rad) & (rr >= (0.65 * rad) ** 2))
            dz = np.where(hit, tnear, np.inf).astype(np.float32)
            vh = np.zeros_like(hit)
            if part[8] and body.vest is not None:
                ph, pb = o[2] + tnear * d[2], o[1] + tnear * d[1]
                vh = hit & (ph >= body.vest[0]) & (ph <= body.vest[1]) & (np.abs(pb) <= 0.5 * body.vest_width)
            closer = dz < depth[r0:r1, c0:c1]
            depth[r0:r1, c0:c1][closer] = dz[closer]
            ids[r0:r1, c0:c1][closer] = idx
            vest[r0:r1, c0:c1][closer] = vh[closer]
    return depth, ids, vest


@pytest.mark.parametrize("pitch", [0.0, 0.12])
def test_zbuffer_is_the_plain_per_part_slab_test_bit_for_bit(pitch):
    """The renderer shares ray directions between parts and stacks the parts' slab tests; the maps must be the
    ones of the plain computation exactly (wheels, a vest, occlusion, a tilted camera)."""
    obstacles = [ObstacleSpec(id=i, kind=k, position=pos, yaw_deg=yaw) for i, k, pos, yaw in (
        ("bicycle1", "bicycle", [2.5, 0.9], 0.0), ("car1", "car", [7.0, -2.0], 20.0),
        ("scooter1", "scooter", [4.0, -0.8], 90.0), ("by1", "bystander", [5.0, 0.4], 0.0))]
    ws = _scene(obstacles)
    r = Renderer(K, (640, 192))
    for pos, yaw in [((-3.2, 0.0, -1.5), 0.0), ((-2.0, 1.5, -1.2), -0.3), ((-4.0, -1.0, -2.0), 0.25)]:
        pose = DronePose(pos, yaw, pitch)
        res = r.render(0.0, pose, ws)
        depth, ids, vest = _reference_zbuffer(r, pose, ws)
        assert (res.ids >= 0).sum() > 2000 and vest.any() and len(set(res.ids[res.ids >= 0].tolist())) >= 4
        assert np.array_equal(res.depth, depth) and np.array_equal(res.ids, ids) and np.array_equal(res.vest_mask, vest)
