"""World: scripted VIP path, postures, obstacles, lighting, determinism."""
import math

import pytest

from neo_flight.errors import ScenarioError
from sim_sitl.world import LightingKey, ObstacleSpec, PathLeg, VipSpec, World, WorldSpec


def _world(path, seed=0, **kw):
    return World(WorldSpec(vip=VipSpec(speed_jitter_frac=kw.pop("jitter", 0.0)), path=path, **kw), seed=seed)


def test_same_seed_same_world_and_seed_changes_gait():
    spec = WorldSpec(path=[PathLeg("walk", 20.0, None, 1.2)])
    a, b, c = World(spec, 3), World(spec, 3), World(spec, 4)
    for t in (0.0, 1.3, 7.77, 19.9, 25.0):
        assert a.at(t) == b.at(t)
    assert any(a.at(t).vip.position != c.at(t).vip.position for t in (5.0, 10.0, 15.0))


def test_walk_by_distance_then_stop():
    w = _world([PathLeg("walk", None, 10.0, 1.25), PathLeg("stop", 4.0)])
    # 8 s leg; speeding up from rest (1 m/s^2) loses v^2/2a of distance, slowing down in the stop
    # leg wins it back, so the VIP ends the script `distance_m` ahead.
    at_leg_end = w.at(8.0).vip.position[0]
    assert at_leg_end == pytest.approx(10.0 - 0.5 * 1.25 ** 2, abs=0.05)
    end = w.at(w.script_duration).vip
    assert end.position[0] == pytest.approx(10.0, abs=0.05)
    assert end.speed == 0.0
    assert w.at(4.0).vip.speed == pytest.approx(1.25, abs=1e-6)


def test_turn_changes_heading_by_its_angle():
    w = _world([PathLeg("walk", 3.0, None, 1.0), PathLeg("turn", 4.0, None, 1.0, 90.0), PathLeg("walk", 3.0, None, 1.0)])
    assert w.at(2.0).vip.heading == pytest.approx(0.0)
    assert w.at(9.0).vip.heading == pytest.approx(math.pi / 2, abs=0.02)
    v = w.at(9.0).vip.velocity
    assert v[1] > 0.9 and abs(v[0]) < 0.05  # walking east after a right turn


@pytest.mark.parametrize("kind,frac_h", [("bend", 0.72), ("sit", 0.62)])
def test_posture_lowers_body_and_vest_then_recovers(kind, frac_h):
    w = _world([PathLeg("walk", 2.0, None, 1.0), PathLeg(kind, 4.0), PathLeg("stop", 4.0)])
    stand, mid, after = w.at(1.0).vip, w.at(5.0).vip, w.at(9.5).vip
    assert mid.posture == kind and stand.posture == "stand" == after.posture
    assert mid.height_now == pytest.approx(1.70 * frac_h, rel=0.02)
    assert mid.vest[1] - mid.vest[0] < stand.vest[1] - stand.vest[0]
    assert after.height_now == pytest.approx(1.70, rel=0.01)


def test_moving_obstacle_follows_waypoints_and_appears():
    ob = ObstacleSpec(id="p", kind="bystander", waypoints=[[2.0, 5.0, -2.0], [6.0, 5.0, 2.0]], appear_s=1.0, vanish_s=7.0)
    w = _world([], obstacles=[ob])
    assert w.at(0.5).obstacles == ()
    s = w.at(4.0).obstacles[0]
    assert s.position[:2] == pytest.approx((5.0, 0.0))
    assert s.velocity[:2] == pytest.approx((0.0, 1.0))
    assert s.yaw == pytest.approx(math.pi / 2)
    assert w.at(7.5).obstacles == ()


def test_instance_height_overrides_class_size():
    w = _world([], obstacles=[ObstacleSpec(id="c", kind="car", height_m=1.38)])
    body = w.at(0).obstacles[0].body
    assert body.height == 1.38 and body.class_name == "car" and body.true_height == 1.38


def test_lighting_blends_between_scenes():
    w = _world([], lighting=[LightingKey(0.0, "AM_Simple"), LightingKey(10.0, "PM_Complex", 4.0)])
    assert w.at(5.0).lighting.weights["AM_Simple"] == 1.0
    half = w.at(12.0).lighting
    assert half.weights["AM_Simple"] == pytest.approx(0.5) and half.weights["PM_Complex"] == pytest.approx(0.5)
    assert w.at(20.0).lighting.scene == "PM_Complex"
    assert w.at(20.0).lighting.brightness < w.at(0.0).lighting.brightness


def test_invalid_world_is_a_scenario_error():
    with pytest.raises(ScenarioError, match=r"world.path\[0\]: a walk needs duration_s or distance_m"):
        World(WorldSpec(path=[PathLeg("walk")]))
    with pytest.raises(ScenarioError, match="not unique"):
        World(WorldSpec(obstacles=[ObstacleSpec(id="a"), ObstacleSpec(id="a")]))
    with pytest.raises(ScenarioError, match="finite"):
        World().at(float("nan"))
