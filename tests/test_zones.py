"""HazardZones: bands, sides, persistence, hysteresis, identity, recall on noisy scripted sequences."""
import math

import numpy as np
import pytest

from neo_flight.config import ZonesConfig
from neo_flight.errors import InvalidInputError
from neo_flight.types import Box, Detection, ObjectEstimate
from safety.zone_reference import VIP_HALF_DEPTH_M
from safety.zones import CAUTION_RUN_FRAMES, MAX_WALK_SPEED_MPS, HazardZones, classify, walk_speed

_BOX_SEQ = iter(range(10**9))


def est(cls, x, z, method="neo", is_vip=False, box=None):
    """An estimate at camera-frame ground position (x right, z forward)."""
    if box is None:
        # a box of its own: unrelated detections do not overlap (the zones keep identity by overlap)
        i = next(_BOX_SEQ)
        box = Box(i * 47 % 900, i * 29 % 600, i * 47 % 900 + 20, i * 29 % 600 + 50)
    det = Detection(box, cls, 0.9, is_vip=is_vip)
    return ObjectEstimate(det, method, math.hypot(x, z), math.atan2(x, z), (x, 0.5, z))


def vip_at(z=3.0, x=0.0):
    """A VIP estimate whose body centre is at (x, z): the estimate reads the surface the camera sees,
    half a chest depth nearer along the line of sight (safety.zone_reference)."""
    k = 1.0 - VIP_HALF_DEPTH_M / math.hypot(x, z)
    return est("vip", x * k, z * k, is_vip=True)


# ---------------------------------------------------------------------- classify

def test_classify_edges_are_inclusive():
    assert classify(0.0) == "imminent"
    assert classify(1.5) == "imminent"
    assert classify(math.nextafter(1.5, 9)) == "caution"
    assert classify(5.5) == "caution"
    assert classify(math.nextafter(5.5, 9)) is None
    assert classify(2.0, bands=(2.0, 3.0)) == "imminent"
    assert classify(3.5, bands=ZonesConfig(imminent_m=1.0, caution_m=4.0)) == "caution"


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -0.1, "far"])
def test_classify_rejects_bad_distances(bad):
    with pytest.raises(InvalidInputError):
        classify(bad)


# ---------------------------------------------------------------------- geometry

def run_static(zones, obstacles_fn, frames=5, dt=0.1, vip=None):
    upd = None
    for i in range(frames):
        upd = zones.update(i * dt, vip or vip_at(), obstacles_fn())
    return upd


@pytest.mark.parametrize(
    "x, z, side",
    [(1.0, 3.8, "right"), (-1.0, 3.8, "left"), (0.2, 4.0, "ahead"), (-0.4, 4.2, "ahead")],
)
def test_side_relative_to_vip_heading(x, z, side):
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    upd = run_static(zones, lambda: [est("car", x, z, box=box)])
    (h,) = upd.hazards
    assert h.side == side
    assert h.level == "imminent"
    assert h.distance_to_vip == pytest.approx(math.hypot(x, z - 3.0))
    assert h.lateral == pytest.approx(x) and h.ahead == pytest.approx(z - 3.0)


def test_vip_position_is_used_not_the_drone():
    # The VIP walks 1 m right of the optical axis: the same obstacle is then ahead of them.
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    upd = run_static(zones, lambda: [est("car", 1.0, 4.0, box=box)], vip=vip_at(3.0, x=1.0))
    assert upd.hazards[0].side == "ahead"
    assert upd.hazards[0].distance_to_vip == pytest.approx(1.0)


@pytest.mark.parametrize("z", [2.9, 2.5, 1.5, 0.8])
def test_obstacles_behind_the_vip_are_not_hazards(z):
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    upd = run_static(zones, lambda: [est("person", 0.3, z, box=box)], frames=20)
    assert upd.hazards == []
    assert upd.behind == (1 if z - 3.0 < -0.2 else 0)


def test_corridor_reports_off_path_obstacles_as_caution_only():
    zones = HazardZones(ZonesConfig(corridor_width_m=2.0))
    box = Box(100, 100, 140, 180)
    upd = run_static(zones, lambda: [est("car", 1.3, 3.5, box=box)], frames=CAUTION_RUN_FRAMES + 1)
    (h,) = upd.hazards
    assert classify(h.distance_to_vip) == "imminent"  # by distance alone it would be
    assert h.level == "caution" and not h.in_corridor


def test_bad_positions_are_dropped_and_counted():
    zones = HazardZones()
    upd = zones.update(0.0, vip_at(), [est("car", float("nan"), 4.0), est("car", 0.0, 4.0)])
    assert upd.dropped == 1 and zones.stats["dropped"] == 1


def test_vip_detection_is_never_an_obstacle_and_method_is_preferred():
    zones = HazardZones(ZonesConfig(method="neo"))
    box = Box(100, 100, 140, 180)

    def obstacles():
        return [
            est("person", 0.0, 3.2, is_vip=True),  # the VIP's own box
            est("car", 0.0, 9.0, method="geometric", box=box),  # same detection, far by geometric
            est("car", 0.0, 4.0, method="neo", box=box),  # ... near by neo: neo wins
        ]

    upd = run_static(zones, obstacles)
    (h,) = upd.hazards
    assert h.class_name == "car" and h.distance_to_vip == pytest.approx(1.0)


# ---------------------------------------------------------------------- persistence

def test_one_noisy_frame_neither_raises_nor_clears():
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    seq = [9.0] * 5 + [3.8] + [9.0] * 5  # one frame at 0.8 m from the VIP
    for i, z in enumerate(seq):
        upd = zones.update(i * 0.1, vip_at(), [est("car", 0.0, z, box=box)])
        assert upd.hazards == [], f"frame {i} raised a hazard from a single noisy frame"
    for i in range(5):
        upd = zones.update(2 + i * 0.1, vip_at(), [est("car", 0.0, 4.0, box=box)])
    hid = upd.hazards[0].id
    upd = zones.update(3.0, vip_at(), [])  # one missed detection
    assert [h.id for h in upd.hazards] == [hid]
    kinds = []
    for i in range(6):
        upd = zones.update(3.1 + i * 0.1, vip_at(), [])
        kinds += [tr.kind for tr in upd.transitions]
    assert upd.hazards == [] and kinds == ["cleared"]


def test_vip_unseen_keeps_last_position_briefly_then_clears():
    zones = HazardZones(ZonesConfig(vip_hold_s=1.0))
    box = Box(100, 100, 140, 180)
    for i in range(5):
        zones.update(i * 0.1, vip_at(), [est("car", 0.0, 4.0, box=box)])
    upd = zones.update(1.2, None, [est("car", 0.0, 4.0, box=box)])
    assert upd.vip_known and len(upd.hazards) == 1
    upd = zones.update(1.6, None, [est("car", 0.0, 4.0, box=box)])
    assert not upd.vip_known and upd.hazards == []
    assert [tr.kind for tr in upd.transitions] == ["cleared"]


# ---------------------------------------------------------------------- scripted noisy sequences

def scenario(seed, fps=10.0, seconds=14.0, noise=0.15, miss=0.1, clutter_per_frame=1):
    """A VIP walking at 1.2 m/s with the drone 3 m behind; static obstacles approach in the camera frame.

    Returns frames of (t, vip_estimate, obstacle_estimates, truth) where truth maps
    class -> true (lateral, ahead) for the real obstacles.
    """
    rng = np.random.default_rng(seed)
    speed = 1.2
    # (class, lateral offset from the VIP's path, distance ahead of the VIP at t=0)
    objects = [("car", 1.0, 9.0), ("bicycle", -0.3, 14.0), ("scooter", 2.5, 6.0), ("bench", -4.0, 11.0)]
    boxes = {c: Box(50 + 60 * i, 100, 90 + 60 * i, 200) for i, (c, _, _) in enumerate(objects)}
    frames = []
    for i in range(int(seconds * fps)):
        t = i / fps
        vip_xz = (rng.normal(0, 0.05), 3.0 + rng.normal(0, 0.1))
        vip = vip_at(vip_xz[1], vip_xz[0])
        obs, truth = [], {}
        for cls, lat, ahead0 in objects:
            ahead = ahead0 - speed * t
            truth[cls] = (lat, ahead)
            if rng.random() < miss:
                continue
            x, z = lat + rng.normal(0, noise), 3.0 + ahead + rng.normal(0, noise)
            obs.append(est(cls, x, z, box=boxes[cls]))
        for _ in range(clutter_per_frame):  # one-frame false detections anywhere in view near the VIP
            obs.append(est("person", rng.uniform(-4, 4), rng.uniform(3.0, 9.0)))
        frames.append((t, vip, obs, truth))
    return frames


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_recall_of_every_true_imminent_hazard_within_half_a_second(seed):
    zones = HazardZones()
    frames = scenario(seed)
    onsets: dict[str, float] = {}
    imminent_at: dict[str, list[float]] = {}
    for t, vip, obs, truth in frames:
        upd = zones.update(t, vip, obs)
        for cls, (lat, ahead) in truth.items():
            # Ground truth, independent of the code under test: on/ahead of the VIP within 1.5 m.
            if ahead >= 0 and math.hypot(lat, ahead) <= 1.5 and cls not in onsets:
                onsets[cls] = t
        for h in upd.hazards:
            if h.level == "imminent":
                imminent_at.setdefault(h.class_name, []).append(t)
    assert set(onsets) == {"car", "bicycle"}  # the scooter (2.5 m off) and bench never come that close
    for cls, t0 in onsets.items():
        hits = [t for t in imminent_at.get(cls, []) if t0 - 0.3 <= t <= t0 + 0.5]
        assert hits, f"{cls}: truly imminent at t={t0:.1f} s but not raised imminent within 0.5 s"
    assert "scooter" not in imminent_at and "bench" not in imminent_at


def count_clutter_alarms(config, seed, caution_run_frames=CAUTION_RUN_FRAMES):
    zones = HazardZones(config, caution_run_frames=caution_run_frames)
    alarms = set()
    for t, vip, obs, truth in scenario(seed):
        upd = zones.update(t, vip, obs)
        alarms.update(tr.hazard.id for tr in upd.transitions
                      if tr.kind == "raised" and tr.hazard.class_name == "person")
    return len(alarms)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_false_alarms_on_clutter_are_counted_and_cut_by_persistence(seed):
    # One false "person" per frame anywhere in view: without persistence each in-band one is an alarm.
    baseline = count_clutter_alarms(ZonesConfig(enter_k=1, enter_n=1), seed, caution_run_frames=1)
    persistent = count_clutter_alarms(ZonesConfig(), seed)
    assert baseline > 40
    # Measured: 2-7 alarms against 51-64 (seeds 0-3): chance alignments of clutter within the gate.
    assert persistent <= 0.15 * baseline, f"{persistent} clutter alarms vs {baseline} without persistence"


def test_same_car_stays_one_hazard_while_approaching():
    zones = HazardZones()
    ids = set()
    for t, vip, obs, truth in scenario(7, clutter_per_frame=0):
        for h in zones.update(t, vip, obs).hazards:
            if h.class_name == "car" and h.ahead > 0:
                ids.add(h.id)
    assert len(ids) == 1


@pytest.mark.parametrize("edge", [1.5, 5.5])
def test_no_chatter_across_a_band_edge(edge):
    rng = np.random.default_rng(11)
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    raw_levels, transitions, ids = [], [], set()
    for i in range(300):
        d = edge + rng.normal(0, 0.08)
        raw_levels.append(classify(d))
        upd = zones.update(i / 30, vip_at(), [est("car", 0.0, 3.0 + d, box=box)])
        transitions += [tr.kind for tr in upd.transitions]
        ids.update(h.id for h in upd.hazards)
    raw_flips = sum(a != b for a, b in zip(raw_levels, raw_levels[1:]))
    assert raw_flips > 50  # the noise really straddles the edge
    assert len(ids) == 1
    # At most: raised (caution), then one escalation to imminent at the 1.5 m edge; nothing after.
    assert transitions in (["raised"], ["raised", "escalated"]), transitions


def test_leaving_a_band_needs_the_hysteresis_margin():
    zones = HazardZones()
    box = Box(100, 100, 140, 180)
    for i in range(5):
        zones.update(i * 0.1, vip_at(), [est("car", 0.0, 4.0, box=box)])  # 1.0 m: imminent
    for i in range(10):
        upd = zones.update(1 + i * 0.1, vip_at(), [est("car", 0.0, 3.0 + 1.65, box=box)])  # inside 1.5 + 0.2
    assert upd.hazards[0].level == "imminent"
    for i in range(10):
        upd = zones.update(2 + i * 0.1, vip_at(), [est("car", 0.0, 3.0 + 1.8, box=box)])
    assert upd.hazards[0].level == "caution"
    assert [tr.kind for tr in upd.transitions] == [] and zones.stats["raised"] == 1


# ---------------------------------------------------------------------- the VIP's own walk

def _walk_towards_static_car(vip_speed, speed=1.2, dt=1.0 / 15.0, frames=40, delay=0.2):
    """A drone following a VIP who walks at `speed` towards a car 1 m to the right of the path, static in the
    world (the camera keeps the VIP 3 m ahead, so the car's camera-frame depth falls at `speed`); noise-free.
    Returns (hazard distance, true distance at the frame's capture) per frame once a hazard is up."""
    zones = HazardZones()
    box = Box(600, 300, 700, 380)  # one box throughout: identity by overlap
    out = []
    for i in range(frames):
        capture = i * dt
        z = 9.0 - speed * capture
        upd = zones.update(capture + delay, vip_at(), [est("car", 1.0, z, box=box)],
                           capture_t=capture, vip_speed_mps=vip_speed)
        if upd.hazards:
            out.append((upd.hazards[0].distance_to_vip, math.hypot(1.0, z - 3.0)))
    return out


def test_tracks_move_with_the_vips_walk_so_smoothing_does_not_lag_it():
    moved = _walk_towards_static_car(vip_speed=1.2)
    unmoved = _walk_towards_static_car(vip_speed=None)
    assert moved and unmoved
    # moved by the walk, the smoothed position of a static object is its measured one at every capture
    assert max(abs(d - truth) for d, truth in moved) < 1e-9
    # not moved, the smoothing's memory (ALPHA 0.35) lags the walk: (1 - ALPHA) / ALPHA frames of 8 cm
    lag = unmoved[-1][0] - unmoved[-1][1]
    assert lag > 0.1


@pytest.mark.parametrize("given, used", [(None, 0.0), (float("nan"), 0.0), ("fast", 0.0), (-0.8, 0.0),
                                         (1.3, 1.3), (9.0, MAX_WALK_SPEED_MPS)])
def test_walk_speed_is_never_negative_nor_beyond_a_brisk_walk(given, used):
    assert walk_speed(given) == used
