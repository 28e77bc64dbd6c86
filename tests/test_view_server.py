"""The ground view's server with a real HTTP client on loopback: snapshot, stream, STOP and its refusals."""
from __future__ import annotations

import json
import math
import socket
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

pytest.importorskip("aiohttp", reason="the ground view needs aiohttp (pip install 'neo-flight[view]')")

from neo_flight.app import StepResult  # noqa: E402
from neo_flight.config import FlightConfig  # noqa: E402
from neo_flight.types import (  # noqa: E402
    Box, Cue, Detection, Frame, Hazard, ObjectEstimate, SceneEstimate, Telemetry, VelocityCommand, VipTrack,
)
from neo_flight.view import LiveFeed, ViewError, ViewServer, parse_view_address  # noqa: E402
from safety.stop import StopInput  # noqa: E402

W, H = 640, 480


def _step(t: float, i: int, distance: float = 3.0, yaw: float = 0.0) -> tuple[Frame, StepResult]:
    """One frame as the mission produces it: VIP ahead at `distance`, a car caution hazard 2 m ahead-left of them."""
    image = np.full((H, W, 3), 90, np.uint8)
    cv2.rectangle(image, (280, 150), (360, 400), (40, 200, 240), -1)
    vip = Detection(Box(280, 150, 360, 400), "person", 0.9, is_vip=True, track_id=1)
    car = Detection(Box(60, 220, 200, 330), "car", 0.8)
    scene = SceneEstimate(
        t=t, frame_index=i, vip=vip,
        vip_estimates=(ObjectEstimate(vip, "regression", distance, 0.0, (0.0, 0.0, distance)),),
        obstacles=(ObjectEstimate(car, "neo", 5.0, -0.4, (-2.0, 0.0, 5.0)),), latency=0.04)
    track = VipTrack(t, distance, 0.0, 0.01, "tracking", 0.0, bearing=0.0)
    tel = Telemetry(t, True, "GUIDED", (10.0, 5.0, -1.6), 1.6, (0.0, 0.0, 0.0), (0.0, 0.0, yaw), 76.0, 0.2, True,
                    battery_voltage=11.46)
    hz = Hazard(7, "car", "caution", math.hypot(-2.0, 2.0), "left", t - 1, t, lateral=-2.0, ahead=2.0)
    cues = [Cue(t, "car ahead left, three metres", "hazard", "caution", 7)] if i == 1 else []
    cmd = VelocityCommand(0.2, 0.0, 0.0, 0.0, t=t)
    result = StepResult(t, "follow", "VIP tracked", "follow", scene, track, cmd, cmd, [hz], cues, tel, [])
    return Frame(image, t, i), result


@pytest.fixture
def served():
    stop = StopInput(FlightConfig().safety.supervisor, endpoint=None)
    feed = LiveFeed(FlightConfig())
    server = ViewServer(feed, "127.0.0.1", 0, on_stop=lambda src: stop.request(src, "stop")).start()
    try:
        yield feed, server, stop
    finally:
        server.close()
        stop.close()


def _base(server) -> str:
    return f"http://127.0.0.1:{server.port}"


def _get_json(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        assert r.headers["Content-Type"].startswith("application/json")
        return json.loads(r.read())


def _post(url: str, headers: dict | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(url, data=b"", method="POST", headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_page_and_its_files_are_served_without_external_resources(served):
    _, server, _ = served
    with urllib.request.urlopen(_base(server) + "/", timeout=5) as r:
        html = r.read().decode()
        assert r.headers["X-Frame-Options"] == "DENY"
    assert "/static/view.js" in html and "/static/view.css" in html and 'id="stop"' in html
    for name in ("view.js", "view.css"):
        with urllib.request.urlopen(f"{_base(server)}/static/{name}", timeout=5) as r:
            text = r.read().decode()
        assert "http://" not in text and "https://" not in text, f"{name} must not load anything from outside"
    assert "https://" not in html and "http://" not in html


def test_state_is_the_newest_snapshot_with_positions(served):
    feed, server, _ = served
    before = _get_json(_base(server) + "/api/state")
    assert before["state"] == "waiting" and before["t"] is None
    for i in range(3):
        feed(*_step(100.0 + 0.2 * i, i, distance=3.0 + 0.1 * i), 0.002)
    s = _get_json(_base(server) + "/api/state")
    for key in ("t", "state", "reason", "vip_distance_m", "battery", "link_ok"):
        assert key in s
    assert s["t"] == pytest.approx(100.4) and s["state"] == "follow" and s["vip_distance_m"] == pytest.approx(3.2)
    assert s["battery"] == 76.0 and s["link_ok"] is True and s["latency_s"] == pytest.approx(0.04)
    assert s["battery_voltage_v"] == pytest.approx(11.46)  # the pack voltage the supervisor watches, shown beside %
    # drone at (10, 5) facing north, VIP 3.2 m ahead; the car 2 m ahead of the VIP and 2 m to their left
    assert (s["drone"]["n"], s["drone"]["e"]) == (10.0, 5.0)
    assert s["vip"]["n"] == pytest.approx(13.2) and s["vip"]["e"] == pytest.approx(5.0)
    (hz,) = s["hazards"]
    assert (hz["class"], hz["level"]) == ("car", "caution")
    assert hz["n"] == pytest.approx(15.2) and hz["e"] == pytest.approx(3.0)
    assert len(s["track"]["drone"]) == 3 and len(s["distance_history"]) == 3
    assert [c["text"] for c in s["cues"]] == ["car ahead left, three metres"]
    assert s["band_m"] == [2.0, 4.0] and s["rings_m"] == [1.5, 5.5]
    assert s["stop"] == {"enabled": True, "requested": False}


def _read_parts(resp, n: int, timeout: float = 10.0) -> list[bytes]:
    """The first `n` JPEG parts of a multipart stream."""
    parts, buf, t0 = [], b"", time.monotonic()
    while len(parts) < n and time.monotonic() - t0 < timeout:
        buf += resp.read1(65536)
        while b"\r\n\r\n" in buf:
            head, rest = buf.split(b"\r\n\r\n", 1)
            length = int(next(line.split(b":")[1] for line in head.split(b"\r\n") if line.lower().startswith(b"content-length")))
            if len(rest) < length + 2:
                break
            parts.append(rest[:length])
            buf = rest[length + 2:]
    return parts


def test_stream_is_multipart_mjpeg_of_the_annotated_camera(served):
    feed, server, _ = served
    feed(*_step(100.0, 0))
    with urllib.request.urlopen(_base(server) + "/api/stream?fps=20&width=320", timeout=5) as r:
        assert r.headers["Content-Type"].startswith("multipart/x-mixed-replace; boundary=")
        first = _read_parts(r, 1)
        feed(*_step(100.2, 1))  # a new snapshot: a new part
        second = _read_parts(r, 1)
    assert first and second and first[0] != second[0]
    img = cv2.imdecode(np.frombuffer(second[0], np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3), "the stream honours ?width= and keeps the camera's aspect"
    raw = cv2.resize(_step(100.2, 1)[0].image, (320, 240), interpolation=cv2.INTER_AREA)
    assert np.abs(img.astype(int) - raw.astype(int)).mean() > 3, "the picture is annotated, not the raw frame"


def test_stop_without_token_or_cross_origin_is_refused(served):
    _, server, stop = served
    url = _base(server) + "/api/stop"
    assert _post(url)[0] == 403
    assert _post(url, {"X-Stop-Token": "not-the-token"})[0] == 403
    assert _post(url + "?token=wrong")[0] == 403
    good = {"X-Stop-Token": server.token}
    assert _post(url, {**good, "Origin": "http://evil.example"})[0] == 403
    assert _post(url, {**good, "Origin": "null"})[0] == 403
    assert _post(url, {**good, "Sec-Fetch-Site": "cross-site"})[0] == 403
    with pytest.raises(urllib.error.HTTPError) as exc:  # STOP is a POST: a link or an <img> cannot trigger it
        urllib.request.urlopen(f"{url}?token={server.token}", timeout=5)
    assert exc.value.code == 405
    assert not stop.stopped and server.refused == 6


@pytest.mark.parametrize("how", ["header", "query"])
def test_stop_with_token_reaches_the_stop_input(served, how):
    feed, server, stop = served
    url = _base(server) + "/api/stop"
    same_origin = {"Origin": _base(server), "Sec-Fetch-Site": "same-origin"}
    if how == "header":
        status, body = _post(url, {"X-Stop-Token": server.token, **same_origin})
    else:
        status, body = _post(f"{url}?token={server.token}", same_origin)
    assert status == 200 and body["ok"] is True
    req = stop.poll()
    assert req is not None and req.source.startswith("web 127.0.0.1") and req.command == "stop"
    assert _get_json(_base(server) + "/api/state")["stop"]["requested"] is True


def test_a_stalled_browser_never_holds_up_publishing_or_other_browsers(served):
    import threading

    feed, server, _ = served
    feed(*_step(100.0, 0))
    stalled = socket.create_connection(("127.0.0.1", server.port))
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b"GET /api/stream?fps=30&width=1920&quality=95 HTTP/1.1\r\nHost: x\r\n\r\n")  # never read
    published = []

    def mission() -> None:  # publishes at 60 Hz whatever the browsers do
        for i in range(1, 91):
            feed(*_step(100.0 + i / 60, i))
            published.append(i)
            time.sleep(1 / 60)

    try:
        t0 = time.monotonic()
        while server.stream_clients < 1 and time.monotonic() - t0 < 5:
            time.sleep(0.02)
        assert server.stream_clients == 1
        th = threading.Thread(target=mission)
        th.start()
        with urllib.request.urlopen(_base(server) + "/api/stream?fps=20", timeout=5) as r:
            parts = _read_parts(r, 3, timeout=5)
        s = _get_json(_base(server) + "/api/state")
        th.join(10)
        assert len(parts) == 3 and len(set(parts)) == 3, "the other browser still gets fresh pictures"
        assert s["t"] > 100.0 and len(published) == 90
        assert feed.frame_time_stats()["frame"]["n"] == 91
    finally:
        stalled.close()


@pytest.mark.parametrize("value, expected", [
    ("", ("127.0.0.1", 8765)), ("9000", ("127.0.0.1", 9000)), ("0.0.0.0:8765", ("0.0.0.0", 8765)),
    ("[::1]:8001", ("::1", 8001)), ("drone.local", ("drone.local", 8765)),
])
def test_view_address(value, expected):
    assert parse_view_address(value) == expected


@pytest.mark.parametrize("value", ["0.0.0.0:http", "70000", "[::1:80", ":80"])
def test_bad_view_address_says_how(value):
    with pytest.raises(ViewError, match="--view"):
        parse_view_address(value)


def test_port_in_use_is_a_clear_error(served):
    _, server, _ = served
    with pytest.raises(ViewError, match="pick another"):
        ViewServer(LiveFeed(), "127.0.0.1", server.port).start()


def test_a_pack_voltage_not_reported_is_shown_as_unknown():
    """Tello and autopilots without a battery monitor report no voltage: the view says None, not NaN or 0."""
    from neo_flight.view.state import EMPTY_STATE, build_state

    assert EMPTY_STATE["battery_voltage_v"] is None
    tel = {"battery": 60.0, "battery_voltage": float("nan"), "link_ok": True}
    assert build_state({"t": 1.0, "telemetry": tel}, [], [])["battery_voltage_v"] is None
    assert build_state({"t": 1.0, "telemetry": {**tel, "battery_voltage": 11.1}}, [], [])["battery_voltage_v"] == 11.1
