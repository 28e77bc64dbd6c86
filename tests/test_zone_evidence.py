"""Issue 14 stack changes: Neo/Geometric fusion, track-level hazard confirmation, identity across
confusable classes, the box's ground extent, eval's own reliability gate, the VIP among several vests."""
from __future__ import annotations

import math

import pytest

from neo_flight.config import ZonesConfig
from neo_flight.estimation.fusion import GATE_SIGMA, GEO_SIGMA_LOG, NEO_SIGMA_LOG, fuse_estimate, neo_sigma_log
from neo_flight.evaluation.self_reliability import SelfReliability
from neo_flight.pipeline_identity import DOMINANT_RATIO, dominant_vest
from neo_flight.types import Box, Detection, ObjectEstimate
from safety.zone_evidence import TrackEvidence, class_family, nearest_lateral
from safety.zone_reference import vip_reference
from safety.zones import HazardZones

BOX = Box(400, 300, 460, 420)


def _e(method, d, *, box=BOX, cls="person", score=0.9, truncated=False, consistent=None, x=0.0, span=None, det=None):
    det = det or Detection(box, cls, score)
    return ObjectEstimate(det, method, d, 0.0, (x, 0.0, d), span_x=span, truncated=truncated, consistent=consistent)


def test_agreeing_estimates_are_fused_between_them_weighted_by_their_errors():
    det = Detection(BOX, "person", 0.9)
    f = fuse_estimate([_e("neo", 3.0, det=det), _e("geometric", 3.6, det=det)])
    assert f.method == "fused" and f.consistent is True
    assert 3.0 < f.distance < 3.6
    # Geometric's smaller error weighs more: nearer to 3.6 than the log midpoint
    assert f.distance > math.sqrt(3.0 * 3.6)
    assert f.position[2] == f.distance


def test_disagreeing_estimates_are_flagged_and_the_nearer_kept():
    det = Detection(BOX, "bicycle", 0.4)
    # a ghost box low in the image: Neo reads the ground under it, Geometric places a bicycle far away
    f = fuse_estimate([_e("neo", 1.0, det=det), _e("geometric", 14.0, det=det)])
    assert f.consistent is False and f.distance == 1.0
    limit = math.exp(GATE_SIGMA * math.hypot(NEO_SIGMA_LOG, GEO_SIGMA_LOG))
    ok = fuse_estimate([_e("neo", 2.0, det=det), _e("geometric", 2.0 * limit * 0.98, det=det)])
    assert ok.consistent is True


def test_truncated_box_geometric_is_only_an_upper_bound():
    det = Detection(Box(0, 300, 120, 720), "car", 0.9)
    near = fuse_estimate([_e("neo", 1.2, det=det, truncated=True), _e("geometric", 4.0, det=det, truncated=True)])
    assert near.method == "neo" and near.distance == 1.2
    capped = fuse_estimate([_e("neo", 6.0, det=det, truncated=True), _e("geometric", 4.0, det=det, truncated=True)])
    assert capped.method == "geometric" and capped.distance == 4.0


def test_neo_error_grows_beyond_its_trusted_range():
    assert neo_sigma_log(3.0) == NEO_SIGMA_LOG
    assert neo_sigma_log(10.0) > neo_sigma_log(6.0) > NEO_SIGMA_LOG


def test_evidence_needs_a_confident_detection_and_estimator_agreement():
    ev = TrackEvidence(confirm_score=0.5, min_frames=2)
    for _ in range(60):
        ev.observe("bicycle", 0.45, True)
    assert not ev.confirmed  # never a confident detection: a persistent low-score ghost
    ev = TrackEvidence(confirm_score=0.5, min_frames=2)
    for _ in range(10):
        ev.observe("person", 0.9, False)
    assert not ev.confirmed  # Neo and Geometric never agreed
    ev = TrackEvidence(confirm_score=0.5, min_frames=2)
    ev.observe("person", 0.9, True)
    assert not ev.confirmed
    ev.observe("person", 0.9, None)
    assert ev.confirmed


def test_persistent_ghost_is_never_raised_while_a_real_object_is():
    zones = HazardZones(ZonesConfig())
    vip = ObjectEstimate(Detection(Box(450, 200, 510, 500), "person", 0.95, is_vip=True), "neo", 3.0, 0.0,
                         (0.0, 0.0, 3.0))
    ghost_det = Detection(Box(600, 560, 650, 600), "bicycle", 0.4)
    raised = set()
    for i in range(90):  # 3 s at 30 fps: the ghost sits still 1 m from the VIP
        t = i / 30.0
        real_det = Detection(Box(300, 300, 360, 440), "person", 0.9)
        obs = [_e("fused", 3.8, det=ghost_det, x=0.9, consistent=False),
               _e("fused", 4.0, det=real_det, x=-0.8, consistent=True)]
        for tr in zones.update(t, vip, obs).transitions:
            if tr.kind == "raised":
                raised.add((tr.hazard.class_name, tr.hazard.level))
    assert raised == {("person", "imminent")}


def test_track_keeps_its_identity_across_class_confusion():
    zones = HazardZones(ZonesConfig())
    vip = ObjectEstimate(Detection(Box(450, 200, 510, 500), "person", 0.95, is_vip=True), "neo", 3.0, 0.0,
                         (0.0, 0.0, 3.0))
    ids = set()
    for i in range(30):
        cls = "motorcycle" if i % 7 in (3, 4) else "bicycle"  # the detector flips class in spells
        det = Detection(Box(600, 300, 700, 450), cls, 0.9)
        for h in zones.update(i / 30.0, vip, [_e("fused", 6.0, det=det, x=1.0, consistent=True)]).hazards:
            ids.add(h.id)
            assert h.class_name == "bicycle"  # the majority class
    assert len(ids) == 1
    assert class_family("bicycle") == class_family("motorcycle") != class_family("car")


def test_nearest_lateral_uses_the_box_extent():
    assert nearest_lateral((-0.5, 0.7), 0.1, 0.0) == 0.0  # the path runs through the object
    right = nearest_lateral((1.0, 3.0), 2.0, 0.0)
    assert 1.0 < right < 2.0  # nearer than its centre, not farther than its near edge
    left = nearest_lateral((-3.0, -1.0), -2.0, 0.0)
    assert -2.0 < left < -1.0
    assert nearest_lateral(None, 1.7, 0.0) == 1.7


def test_eval_self_gate_rejects_truncated_and_posture_jumps():
    g = SelfReliability(reference_jump=0.25)
    W, H = 960, 720
    stand = Box(400, 100, 480, 300)  # aspect 2.5
    for i in range(10):
        assert g.check(i / 30, stand, W, H)
    assert not g.check(0.4, Box(400, 180, 480, 300), W, H)  # bent: aspect and height jump
    assert not g.check(0.5, Box(0, 100, 80, 300), W, H)  # cut by the frame edge


def test_the_vip_among_several_vests_is_the_dominant_one_before_any_track():
    v = lambda h: (Detection(Box(0, 0, 40, h), "vip_vest", 0.9), None)  # noqa: E731
    assert dominant_vest([v(130), v(40), v(27)]) == 0
    assert dominant_vest([v(40), v(40 * DOMINANT_RATIO)]) == 1
    assert dominant_vest([v(40), v(40 * DOMINANT_RATIO * 0.95)]) is None
    assert dominant_vest([v(100), v(60)]) is None  # not clearly the one in front: ambiguous
    assert dominant_vest([v(100)]) is None


# ---------------------------------------------------------------------- VIP reference and track identity

def test_vip_reference_is_the_vest_pair_moved_to_the_body_centre():
    from safety.zone_reference import VIP_HALF_DEPTH_M, vip_reference

    vip = Detection(BOX, "person", 0.9, is_vip=True)
    ests = [_e("regression", 3.8, det=vip), _e("geometric", 4.2, det=vip), _e("neo", 5.0, det=vip)]
    x, z = vip_reference(ests)
    assert x == 0.0 and z == pytest.approx(4.0 + VIP_HALF_DEPTH_M)
    # a vest cut by the frame edge reads too far: only the untruncated one counts
    _, z = vip_reference([_e("regression", 3.8, det=vip), _e("geometric", 6.0, det=vip, truncated=True)])
    assert z == pytest.approx(3.8 + VIP_HALF_DEPTH_M)
    # bending or sitting: the vest's shape no longer gives its distance; Neo reads the person's depth
    _, z = vip_reference(ests, reliable=False)
    assert z == pytest.approx(5.0 + VIP_HALF_DEPTH_M)
    assert vip_reference([_e("neo", float("nan"), det=vip)]) is None


def test_a_range_jump_on_the_same_box_keeps_the_track_and_one_outlier_is_held_back():
    from safety.zone_reference import VIP_HALF_DEPTH_M

    zones = HazardZones(ZonesConfig())
    vip = _e("regression", 3.0 - VIP_HALF_DEPTH_M, det=Detection(Box(450, 100, 510, 300), "person", 0.9, is_vip=True))
    det_box = Box(600, 300, 660, 420)
    ids, levels = set(), []
    # 2.0 m ahead of the VIP, then one frame whose range reads 1.6 m nearer (the box barely moves)
    for i, z in enumerate([5.0] * 6 + [3.4] + [5.0] * 6):
        upd = zones.update(i / 30, vip, [_e("fused", z, det=Detection(det_box, "car", 0.9), consistent=True)])
        ids.update(h.id for h in upd.hazards)
        levels += [h.level for h in upd.hazards]
    assert len(ids) == 1 and set(levels) == {"caution"}
    # a real move (the same jump two frames in a row) is taken as it is: imminent two frames later
    for i, z in enumerate([3.6, 3.6, 3.6]):
        upd = zones.update(1 + i / 30, vip, [_e("fused", z, det=Detection(det_box, "car", 0.9), consistent=True)])
    assert [h.level for h in upd.hazards] == ["imminent"] and {h.id for h in upd.hazards} == ids


def test_a_ghost_that_inherits_a_real_track_lets_it_clear():
    from safety.zone_evidence import SUPPORT_FRAMES
    from safety.zone_reference import VIP_HALF_DEPTH_M

    zones = HazardZones(ZonesConfig())
    vip = _e("regression", 3.0 - VIP_HALF_DEPTH_M, det=Detection(Box(450, 100, 510, 300), "person", 0.9, is_vip=True))
    box = Box(700, 580, 820, 690)
    t = 0.0
    for _ in range(10):  # a real bicycle 1 m ahead of the VIP: confident, estimators agreeing
        upd = zones.update(t, vip, [_e("fused", 4.0, det=Detection(box, "bicycle", 0.9), consistent=True)])
        t += 1 / 30
    assert [h.level for h in upd.hazards] == ["imminent"]
    # it has gone; a low-score ghost sits in its box, Geometric disagreeing with where its bottom is
    cleared_after = None
    for i in range(SUPPORT_FRAMES + 20):
        upd = zones.update(t, vip, [_e("fused", 4.0, det=Detection(box, "motorcycle", 0.3), consistent=False)])
        t += 1 / 30
        if not upd.hazards:
            cleared_after = i + 1
            break
    assert cleared_after is not None and cleared_after <= SUPPORT_FRAMES + ZonesConfig().clear_frames + 1


def test_a_cleared_ghost_track_is_not_raised_again_by_the_same_ghost():
    """The ghost stays on after the track cleared: it must not raise the track again (a cleared car track re-raised
    by a ghost 1 m from the VIP cued "car ahead, half a metre", `adversarial` seed 5, realistic)."""
    from safety.zone_evidence import SUPPORT_FRAMES
    from safety.zone_reference import VIP_HALF_DEPTH_M

    zones = HazardZones(ZonesConfig())
    vip = _e("regression", 3.0 - VIP_HALF_DEPTH_M, det=Detection(Box(450, 100, 510, 300), "person", 0.9, is_vip=True))
    box = Box(700, 580, 820, 690)
    t = 0.0
    for _ in range(10):
        zones.update(t, vip, [_e("fused", 4.0, det=Detection(box, "bicycle", 0.9), consistent=True)])
        t += 1 / 30
    kinds = []
    for _ in range(SUPPORT_FRAMES + 90):  # 3 s of the ghost after its support ran out
        upd = zones.update(t, vip, [_e("fused", 4.0, det=Detection(box, "motorcycle", 0.3), consistent=False)])
        kinds += [tr.kind for tr in upd.transitions]
        t += 1 / 30
    assert kinds.count("cleared") == 1 and "raised" not in kinds
    assert not upd.hazards
    # a supported observation of a real object in that box raises it again at once
    for _ in range(3):
        upd = zones.update(t, vip, [_e("fused", 4.0, det=Detection(box, "bicycle", 0.9), consistent=True)])
        t += 1 / 30
    assert [h.level for h in upd.hazards] == ["imminent"]


def test_a_ghost_that_inherits_a_caution_track_does_not_escalate_it():
    """A real car 2 m ahead of the VIP (caution) leaves the frame; a low-score ghost 1.2 m ahead of the VIP, within
    the match radius of the car's ground position, takes its track over. The frames that vote for imminent are the
    ghost's (`adversarial` seed 5, realistic: "car ahead left, one metre"): no escalation."""
    from safety.zone_reference import VIP_HALF_DEPTH_M

    zones = HazardZones(ZonesConfig())
    vip = _e("regression", 3.0 - VIP_HALF_DEPTH_M, det=Detection(Box(450, 100, 510, 300), "person", 0.9, is_vip=True))
    ghost_box = Box(360, 500, 447, 567)
    t = 0.0
    for _ in range(15):
        upd = zones.update(t, vip, [_e("fused", 5.0, det=Detection(Box(0, 380, 300, 600), "car", 0.9),
                                       consistent=True)])
        t += 1 / 30
    assert [h.level for h in upd.hazards] == ["caution"]
    car_id = upd.hazards[0].id
    levels, ids = set(), set()
    for _ in range(30):
        upd = zones.update(t, vip, [_e("fused", 4.2, det=Detection(ghost_box, "car", 0.25), consistent=False)])
        levels.update(h.level for h in upd.hazards)
        ids.update(h.id for h in upd.hazards)
        t += 1 / 30
    assert ids == {car_id}  # the ghost did inherit the car's track
    assert "imminent" not in levels
    # a real object there escalates it: confident readings, estimators agreeing
    for _ in range(3):
        upd = zones.update(t, vip, [_e("fused", 4.2, det=Detection(ghost_box, "car", 0.9), consistent=True)])
        t += 1 / 30
    assert [h.level for h in upd.hazards] == ["imminent"]


def test_a_whole_vehicle_is_placed_by_its_box_edge():
    # box edges at the near depth 1.0 and 3.0 m right of the path, centre 2.0 m
    assert nearest_lateral((1.0, 3.0), 2.0, 0.0, whole_vehicle=True) == 1.0
    assert nearest_lateral((-3.0, -1.0), -2.0, 0.0, whole_vehicle=True) == -1.0
    assert nearest_lateral((1.0, 3.0), 2.0, 0.0) == 1.5  # every other object: the extent at half width
    assert nearest_lateral((-0.5, 0.7), 0.1, 0.0, whole_vehicle=True) == 0.0


def test_box_reaches_side_within_the_detectors_edge_noise():
    assert Box(0, 300, 300, 500).reaches_side(960)
    assert Box(20, 300, 300, 500).reaches_side(960)  # 2 px + 8 % of 280 px = 24.4 px
    assert not Box(30, 300, 330, 500).reaches_side(960)
    assert Box(700, 300, 958, 500).reaches_side(960)
    assert not Box(300, 0, 500, 720).reaches_side(960)  # cut at the top and bottom only: its sides are its own


def _car_passing(cls: str, side_cut: bool) -> set[str]:
    """Levels raised for an object left of the path whose box edge at its near depth is 1.2 m from the path and
    whose box centre is 2.2 m from it, 0.5 m ahead of the VIP."""
    zones = HazardZones(ZonesConfig())
    vip = ObjectEstimate(Detection(Box(450, 200, 510, 500), "person", 0.95, is_vip=True), "neo", 3.0, 0.0,
                         (0.0, 0.0, 3.0))
    xv, zv = vip_reference(vip)
    det = Detection(Box(0 if side_cut else 40, 300, 300, 500), cls, 0.9)
    z = zv + 0.5
    car = ObjectEstimate(det, "fused", z, 0.0, (-2.2, 0.0, z), span_x=(-3.2, -1.2), consistent=True,
                         side_cut=side_cut)
    levels = set()
    for i in range(30):
        levels.update(h.level for h in zones.update(i / 30.0, vip, [car]).hazards)
    return levels


def test_a_whole_car_beside_the_path_is_imminent_where_a_cut_one_or_a_bicycle_is_not():
    """Issue 14: a whole car's box edge towards the path is its nearest point (or lies beyond it): the midpoint
    read cars 1.3 m beside the path too far and cued their imminent episodes late (`parked_cars`). A box cut by the
    frame's side keeps the midpoint: its near depth is at the cut side, so the edge there reads near."""
    assert "imminent" in _car_passing("car", side_cut=False)  # hypot(1.2, 0.5) = 1.3 m
    assert _car_passing("car", side_cut=True) == {"caution"}  # midpoint 1.7 m: hypot(1.7, 0.5) = 1.77 m
    assert _car_passing("bicycle", side_cut=False) == {"caution"}


def test_side_cut_is_set_by_perception_and_survives_the_flight_log():
    """The zones read `side_cut`; the flight log must carry it so a log replays the cues as flown."""
    import json

    from neo_flight.app.mission import _est
    from neo_flight.pipeline_scene import object_estimate
    from neo_flight.types import CameraIntrinsics
    from sim_sitl.cue_replay import estimates_of

    intr = CameraIntrinsics(960, 720, 546.0, 546.0, 480.0, 360.0)
    cut = object_estimate(Detection(Box(6, 300, 300, 500), "car", 0.9), "geometric", 4.0, intr)
    whole = object_estimate(Detection(Box(60, 300, 300, 500), "car", 0.9), "geometric", 4.0, intr)
    assert cut.side_cut and not whole.side_cut
    logged = json.loads(json.dumps([_est(cut), _est(whole)]))
    assert [e.side_cut for e in estimates_of(logged)] == [True, False]


def test_the_vips_walk_replays_as_the_mission_gave_it_to_the_zones():
    """The zones move their tracks by the VIP's ground speed (safety/zones.py) while following and the filter
    tracks the VIP on live telemetry (`zone_walk_speed`); a replay reads the speed the mission logged, and for older logs applies
    the same rule to the logged track, forming the speed as the filter does before `ground_speed` was logged:
    the relative rate plus the drone's forward speed (NED velocity turned by the yaw)."""
    from neo_flight.app.zone_walk import zone_walk_speed
    from neo_flight.types import Telemetry, VipTrack
    from sim_sitl.cue_replay import vip_speed_of

    def tel(link_ok):
        return Telemetry(1.0, True, "GUIDED", (0, 0, -1.5), 1.5, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 80.0, 0.0, link_ok)

    track = VipTrack(1.0, 3.0, 0.2, 0.01, "tracking", 0.1, ground_speed=1.2)
    assert zone_walk_speed(track, tel(True)) == 1.2
    assert zone_walk_speed(track, tel(False)) is None  # the drone's own speed is stale: so is the VIP's
    assert zone_walk_speed(track, tel(True), following=False) is None  # a take-off's climb moves every reading
    assert zone_walk_speed(track, None) is None
    assert zone_walk_speed(VipTrack(1.0, 3.0, 0.2, 0.01, "coasting", 0.6, ground_speed=1.2), tel(True)) is None
    assert zone_walk_speed(VipTrack(1.0, 3.0, 0.2, 0.01, "tracking", 0.1), tel(True)) is None  # NaN: unknown

    assert vip_speed_of({"vip_walk_mps": 1.1, "track": {"status": "coasting"}}) == 1.1
    assert vip_speed_of({"vip_walk_mps": None, "track": {"status": "tracking", "ground_speed": 1.0}}) is None
    north = {"velocity": [1.0, 0.0, 0.0], "attitude": [0.0, 0.0, 0.0], "link_ok": True}
    east = {"velocity": [0.0, 1.0, 0.0], "attitude": [0.0, 0.0, math.pi / 2], "link_ok": True}
    assert vip_speed_of({"track": {"status": "tracking", "rate": 0.2, "ground_speed": 1.1}, "telemetry": north}) == 1.1
    assert vip_speed_of({"track": {"status": "tracking", "rate": 0.2}, "telemetry": north}) == pytest.approx(1.2)
    assert vip_speed_of({"track": {"status": "tracking", "rate": 0.2}, "telemetry": east}) == pytest.approx(1.2)
    assert vip_speed_of({"track": {"status": "coasting", "rate": 0.2}, "telemetry": north}) is None
    assert vip_speed_of({"track": {"status": "tracking", "rate": 0.2}, "telemetry": north}, following=False) is None
    assert vip_speed_of({"track": {"status": "tracking", "rate": 0.2}, "telemetry": {**north, "link_ok": False}}) is None
    assert vip_speed_of({"track": None, "telemetry": None}) is None
