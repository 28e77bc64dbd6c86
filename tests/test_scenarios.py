"""Scenario files: every shipped one loads and renders; validation names key paths; determinism."""
import numpy as np
import pytest

from neo_flight.errors import ScenarioError
from neo_flight.geometry import camera_intrinsics
from sim_sitl.render import DronePose, Renderer
from sim_sitl.scenario import list_scenarios, load_scenario
from sim_sitl.sim_perception import SimDepthModel, SimDetector

REQUIRED = {"default", "obstacles", "lighting", "adversarial", "turns", "vip_lost", "link_loss",
            "low_battery", "second_vest"}


def test_every_required_scenario_is_shipped_and_documented():
    assert REQUIRED <= set(list_scenarios())
    for name in list_scenarios():
        s = load_scenario(name)
        assert s.name == name and s.description
        assert s.world_model().script_duration > 0


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_scenario_world_renders_and_perceives(name):
    s = load_scenario(name)
    world = s.world_model()
    r = Renderer(camera_intrinsics(s.camera), (640, 192))
    det, dm = SimDetector(s.perception.detector, s.seed), SimDepthModel(s.perception.depth, s.seed)
    n0, e0, yaw = s.drone_start()
    for t in np.linspace(0.0, s.duration_s, 4):
        ws = world.at(t)
        # A drone that keeps 3 m behind the VIP along their heading, 1.5 m up.
        h = ws.vip.heading
        pose = DronePose((ws.vip.position[0] - 3 * np.cos(h), ws.vip.position[1] - 3 * np.sin(h), -1.5), h)
        f = r.frame(t, 0, pose, ws)
        assert f.meta["truth"].vip().distance == pytest.approx(3.0 - 0.14, abs=0.05)
        det.detect(f)
        dm.infer(f)


def test_default_has_a_stop_a_speed_change_and_obstacles():
    s = load_scenario("default")
    kinds = [leg.kind for leg in s.world.path]
    speeds = {leg.speed_mps for leg in s.world.path if leg.kind == "walk"}
    assert "stop" in kinds and len(speeds) >= 2 and len(s.world.obstacles) >= 3
    assert s.duration_s == 60.0


def test_extends_merges_over_the_base():
    s = load_scenario("lighting")
    base = load_scenario("default")
    assert s.perception.depth.scenes["PM_Complex"].scale == 4.6
    assert s.perception.depth.scenes["PM_Complex"].noise == base.perception.depth.scenes["PM_Complex"].noise
    assert s.perception.depth.scenes["AM_Complex"] == base.perception.depth.scenes["AM_Complex"]
    assert s.world.path == base.world.path and len(s.world.lighting) == 2
    assert s.expect.min_recalibrations == 1


def test_fault_scenarios_carry_their_faults():
    link = load_scenario("link_loss")
    assert [f.kind for f in link.faults_of("link_blackout")] == ["link_blackout"] * 2
    assert link.expect.outcome == "landed" and link.expect.failsafe == "link"
    assert any(f.active(32.5) for f in link.faults) and not any(f.active(14.0) for f in link.faults_of("link_blackout"))
    assert load_scenario("low_battery").faults_of("battery_sag")[0].active(100.0)
    assert load_scenario("vip_lost").faults_of("vip_occlusion")[1].duration_s > 8.0


def test_second_vest_person_passes_between_drone_and_vip():
    s = load_scenario("second_vest")
    world = s.world_model()
    r = Renderer(camera_intrinsics(s.camera), (640, 192))
    crossed = False
    for t in np.arange(11.0, 19.0, 0.25):
        ws = world.at(t)
        pose = DronePose((ws.vip.position[0] - 3.0, 0.0, -1.5), 0.0)
        res = r.render(t, pose, ws)
        other = res.get("vest_person")
        if other.box is not None and other.distance < res.vip().distance and res.vip().occluded_fraction > 0.5:
            crossed = True
    assert crossed


def _write(tmp_path, text):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,needle", [
    ("world:\n  path:\n    - {kind: walk, duration_s: -1}\n", "world.path[0].duration_s"),
    ("world:\n  path:\n    - {kind: run, duration_s: 1}\n", "world.path[0].kind"),
    ("world:\n  obstacles:\n    - {id: a, kind: tree}\n", "world.obstacles[0].kind"),
    ("faults:\n  - {kind: link_blackout, start_s: 3}\n", "faults[0].duration_s"),
    ("faults:\n  - {kind: packet_loss, start_s: 3, duration_s: 2, rate: 2}\n", "faults[0].rate"),
    ("perception:\n  detector: {jitter_fracc: 0.1}\n", "perception.detector.jitter_fracc: unknown key"),
    ("perception:\n  depth:\n    scenes:\n      AM_Simple: {scale: 0}\n", "perception.depth.scenes.AM_Simple.scale"),
    ("duration_s: abc\n", "duration_s"),
    ("extends: nowhere\n", "unknown scenario"),
    ("[1, 2]\n", "top level"),
])
def test_invalid_files_name_the_key_path(tmp_path, text, needle):
    with pytest.raises(ScenarioError) as e:
        load_scenario(_write(tmp_path, text))
    assert needle in str(e.value)


def test_unknown_name_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match="default"):
        load_scenario("no_such_scenario")


def test_same_seed_same_truth_and_perception():
    s = load_scenario("default")
    r = Renderer(camera_intrinsics(s.camera), (640, 192))
    outs = []
    for _ in range(2):
        world = s.world_model()
        det, dm = SimDetector(s.perception.detector, 5), SimDepthModel(s.perception.depth, 5)
        run = []
        for i, t in enumerate(np.arange(0.0, 3.0, 0.5)):
            ws = world.at(t)
            f = r.frame(t, i, DronePose((ws.vip.position[0] - 3.0, 0.0, -1.5), 0.0), ws)
            run.append(([d.box for d in det.detect(f)], dm.infer(f).raw))
        outs.append(run)
    for (b1, d1), (b2, d2) in zip(*outs):
        assert b1 == b2 and np.array_equal(d1, d2)
