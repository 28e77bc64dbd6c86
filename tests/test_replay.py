"""`neo-flight replay LOG`: summary, plots and annotated video from a hand-built flight log."""
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from neo_flight.cli import main
from neo_flight.recorder import FlightRecorder, FrameSaver
from video_frames import read_video_frames

ROOT = Path(__file__).resolve().parents[1]
FPS = 10.0
W, H = 320, 240
FX = 300.0  # px: the synthetic camera's focal length
VIP_HEIGHT = 1.7
#: (state, frames, reason): the scripted flight, 6 s at 10 FPS.
SCRIPT = [
    ("preflight", 5, "waiting for the VIP"),
    ("takeoff", 5, "VIP at 3.1 m: taking off"),
    ("acquire", 5, "climbing to follow height"),
    ("follow", 30, "VIP tracked"),
    ("hold", 5, "VIP lost for 0.5 s"),
    ("land", 5, "VIP lost for 5.0 s: landing"),
    ("landed", 5, "touchdown"),
]
#: Estimator biases (estimate - truth), so the expected signed errors (true - estimated) are their negatives.
BIAS = {"regression": 0.05, "neo": -0.10, "geometric": 0.20}
CAR = {"id": 1, "class": "car", "north": 4.0, "east": -2.0, "height": 1.5}
HAZARD_CUE_FRAME = 25
ERRORS = {30: ["perception: corrupt frame"], 31: ["link: no ack"], 40: ["perception: corrupt frame"]}


def _box(x_cam, z, height, y_bottom=1.5):
    """Pinhole box of an object standing on the ground (camera 1.5 m above it), frame pixels."""
    cx, cy = W / 2, H / 2
    u = cx + FX * x_cam / z
    half_w = FX * 0.25 * height / z
    v2 = cy + FX * y_bottom / z
    v1 = v2 - FX * height / z
    return [u - half_w, max(0.0, v1), u + half_w, min(H - 1.0, v2)]


def _vip_distance(i):
    return 3.0 + 0.4 * math.sin(i / 6.0)


def make_records():
    """The frame records of the scripted flight (the VIP ahead of the drone, a car to the left)."""
    records, i, t0 = [], 0, 100.0
    for state, n, reason in SCRIPT:
        for k in range(n):
            t = t0 + i / FPS
            d = _vip_distance(i)
            flying = state in ("takeoff", "acquire", "follow", "hold", "land")
            seen = state in ("follow", "acquire")
            vip_box = _box(0.0, d, VIP_HEIGHT)
            car_z = CAR["north"] + d - 3.0
            car_box = _box(CAR["east"], car_z, CAR["height"])
            rec = {
                "type": "frame", "t": t, "frame": i, "capture_t": t - 0.02, "state": state, "reason": reason,
                "action": {"follow": "follow", "hold": "hold", "land": "land"}.get(state, "none"),
                "track": ({"t": t, "distance": d, "rate": 0.0, "variance": 0.01, "status": "tracking", "age": 0.0,
                           "nearest": d, "bearing": 0.0, "rejected": {}} if seen else
                          {"t": t, "distance": d, "rate": 0.0, "variance": 0.5, "status": "coasting", "age": 0.5,
                           "nearest": None, "bearing": 0.0, "rejected": {}} if state == "hold" else None),
                "command": {"vx": 0.4, "vy": 0.0, "vz": 0.0, "yaw_rate": 0.02, "t": t, "reason": ""}
                if state == "follow" else None,
                "guarded": {"vx": 0.3, "vy": 0.0, "vz": 0.0, "yaw_rate": 0.02, "t": t, "reason": "rate limited"}
                if state == "follow" else None,
                "hazards": [{"id": 7, "class_name": "car", "level": "caution", "distance_to_vip": 2.24, "side": "left",
                             "first_seen": t0 + 2.0, "last_seen": t, "lateral": -2.0, "ahead": car_z - d,
                             "in_corridor": True}] if state == "follow" else [],
                "cues": [],
                "telemetry": {"t": t, "armed": state not in ("preflight", "landed"), "mode": "GUIDED",
                              "altitude": 1.5 if flying else 0.0, "battery": 90.0 - i * 0.1},
                "errors": list(ERRORS.get(i, [])),
            }
            if k == 0 and state != "preflight":
                rec["cues"].append({"t": t, "text": f"now {state}", "kind": "state", "level": "info"})
            if i == HAZARD_CUE_FRAME:
                rec["cues"].append({"t": t, "text": "car ahead left, two metres", "kind": "hazard", "level": "caution"})
            if seen or state == "hold":
                vip = [{"method": m, "class": "person", "distance": d + b, "bearing": 0.0, "position": [0.0, 0.0, d + b],
                        "box": vip_box, "score": None, "track_id": 0, "is_vip": True} for m, b in BIAS.items()] if seen else []
                obst = [{"method": m, "class": "car", "distance": car_z + b, "bearing": -0.4,
                         "position": [CAR["east"], 0.0, car_z + b], "box": car_box, "score": None, "track_id": None,
                         "is_vip": False} for m, b in (("neo", 0.3), ("geometric", 0.6))]
                rec["estimates"] = {"vip": vip, "obstacles": obst}
                rec["recalibrated"] = i == 30
            rec["truth"] = {
                "vip_distance": d, "vip_distance_cam": d, "vip_visible": seen, "h_offset": -0.2, "h_target": -0.25,
                "h_band": [-1.0, 0.5], "drone": [i * 0.03, 0.0, -1.5 if flying else 0.0, 0.0], "vip": [i * 0.03 + d, 0.0],
                "airborne": flying, "collision": False, "setpoints": i * 2,
                "objects": [{"id": CAR["id"], "class": "car", "box": car_box, "distance_cam": car_z,
                             "distance_to_vip": 2.24, "is_vip": False, "ahead": car_z - d}],
                "world_objects": [{"id": CAR["id"], "class": "car", "position": [CAR["north"] + 3.0, CAR["east"]]}],
            }
            records.append(rec)
            i += 1
    return records


def _image(rec):
    """A synthetic camera frame: ground and sky gradient, the VIP and the car as filled boxes."""
    img = np.zeros((H, W, 3), np.uint8)
    img[: H // 2] = (200, 160, 120)
    img[H // 2:] = np.linspace(60, 120, H - H // 2, dtype=np.uint8)[:, None, None]
    for e in (rec.get("estimates") or {}).get("obstacles", [])[:1]:
        x1, y1, x2, y2 = (int(v) for v in e["box"])
        cv2.rectangle(img, (x1, y1), (x2, y2), (40, 40, 160), -1)
    vip = (rec.get("estimates") or {}).get("vip", [])
    if vip:
        x1, y1, x2, y2 = (int(v) for v in vip[0]["box"])
        cv2.rectangle(img, (x1, y1), (x2, y2), (0, 200, 255), -1)  # the vest
    return img


def write_flight(folder: Path, every: int = 1, truth: bool = True) -> tuple[Path, list[dict], int]:
    """flight.jsonl and frames/ under `folder`; returns (log path, records, frames saved)."""
    records = make_records()
    if not truth:
        for r in records:
            r.pop("truth")
    log = folder / "flight.jsonl"
    saver = FrameSaver(folder / "frames", every=every)
    with FlightRecorder(log, header={"scenario": "handmade", "seed": 3, "vehicle": "none"}) as rec:
        for r in records:
            rec.write(r)
            saver.save(r["frame"], _image(r))
    return log, records, saver.saved


@pytest.fixture()
def flight(tmp_path):
    return write_flight(tmp_path)


def test_summary_names_transitions_failsafes_cues_errors_and_errors_against_truth(flight, tmp_path, capsys):
    log, records, _ = flight
    out = tmp_path / "out"
    assert main(["replay", str(log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    n_frames = sum(n for _, n, _ in SCRIPT)
    duration = (n_frames - 1) / FPS
    assert f"duration {duration:.2f} s, {n_frames} frames" in text
    assert "final state landed, disarmed" in text
    t = 100.0
    for prev, (state, n, reason) in zip([None] + [s for s, _, _ in SCRIPT], SCRIPT):
        assert f"{t:8.2f} s  {prev or '-':>9s} -> {state:<9s} {reason}" in text
        t += n / FPS
    assert "failsafe events (2):" in text and "hold: VIP lost for 0.5 s" in text
    n_cues = len(SCRIPT) - 1 + 1
    assert f"cues ({n_cues}):" in text and "[hazard/caution] car ahead left, two metres" in text
    assert "errors: link 1, perception 2" in text
    assert "recalibrations: 1" in text
    summary = json.loads((out / "summary.json").read_text())
    err = summary["metrics"]["vip_distance_error_m"]
    for method, bias in BIAS.items():
        assert err[method]["median_signed"] == pytest.approx(-bias, abs=1e-9)
        assert err[method]["count"] == sum(n for s, n, _ in SCRIPT if s in ("follow", "acquire"))
    assert err["filtered"]["median_abs"] == pytest.approx(0.0, abs=1e-9)
    assert f"  regression {err['regression']['count']:13d}" in text
    assert summary["metrics"]["failsafe"]["outcome"] == "landed_disarmed"
    # every plot written
    for name in ("distance.png", "height.png", "trajectory.png", "timeline.png"):
        assert (out / name).stat().st_size > 1000
        assert cv2.imread(str(out / name)) is not None


def test_video_from_the_frames_beside_the_log(flight, capsys):
    log, records, saved = flight
    assert main(["replay", str(log), "--video", "--no-plots"]) == 0
    text = capsys.readouterr().out
    video = log.parent / "replay.mp4"
    assert f"video written: {video} ({saved} frames" in text
    frames = read_video_frames(video)
    assert len(frames) == saved == len(records)
    assert frames[0].shape == (H, W, 3)
    # the VIP box of a follow frame is outlined in the VIP colour (green) in the decoded video
    i = next(r["frame"] for r in records if r["state"] == "follow")
    x1, y1, x2, y2 = (int(v) for v in records[i]["estimates"]["vip"][0]["box"])
    edge = frames[i][(y1 + y2) // 2, max(0, x1 - 2):x1 + 3].astype(int)
    assert np.any((edge[:, 1] > edge[:, 2] + 60) & (edge[:, 1] > edge[:, 0] + 60))
    # and the annotation really is drawn: the video differs from the raw recorded frame
    raw = cv2.imread(str(log.parent / "frames" / f"{i:06d}.jpg"))
    assert np.abs(frames[i].astype(int) - raw).mean() > 1.0


def test_video_with_every_other_frame_recorded_and_an_explicit_frames_folder(tmp_path, capsys):
    log, records, saved = write_flight(tmp_path / "flight", every=2)
    frames_dir = tmp_path / "elsewhere"
    (tmp_path / "flight" / "frames").rename(frames_dir)
    out = tmp_path / "out"
    assert main(["replay", str(log), "--frames", str(frames_dir), "--out", str(out), "--no-plots",
                 "--codec", "mp4v"]) == 0
    text = capsys.readouterr().out
    assert saved == math.ceil(len(records) / 2)
    assert f"({saved} frames, mp4v) ({len(records) - saved} records had no recorded frame)" in text
    frames = read_video_frames(out / "replay.mp4")
    assert len(frames) == saved and frames[0].shape == (H, W, 3)
    cap = cv2.VideoCapture(str(out / "replay.mp4"))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(FPS / 2, rel=0.01)  # from the recorded capture times
    cap.release()


def test_missing_frames_folder_is_a_clear_error(flight, capsys):
    log, _, _ = flight
    missing = log.parent / "nope"
    assert main(["replay", str(log), "--video", "--frames", str(missing), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "frames" in err


def test_frames_folder_without_matching_images_is_a_clear_error(flight, tmp_path, capsys):
    log, _, _ = flight
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["replay", str(log), "--frames", str(empty), "--no-plots"]) == 2
    assert str(empty) in capsys.readouterr().err


def test_truncated_last_line_is_tolerated(flight, capsys):
    log, records, _ = flight
    with open(log, "a", encoding="utf-8") as fh:
        fh.write('{"type": "frame", "t": 200.0, "fra')
    assert main(["replay", str(log), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "last record was truncated" in text
    assert f"{len(records)} frames" in text


def test_log_without_truth_has_no_truth_section(tmp_path, capsys):
    log, _, _ = write_flight(tmp_path, truth=False)
    assert main(["replay", str(log), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "against ground truth" not in text
    assert "VIP distance [m]" in text and "filtered" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "metrics" not in summary
    n_seen = sum(n for s, n, _ in SCRIPT if s in ("follow", "acquire"))
    assert summary["vip_distance_m"]["neo"]["count"] == n_seen


def test_without_matplotlib_it_says_so_and_writes_the_rest(flight, tmp_path, capsys, monkeypatch):
    import neo_flight.flight_plots as fp

    monkeypatch.setattr(fp, "plots_available", lambda: False)
    log, _, _ = flight
    out = tmp_path / "out"
    assert main(["replay", str(log), "--out", str(out)]) == 0
    assert "matplotlib is not installed" in capsys.readouterr().out
    assert (out / "summary.json").exists() and not list(out.glob("*.png"))


def test_empty_or_missing_log_is_a_clear_error(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "absent.jsonl")]) == 2
    assert "absent.jsonl" in capsys.readouterr().err
    only_header = tmp_path / "h.jsonl"
    FlightRecorder(only_header).close()
    assert main(["replay", str(only_header)]) == 2
    assert "no frame records" in capsys.readouterr().err


def test_replay_as_a_subprocess(flight):
    log, records, saved = flight
    proc = subprocess.run([sys.executable, "-m", "neo_flight.cli", "replay", str(log), "--video", "--no-plots"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "acquire -> follow" in proc.stdout and "video written" in proc.stdout
    assert len(read_video_frames(log.parent / "replay.mp4")) == saved
