"""Ground-contact distance against the VIP's feet (issue 14), and its place in the obstacle fusion."""
from __future__ import annotations

import math

import pytest

from neo_flight.estimation.fusion import fuse_estimate
from neo_flight.estimation.ground_contact import (
    GROUND_SIGMA_LOG, VEHICLE_OVERHANG_M, feet_references, ground_contact_distance, ground_contact_estimates,
    vip_feet_distance)
from neo_flight.types import Box, CameraIntrinsics, Detection, ObjectEstimate

INTR = CameraIntrinsics(960, 720, 683.0, 683.0, 480.0, 360.0)


def bottom_row(z: float, cam_height: float, pitch: float = 0.0) -> float:
    """Pixel row of a ground point at forward depth z for a camera `cam_height` above the ground
    (pinhole projection written out here, independently of the module)."""
    return INTR.cy + INTR.fy * math.tan(math.atan2(cam_height, z) - pitch)


def box_on_ground(z: float, cam_height: float = 1.5, pitch: float = 0.0, height_px: float = 120.0) -> Box:
    y2 = bottom_row(z, cam_height, pitch)
    return Box(400.0, y2 - height_px, 460.0, y2)


@pytest.mark.parametrize("z_obj", [3.5, 5.0, 7.5])
@pytest.mark.parametrize("cam_height", [1.2, 1.5, 1.8])
def test_ratio_places_an_object_on_the_ground_without_the_camera_height(z_obj, cam_height):
    vip, obj = box_on_ground(4.0, cam_height), box_on_ground(z_obj, cam_height)
    assert ground_contact_distance(obj, vip, 4.0, INTR) == pytest.approx(z_obj, rel=1e-9)


def test_an_unknown_pitch_nearly_cancels_near_the_vips_depth():
    pitch = math.radians(4.0)  # the drone leans 4 deg forward; the estimator assumes a level camera
    vip, obj = box_on_ground(4.0, 1.5, pitch), box_on_ground(5.0, 1.5, pitch)
    z = ground_contact_distance(obj, vip, 4.0, INTR, pitch_rad=0.0)
    assert abs(z / 5.0 - 1.0) < 0.06  # Geometric's class-height prior alone is ~15 %
    assert ground_contact_distance(obj, vip, 4.0, INTR, pitch_rad=pitch) == pytest.approx(5.0, rel=1e-9)


def test_cut_boxes_and_rows_near_the_horizon_give_nothing():
    vip = box_on_ground(4.0)
    assert ground_contact_distance(Box(400, 500, 460, 719.5), vip, 4.0, INTR) is None  # cut by the frame
    assert ground_contact_distance(box_on_ground(5.0), Box(400, 300, 460, 719), 4.0, INTR) is None
    assert ground_contact_distance(Box(400, 300, 460, 365), vip, 4.0, INTR) is None  # 5 px below the horizon
    assert ground_contact_distance(box_on_ground(5.0), vip, float("nan"), INTR) is None


def test_a_vehicle_is_placed_at_its_bumper_not_its_tyres():
    vip, car = box_on_ground(4.0), box_on_ground(7.0)
    assert ground_contact_distance(car, vip, 4.0, INTR, class_name="car") == pytest.approx(7.0 - VEHICLE_OVERHANG_M)
    assert ground_contact_distance(car, vip, 4.0, INTR, class_name="bicycle") == pytest.approx(7.0)


def _est(det, method, z, truncated=False):
    u = det.box.center[0]
    return ObjectEstimate(det, method, z, 0.0, (z * (u - INTR.cx) / INTR.fx, 0.0, z), truncated=truncated)


def test_a_bending_or_seated_vip_is_scaled_from_the_vest_width_a_turned_one_from_the_heights():
    vip_det = Detection(box_on_ground(4.0), "person", 0.9, is_vip=True)
    bent = [_est(vip_det, "regression", 5.2), _est(vip_det, "geometric", 5.6), _est(vip_det, "vest_width", 4.05),
            _est(vip_det, "neo", 3.1)]
    standing = feet_references(bent, heights_may_read_far=False)  # standing, or turned (the width reads far)
    assert [e.method for e in standing] == ["regression", "geometric"]
    seated = feet_references(bent, heights_may_read_far=True)
    assert [e.method for e in seated] == ["vest_width"]
    assert vip_feet_distance(seated) == pytest.approx(4.05)
    assert feet_references([bent[0], bent[1], bent[3]], heights_may_read_far=True) == ()


def test_vip_reference_is_the_vest_pair_and_needs_a_person_box():
    vip_det = Detection(box_on_ground(4.0), "person", 0.9, is_vip=True)
    vips = [_est(vip_det, "regression", 3.9), _est(vip_det, "geometric", 4.1), _est(vip_det, "neo", 5.0)]
    assert vip_feet_distance(vips) == pytest.approx(4.0)
    assert vip_feet_distance([_est(vip_det, "regression", 3.9, truncated=True), vips[2]]) is None
    obj = Detection(box_on_ground(6.0), "bicycle", 0.8)
    obstacles = [_est(obj, "neo", 7.0), _est(obj, "geometric", 5.5)]  # two estimates, one detection
    make = lambda d, m, z: _est(d, m, z)  # noqa: E731
    out = ground_contact_estimates(obstacles, vip_det.box, vips, INTR, make=make)
    assert [(e.method, e.detection) for e in out] == [("ground", obj)]
    assert out[0].distance == pytest.approx(6.0)
    assert ground_contact_estimates(obstacles, None, vips, INTR, make=make) == []


def test_fusion_folds_the_ground_estimate_in_only_where_it_agrees():
    det = Detection(box_on_ground(6.0), "bicycle", 0.8)
    neo, geo = _est(det, "neo", 7.0), _est(det, "geometric", 5.2)
    base = fuse_estimate([neo, geo])
    agree = fuse_estimate([neo, geo, _est(det, "ground", 6.0)])
    assert agree.consistent is True and agree.method == "fused"
    assert abs(math.log(agree.distance / 6.0)) < abs(math.log(base.distance / 6.0))
    far = fuse_estimate([neo, geo, _est(det, "ground", 6.0 * math.exp(6 * GROUND_SIGMA_LOG))])
    assert far.distance == pytest.approx(base.distance)  # a hidden or raised bottom row is ignored
    alone = fuse_estimate([_est(det, "ground", 6.0)])
    assert alone.distance == 6.0 and alone.consistent is None


def test_a_box_cut_by_the_frame_side_is_placed_by_neo_and_its_ground_contact_capped_by_geometric():
    bottom = bottom_row(6.4, 1.5)
    det = Detection(Box(0.0, bottom - 160.0, 300.0, bottom), "car", 0.9)  # a parked car cut at the left edge
    neo, geo = _est(det, "neo", 4.5, truncated=True), _est(det, "geometric", 7.7, truncated=True)
    without = fuse_estimate([neo, geo])
    assert without.distance == 4.5  # Neo alone, capped by Geometric: 2 m short
    with_ground = fuse_estimate([neo, geo, _est(det, "ground", 6.4, truncated=True)])
    assert 5.8 < with_ground.distance < 6.4 and with_ground.consistent is True
    capped = fuse_estimate([_est(det, "neo", 9.0, truncated=True), _est(det, "geometric", 5.0, truncated=True),
                            _est(det, "ground", 8.0, truncated=True)])
    assert capped.distance == 5.0  # a cut box's height bounds its distance from above


def test_neo_disagreeing_with_geometric_and_the_ground_is_outvoted():
    """`adversarial` seed 4 (realistic), a bystander 7.6 m away: Neo 4.6 m, Geometric 10.1 m, ground 13.3 m."""
    det = Detection(box_on_ground(12.0), "person", 0.8)
    neo, geo, ground = _est(det, "neo", 4.62), _est(det, "geometric", 10.11), _est(det, "ground", 13.27)
    alone = fuse_estimate([neo, geo])
    assert alone.method == "neo" and alone.consistent is False  # the nearer, as before, without the ground
    out = fuse_estimate([neo, geo, ground])
    assert out.consistent is True and 10.11 < out.distance < 13.27  # between the two that agree
    # Neo agreeing with the ground contact is not outvoted: Neo 5 m, Geometric 11 m, the ground 8 m
    near = fuse_estimate([_est(det, "neo", 5.0), _est(det, "geometric", 11.0), _est(det, "ground", 8.0)])
    assert near.consistent is False and near.distance < 8.0
    # Geometric and the ground disagreeing: the false-positive mark, the nearer, as before
    fp = fuse_estimate([neo, geo, _est(det, "ground", 25.0)])
    assert fp.consistent is False and fp.distance == pytest.approx(4.62)
