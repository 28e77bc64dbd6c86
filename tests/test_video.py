"""Annotated camera video: drawing a flight-log record, MP4 writing (mp4v and H.264), frame saving."""
import cv2
import numpy as np
import pytest

from neo_flight.errors import InvalidInputError
from neo_flight.recorder import FrameSaver, frame_path, list_frames
from neo_flight.types import Box, Detection, ObjectEstimate, SceneEstimate, VelocityCommand, VipTrack
from neo_flight.video import (
    HAZARD_COLOURS, OBSTACLE_COLOUR, VIP_COLOUR, Annotator, MissionVideo, VideoWriteError, VideoWriter,
    annotate_frame, h264_available, record_from_step,
)
from video_frames import read_video_frames

W, H = 640, 480
VIP_BOX = (280.0, 200.0, 360.0, 440.0)
CAR_BOX = (40.0, 300.0, 200.0, 400.0)
BIKE_BOX = (430.0, 280.0, 520.0, 400.0)
PERSON_BOX = (560.0, 300.0, 600.0, 420.0)


def _est(method, cls, box, dist, pos, is_vip=False):
    return {"method": method, "class": cls, "distance": dist, "bearing": 0.0, "position": list(pos),
            "box": list(box), "score": None, "track_id": 0 if is_vip else None, "is_vip": is_vip}


def _record(cues=(), t=10.0, hazards=None):
    vip_pos = (0.0, 0.0, 3.0)
    car_pos, bike_pos, person_pos = (-2.0, 0.0, 3.5), (1.0, 0.0, 3.2), (2.5, 0.0, 8.0)
    ests_vip = [_est(m, "person", VIP_BOX, d, vip_pos, True)
                for m, d in (("regression", 3.02), ("neo", 3.1), ("geometric", 2.95))]
    obstacles = []
    for cls, box, pos in (("car", CAR_BOX, car_pos), ("bicycle", BIKE_BOX, bike_pos), ("person", PERSON_BOX, person_pos)):
        obstacles += [_est("neo", cls, box, pos[2], pos), _est("geometric", cls, box, pos[2] + 0.5, pos)]
    if hazards is None:
        # Positions relative to the VIP, as the zones compute them: car caution, bicycle imminent.
        hazards = [
            {"id": 3, "class_name": "car", "level": "caution", "distance_to_vip": 2.06, "side": "left",
             "first_seen": 9.0, "last_seen": t, "lateral": -2.0, "ahead": 0.5, "in_corridor": True},
            {"id": 4, "class_name": "bicycle", "level": "imminent", "distance_to_vip": 1.02, "side": "right",
             "first_seen": 9.5, "last_seen": t, "lateral": 1.0, "ahead": 0.2, "in_corridor": True},
        ]
    return {
        "type": "frame", "t": t, "frame": 100, "capture_t": t, "state": "follow", "reason": "VIP tracked",
        "action": "follow",
        "track": {"t": t, "distance": 3.04, "rate": 0.1, "variance": 0.01, "status": "tracking", "age": 0.0,
                  "nearest": 2.95, "bearing": 0.0, "rejected": {}},
        "command": {"vx": 0.5, "vy": 0.0, "vz": -0.1, "yaw_rate": 0.05, "t": t, "reason": ""},
        "guarded": {"vx": 0.3, "vy": 0.0, "vz": -0.1, "yaw_rate": 0.05, "t": t, "reason": "limited"},
        "hazards": hazards,
        "cues": list(cues),
        "telemetry": {"armed": True, "altitude": 1.6, "battery": 80.0},
        "errors": [],
        "estimates": {"vip": ests_vip, "obstacles": obstacles},
    }


def _grey():
    return np.full((H, W, 3), 128, np.uint8)


def _edge_colour(img, box):
    """The colour in the middle of a box's left edge (where no label sits)."""
    x1, y1, _, y2 = (int(v) for v in box)
    return tuple(int(c) for c in img[(y1 + y2) // 2, x1])


def test_boxes_are_coloured_by_role_and_hazard_band():
    src = _grey()
    out = annotate_frame(src, _record())
    assert np.all(src == 128), "the input image must not be drawn on"
    assert _edge_colour(out, VIP_BOX) == VIP_COLOUR
    assert _edge_colour(out, CAR_BOX) == HAZARD_COLOURS["caution"]
    assert _edge_colour(out, BIKE_BOX) == HAZARD_COLOURS["imminent"]
    assert _edge_colour(out, PERSON_BOX) == OBSTACLE_COLOUR


def test_without_hazards_every_obstacle_box_is_plain():
    out = annotate_frame(_grey(), _record(hazards=[]))
    for box in (CAR_BOX, BIKE_BOX, PERSON_BOX):
        assert _edge_colour(out, box) == OBSTACLE_COLOUR


def test_labels_hud_and_cue_are_drawn():
    plain = annotate_frame(_grey(), {"type": "frame", "t": 1.0})
    full = annotate_frame(_grey(), _record())
    # labels sit above each box, the command line at the bottom
    for box in (VIP_BOX, CAR_BOX):
        x1, y1 = int(box[0]), int(box[1])
        assert np.any(full[max(0, y1 - 40):y1 - 2, x1:x1 + 60] != 128)
    assert np.any(full[H - 30:H, :300] != plain[H - 30:H, :300])
    band = slice(int(H * 0.80) - 30, int(H * 0.80) + 10)
    with_cue = annotate_frame(_grey(), _record(cues=[{"t": 10.0, "text": "bicycle ahead right, one metre",
                                                     "kind": "hazard", "level": "imminent"}]))
    assert np.any(with_cue[band] != full[band])


def test_annotator_keeps_a_cue_on_screen_for_its_hold_time():
    cue = {"t": 10.0, "text": "landing", "kind": "state", "level": "warning"}
    ann = Annotator(cue_hold_s=2.0)
    spoken = ann(_grey(), _record(cues=[cue], t=10.0))
    later = ann(_grey(), _record(t=11.5))
    gone = ann(_grey(), _record(t=12.5))
    band = slice(int(H * 0.80) - 30, int(H * 0.80) + 10)
    assert np.array_equal(spoken[band], later[band])
    assert not np.array_equal(spoken[band], gone[band])


def test_annotate_rejects_a_non_image():
    with pytest.raises(InvalidInputError):
        annotate_frame(np.zeros((4,)), _record())
    # grey-scale input is accepted and comes back BGR
    assert annotate_frame(np.zeros((H, W), np.uint8), _record()).shape == (H, W, 3)


CODECS = ["mp4v"] + (["h264"] if h264_available() else [])


@pytest.mark.parametrize("codec", CODECS)
def test_video_writer_round_trip(tmp_path, codec):
    rng = np.random.default_rng(0)
    base = cv2.resize(rng.integers(0, 255, (12, 16, 3), dtype=np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST)
    written = [np.roll(base, 8 * i, axis=1) for i in range(12)]
    path = tmp_path / "sub" / "v.mp4"
    with VideoWriter(path, 10.0, (320, 240), codec=codec) as w:
        for img in written:
            w.write(img)
        assert w.codec == codec
    back = read_video_frames(path)
    assert len(back) == len(written)
    assert back[0].shape == (240, 320, 3)
    # lossy, but each frame must be the one written (and not its neighbour)
    for i in (0, 5, 11):
        own = np.abs(back[i].astype(int) - written[i]).mean()
        other = np.abs(back[i].astype(int) - written[(i + 3) % 12]).mean()
        assert own < 12 and own < other / 2


def test_video_writer_resizes_frames_of_another_size(tmp_path):
    with VideoWriter(tmp_path / "r.mp4", 5, (160, 120), codec="mp4v") as w:
        w.write(np.zeros((240, 320, 3), np.uint8))
        w.write(np.zeros((120, 160, 3), np.uint8))
    back = read_video_frames(tmp_path / "r.mp4")
    assert len(back) == 2 and back[0].shape == (120, 160, 3)


@pytest.mark.parametrize("codec", CODECS)
def test_video_writer_fails_clearly_when_it_cannot_open(tmp_path, codec):
    with pytest.raises(VideoWriteError, match=str(tmp_path)):
        VideoWriter(tmp_path, 10, (64, 48), codec=codec)  # a folder, not a file
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(VideoWriteError, match="folder"):
        VideoWriter(blocker / "v.mp4", 10, (64, 48), codec=codec)


def test_video_writer_rejects_bad_arguments(tmp_path):
    for kw in ({"fps": 0}, {"fps": float("nan")}, {"size": (0, 10)}, {"size": "big"}, {"codec": "xvid"}):
        args = {"path": tmp_path / "x.mp4", "fps": 10, "size": (64, 48), **kw}
        with pytest.raises(InvalidInputError):
            VideoWriter(**args)


def test_video_writer_refuses_writes_after_close(tmp_path):
    w = VideoWriter(tmp_path / "c.mp4", 10, (64, 48), codec="mp4v")
    w.close()
    with pytest.raises(VideoWriteError):
        w.write(np.zeros((48, 64, 3), np.uint8))


def test_mission_video_takes_step_results_and_never_raises(tmp_path):
    from neo_flight.app import StepResult

    det = Detection(Box(*VIP_BOX), "person", 0.9, is_vip=True, track_id=0)
    car = Detection(Box(*CAR_BOX), "car", 0.8)
    scene = SceneEstimate(
        t=1.0, frame_index=7,
        vip_estimates=(ObjectEstimate(det, "neo", 3.1, 0.0, (0.0, 0.0, 3.1)),),
        obstacles=(ObjectEstimate(car, "neo", 4.0, -0.4, (-2.0, 0.0, 3.5)),),
    )
    track = VipTrack(t=1.0, distance=3.05, rate=0.0, variance=0.01, status="tracking", age=0.0)
    cmd = VelocityCommand(0.2, 0.0, 0.0, 0.1, t=1.0)
    step = StepResult(1.0, "follow", "VIP tracked", "follow", scene, track, cmd, cmd)
    rec = record_from_step(step)
    assert rec["frame"] == 7 and rec["track"]["distance"] == pytest.approx(3.05)
    assert [e["class"] for e in rec["estimates"]["obstacles"]] == ["car"]
    with MissionVideo(tmp_path / "m.mp4", 10, (W, H)) as mv:
        mv.add(_grey(), step)
        mv.add(_grey(), _record())
        mv.add(np.zeros((3,)), step)  # a broken frame is dropped and counted
    assert mv.failed == 1
    back = read_video_frames(tmp_path / "m.mp4")
    assert len(back) == 2
    assert _edge_colour(annotate_frame(_grey(), rec), VIP_BOX) == VIP_COLOUR


def test_frame_saver_names_by_index_and_honours_every_and_quality(tmp_path):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    saver = FrameSaver(tmp_path / "frames", every=3, quality=90)
    paths = [saver.save(i, img) for i in range(10)]
    assert [i for i, p in enumerate(paths) if p is not None] == [0, 3, 6, 9]
    assert paths[3] == frame_path(tmp_path / "frames", 3)
    assert sorted(list_frames(tmp_path / "frames")) == [0, 3, 6, 9]
    assert saver.save(12, None) is None and saver.saved == 4
    back = cv2.imread(str(paths[0]))
    assert back.shape == img.shape
    low = FrameSaver(tmp_path / "low", quality=20)
    assert low.save(0, img).stat().st_size < paths[0].stat().st_size


def test_frame_saver_counts_failures_instead_of_raising(tmp_path):
    saver = FrameSaver(tmp_path / "frames")
    (tmp_path / "frames").rmdir()
    assert saver.save(0, np.zeros((8, 8, 3), np.uint8)) is None
    assert saver.failed == 1
    with pytest.raises(InvalidInputError):
        FrameSaver(tmp_path, every=0)
    with pytest.raises(InvalidInputError):
        FrameSaver(tmp_path, quality=101)
