"""`neo-flight fly --dry-run` end to end: a rendered video of a VIP in a vest as the camera, the
simulated MAVLink vehicle in real time on loopback as the autopilot, the vest detector as perception.
Nothing is mocked; the run is a few seconds of wall time."""
from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import yaml

from neo_flight.geometry import camera_intrinsics
from sim_sitl.mavlink_vehicle import MavlinkVehicle
from sim_sitl.render import DronePose, Renderer
from sim_sitl.scenario import load_scenario


def _render_clip(path, n=45):
    sc = load_scenario("default")
    intr = camera_intrinsics(sc.camera)
    renderer = Renderer(intr, depth_size=(256, 80))
    world = sc.world_model(0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (intr.width, intr.height))
    assert writer.isOpened()
    for i in range(n):
        st = world.at(0.0)  # the VIP stands at the start, as they do before take-off
        img = renderer.render(i / 30.0, DronePose((-3.0, 0.0, -1.5), 0.0), st, rgb=True).image
        writer.write(img)
    writer.release()


def test_fly_dry_run_connects_perceives_and_never_arms(tmp_path):
    clip = tmp_path / "vip.avi"
    _render_clip(clip)
    veh = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.2)
    veh.start()
    try:
        cfg = {
            "camera": {"source": str(clip)},
            "link": {"url": f"udpout:127.0.0.1:{veh.port}", "connect_timeout_s": 10.0},
            "safety": {"supervisor": {"stop_endpoint": "udp:127.0.0.1:0", "stop_key": False},
                       "cues": {"speech": False}},
            "recorder": {"save_frames": True},
        }
        cfg_path = tmp_path / "flight.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        out = tmp_path / "out"
        proc = subprocess.run(
            [sys.executable, "-m", "neo_flight.cli", "fly", "--config", str(cfg_path), "--dry-run",
             "--out", str(out), "--max-seconds", "3"],
            capture_output=True, text=True, timeout=120,
        )
        assert "connecting to mavlink" in proc.stdout, proc.stdout + proc.stderr
        assert not veh.state.armed, "a dry run must never arm"
        assert veh.stats.setpoints == 0, "a dry run must never send setpoints"
    finally:
        veh.close()
    records = [json.loads(line) for line in (out / "flight.jsonl").read_text().splitlines()]
    frames = [r for r in records if r.get("type") == "frame"]
    assert frames, proc.stdout + proc.stderr
    seen = [r for r in frames if r.get("estimates") and r["estimates"]["vip"]]
    assert seen, "the vest detector never found the VIP in the rendered clip"
    # the regression is uncalibrated here, but geometric on the vest is physics: ~2.9 m
    geo = [e["distance"] for r in seen for e in r["estimates"]["vip"] if e["method"] == "geometric"]
    assert geo and 2.4 < float(np.median(geo)) < 3.4
    # frame times and the mission's clock share one time base, so the VIP's track is live, not predicted
    # across the gap between a file's media time and the clock (which once left it "lost")
    statuses = [(r.get("track") or {}).get("status") for r in seen]
    assert "tracking" in statuses, statuses[:10]
    assert any((out / "frames").glob("*.jpg"))
