"""`neo-flight fly --dry-run --view` serves the flight and its STOP ends it through the stop input;
`neo-flight replay LOG --view` plays that log through the same page (frames or a blank frame, STOP off).

The camera is a rendered clip of the VIP in a vest, the autopilot the simulated MAVLink vehicle on
loopback, perception the real vest detector: nothing is mocked."""
from __future__ import annotations

import json
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest
import yaml

pytest.importorskip("aiohttp", reason="the ground view needs aiohttp (pip install 'neo-flight[view]')")

from neo_flight.geometry import camera_intrinsics  # noqa: E402
from neo_flight.recorder import read_log  # noqa: E402
from neo_flight.view import ReplayFeed  # noqa: E402
from neo_flight.view.frames import NO_FRAMES_NOTE, render_jpeg  # noqa: E402
from sim_sitl.mavlink_vehicle import MavlinkVehicle  # noqa: E402
from sim_sitl.render import DronePose, Renderer  # noqa: E402
from sim_sitl.scenario import load_scenario  # noqa: E402
from view_proc import CliProcess  # noqa: E402


def _render_clip(path, n=300):
    sc = load_scenario("default")
    intr = camera_intrinsics(sc.camera)
    renderer = Renderer(intr, depth_size=(256, 80))
    st = sc.world_model(0).at(0.0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (intr.width, intr.height))
    for i in range(n):
        writer.write(renderer.render(i / 30.0, DronePose((-3.0, 0.0, -1.5), 0.0), st, rgb=True).image)
    writer.release()


def _get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), ""


def _post_stop(base: str, token: str) -> int:
    req = urllib.request.Request(f"{base}/api/stop", data=b"", method="POST", headers={"X-Stop-Token": token})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def _split(url: str) -> tuple[str, str]:
    base, token = url.split("/?token=")
    return base, token


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A dry-run flight with --view, stopped from the page's STOP route; returns (out dir, what was seen)."""
    tmp = tmp_path_factory.mktemp("fly_view")
    clip = tmp / "vip.avi"
    _render_clip(clip)
    veh = MavlinkVehicle("udpin:127.0.0.1:0", time_to_ready=0.2)
    veh.start()
    cfg = {"camera": {"source": str(clip)},
           "link": {"url": f"udpout:127.0.0.1:{veh.port}", "connect_timeout_s": 10.0},
           "safety": {"supervisor": {"stop_endpoint": "udp:127.0.0.1:0", "stop_key": False}, "cues": {"speech": False}},
           "recorder": {"save_frames": True}}
    (tmp / "flight.yaml").write_text(yaml.safe_dump(cfg))
    out = tmp / "out"
    fly = CliProcess(["fly", "--config", str(tmp / "flight.yaml"), "--dry-run", "--out", str(out),
                      "--max-seconds", "30", "--view", "127.0.0.1:0"])
    seen: dict = {}
    try:
        base, token = _split(fly.url())
        t0 = time.monotonic()
        while time.monotonic() - t0 < 20:
            status, body, _ = _get(base + "/api/state")
            s = json.loads(body)
            if s.get("t") is not None and s.get("frame") is not None and s["frame"] > 10:
                break
            time.sleep(0.2)
        seen["state"] = s
        seen["frame"] = _get(base + "/api/frame.jpg?width=480")
        seen["stop_no_token"] = _post_stop(base, "")
        seen["stop"] = _post_stop(base, token)
        seen["rc"] = fly.proc.wait(60)
    finally:
        fly.close()
        veh.close()
    seen["output"] = fly.output
    return out, seen


def test_fly_view_serves_the_flight_and_its_stop_lands_through_the_stop_input(flown):
    out, seen = flown
    s = seen["state"]
    # a dry run sees the VIP and goes on to "takeoff", but never arms (the clip's VIP stands 2.8 m away)
    assert s["mode"] == "live" and s["state"] in ("preflight", "takeoff") and s["camera_note"] == "", seen["output"]
    assert s["link_ok"] is True and s["armed"] is False and s["stop"]["enabled"] is True
    status, body, ctype = seen["frame"]
    assert status == 200 and ctype == "image/jpeg"
    assert cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR).shape[1] == 480
    assert seen["stop_no_token"] == 403 and seen["stop"] == 200
    assert "stop requested by web 127.0.0.1" in seen["output"], seen["output"]
    frames = [r for r in read_log(out / "flight.jsonl") if r.get("type") == "frame"]
    assert any("operator_stop" in str(r.get("reason")) for r in frames), "STOP reached the supervisor"
    assert frames[-1]["t"] - frames[0]["t"] < 25, "the flight ended on STOP, not on --max-seconds"
    assert "mission frame time with 0 browser(s) watching" in seen["output"]


def test_replay_feed_draws_on_saved_frames_or_a_blank_frame(flown):
    out, _ = flown
    records = list(read_log(out / "flight.jsonl"))
    with_frames = ReplayFeed(records, out / "frames")
    t0, t1 = with_frames.t_range
    mid = 0.5 * (t0 + t1)
    cam = with_frames.camera(mid)
    assert cam.image is not None and cam.note == ""
    s = with_frames.state(mid)
    assert s["mode"] == "replay" and s["stop"]["enabled"] is False and s["t"] <= mid
    assert s["t_range"] == [t0, t1] and s["camera_note"] == ""
    blank = ReplayFeed(records, None)
    cam = blank.camera(mid)
    assert cam.image is None and cam.note == NO_FRAMES_NOTE and blank.state(mid)["camera_note"] == NO_FRAMES_NOTE
    img = cv2.imdecode(np.frombuffer(render_jpeg(cam, 640, 80), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[1] == 640


def test_replay_cli_serves_the_log_with_stop_disabled(flown):
    out, _ = flown
    proc = CliProcess(["replay", str(out / "flight.jsonl"), "--no-plots", "--view", "127.0.0.1:0"])
    try:
        base, token = _split(proc.url("replay"))
        status, body, _ = _get(base + "/api/state")
        s = json.loads(body)
        t0, t1 = s["t_range"]
        early = json.loads(_get(f"{base}/api/state?t={t0}")[1])
        late = json.loads(_get(f"{base}/api/state?t={t1}")[1])
        assert early["t"] == t0 and late["t"] == t1 and early["mode"] == "replay"
        status, body, ctype = _get(f"{base}/api/frame.jpg?t={t1}")
        assert status == 200 and ctype == "image/jpeg"
        assert _post_stop(base, token) == 409, "STOP is disabled in replay"
        assert _post_stop(base, "") == 403
        page = _get(base + "/")[1].decode()
        assert 'id="slider"' in page
        proc.interrupt()
        assert proc.wait_or_dump(20) == 0, proc.output
    finally:
        proc.close()
