"""The shared vocabulary: validation at the boundary and the derived quantities."""
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from neo_flight.errors import InvalidInputError
from neo_flight.types import (
    Box, CameraIntrinsics, DepthMap, Frame, SimClock, Telemetry, VelocityCommand, VipTrack,
)


def test_box_geometry():
    b = Box(10, 20, 50, 100)
    assert (b.width, b.height, b.area) == (40, 80, 3200)
    assert b.center == (30, 60)
    assert b.aspect == 2.0


@pytest.mark.parametrize("coords", [(0, 0, 0, 1), (0, 0, 1, 0), (5, 0, 1, 1), (math.nan, 0, 1, 1), (0, 0, math.inf, 1)])
def test_box_rejects_degenerate_or_nonfinite(coords):
    with pytest.raises(InvalidInputError):
        Box(*coords)


def test_box_clip_and_iou():
    b = Box(-10, -10, 20, 20)
    assert b.clipped(15, 15).as_tuple() == (0, 0, 15, 15)
    assert Box(100, 100, 110, 110).clipped(50, 50) is None
    assert Box(0, 0, 10, 10).iou(Box(0, 0, 10, 10)) == 1.0
    assert Box(0, 0, 10, 10).iou(Box(5, 0, 15, 10)) == pytest.approx(1 / 3)


def test_intrinsics_from_fov_tello():
    cam = CameraIntrinsics.from_fov(960, 720, 82.6, "diagonal")
    # 82.6 deg diagonal over a 1200 px diagonal: f = 600 / tan(41.3 deg)
    assert cam.fx == pytest.approx(600 / math.tan(math.radians(41.3)))
    assert 680 < cam.fx < 686
    assert math.degrees(cam.vfov_rad) == pytest.approx(55.6, abs=0.2)
    assert cam.bearing(cam.cx) == 0.0
    assert cam.bearing(cam.width) > 0  # right of centre is positive


@given(st.floats(10, 170), st.integers(16, 4000), st.integers(16, 4000))
def test_fov_round_trip(fov, w, h):
    cam = CameraIntrinsics.from_fov(w, h, fov, "horizontal")
    assert math.degrees(cam.hfov_rad) == pytest.approx(fov, rel=1e-9)


def test_intrinsics_rejects_bad_fov():
    with pytest.raises(InvalidInputError):
        CameraIntrinsics.from_fov(960, 720, 180.0)
    with pytest.raises(InvalidInputError):
        CameraIntrinsics.from_fov(960, 720, 60.0, "sideways")


def test_depth_map_box_mapping_round_trip():
    dm = DepthMap(np.zeros((320, 1024)), np.zeros((320, 1024)), 1280, 720)
    b = Box(128, 72, 640, 360)
    m = dm.to_map(b)
    assert m.as_tuple() == pytest.approx((102.4, 32.0, 512.0, 160.0))
    assert dm.to_frame(m).as_tuple() == pytest.approx(b.as_tuple())


def test_depth_map_rejects_wrong_shape():
    with pytest.raises(InvalidInputError):
        DepthMap(np.zeros((3, 4, 5)), np.zeros((3, 4, 5)), 10, 10)


def test_frame_size_from_image_or_intrinsics():
    cam = CameraIntrinsics.from_fov(640, 480, 60)
    assert Frame(None, 0.0, 0, cam).width == 640
    assert Frame(np.zeros((10, 20, 3), np.uint8), 0.0, 0).height == 10
    with pytest.raises(InvalidInputError):
        Frame(None, 0.0, 0).width


def test_velocity_command_rejects_nan():
    with pytest.raises(InvalidInputError):
        VelocityCommand(math.nan, 0, 0, 0)
    assert VelocityCommand.zero().horizontal_speed == 0.0


def test_track_governing_distance_is_the_nearer():
    tr = VipTrack(0.0, 3.0, 0.0, 0.01, "tracking", 0.0, nearest=1.9)
    assert tr.governing_distance == 1.9
    assert VipTrack(0.0, 3.0, 0.0, 0.01, "tracking", 0.0).governing_distance == 3.0
    with pytest.raises(InvalidInputError):
        VipTrack(0.0, 3.0, 0.0, 0.01, "confused", 0.0)


def test_sim_clock_only_moves_forward():
    c = SimClock()
    c.sleep(0.5)
    assert c.advance(0.25) == 0.75
    with pytest.raises(InvalidInputError):
        c.set(0.1)


def test_telemetry_yaw():
    t = Telemetry(0.0, False, "GUIDED", (0, 0, 0), 0.0, (0, 0, 0), (0.1, 0.2, 0.3), 90.0, 0.1, True)
    assert t.yaw == 0.3
