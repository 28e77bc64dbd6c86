"""Camera drivers on real files and streams: a synthetic clip encoded (mp4v, MJPG, H.264) and read back."""
from __future__ import annotations

import socket
import threading
import time
from fractions import Fraction

import cv2
import numpy as np
import pytest

from drivers.camera import (
    Camera,
    CameraDisconnected,
    CameraStatus,
    EndOfStream,
    ImageFolderCamera,
    StreamCamera,
    TelloCamera,
    VideoFileCamera,
    open_camera,
    tello_stream_url,
)
from neo_flight.config import CameraConfig
from neo_flight.errors import CameraError
from neo_flight.geometry import camera_intrinsics

W, H, N, FPS = 320, 240, 20, 10.0


def synthetic(i: int) -> np.ndarray:
    """Frame i: a grey level that encodes i in a big block, and a square that moves."""
    img = np.full((H, W, 3), 40, np.uint8)
    img[20:120, 20:120] = 10 * i + 20
    x = 140 + 6 * i
    img[150:200, x:x + 40] = (0, 200, 255)
    return img


def frame_number(image: np.ndarray) -> int:
    return int(round((float(np.median(image[40:100, 40:100])) - 20) / 10))


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    out = {}
    for name, fourcc, ext in (("mp4v", "mp4v", ".mp4"), ("mjpg", "MJPG", ".avi")):
        path = d / f"clip_{name}{ext}"
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), FPS, (W, H))
        assert vw.isOpened(), f"OpenCV cannot write {fourcc}"
        for i in range(N):
            vw.write(synthetic(i))
        vw.release()
        out[name] = path
    av = pytest.importorskip("av")
    path = d / "clip_h264.mp4"
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=Fraction(int(FPS)))
        stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
        stream.options = {"preset": "ultrafast", "crf": "18"}
        for i in range(N):
            frame = av.VideoFrame.from_ndarray(synthetic(i), format="bgr24")
            for pkt in stream.encode(frame):
                container.mux(pkt)
        for pkt in stream.encode(None):
            container.mux(pkt)
    out["h264"] = path
    return out


@pytest.mark.parametrize("codec", ["mp4v", "mjpg", "h264"])
def test_video_file_reads_every_frame_in_order_then_end_of_stream(clips, codec):
    with VideoFileCamera(clips[codec]) as cam:
        assert isinstance(cam, Camera)
        frames = []
        with pytest.raises(EndOfStream):
            while True:
                frames.append(cam.read(timeout=1.0))
        assert cam.status is CameraStatus.END_OF_STREAM
        with pytest.raises(EndOfStream):
            cam.read()
    assert cam.status is CameraStatus.CLOSED
    assert [f.index for f in frames] == list(range(N))
    assert [frame_number(f.image) for f in frames] == list(range(N))
    ts = [f.t for f in frames]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    assert ts[-1] - ts[0] == pytest.approx((N - 1) / FPS, abs=0.5 / FPS)  # media time
    assert frames[0].intrinsics.width == W and frames[0].width == W and frames[0].height == H


def test_intrinsics_follow_the_frame_size(clips):
    cfg = CameraConfig(width=960, height=720)
    with VideoFileCamera(clips["mp4v"], intrinsics=camera_intrinsics(cfg)) as cam:
        f = cam.read()
    full = camera_intrinsics(cfg)
    assert f.intrinsics.fx == pytest.approx(full.fx * W / 960)
    assert f.intrinsics.cx == pytest.approx(W / 2)


def test_video_file_errors(tmp_path):
    with pytest.raises(CameraError, match="does not exist"):
        VideoFileCamera(tmp_path / "nope.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video" * 100)
    with pytest.raises(CameraError):
        VideoFileCamera(junk)


def _write_folder(d, n=5):
    d.mkdir()
    for i in range(n):
        cv2.imwrite(str(d / f"{i:06d}.png"), synthetic(i))
    return d


def test_image_folder_times_from_fps(tmp_path):
    d = _write_folder(tmp_path / "imgs")
    with ImageFolderCamera(d, fps=5.0) as cam:
        frames = [cam.read() for _ in range(5)]
        with pytest.raises(EndOfStream):
            cam.read()
    assert [f.t for f in frames] == pytest.approx([i / 5.0 for i in range(5)])
    assert [frame_number(f.image) for f in frames] == list(range(5))


def test_image_folder_times_from_files(tmp_path):
    d = _write_folder(tmp_path / "imgs")
    times = [0.0, 0.1, 0.25, 0.5, 0.55]
    (d / "times.txt").write_text("\n".join(str(t) for t in times))
    with ImageFolderCamera(d) as cam:
        assert [cam.read().t for _ in range(5)] == pytest.approx(times)
    pairs = tmp_path / "pairs.txt"
    pairs.write_text("\n".join(f"{i:06d}.png {10 + 2 * i}" for i in reversed(range(5))))
    with ImageFolderCamera(d, timestamps=pairs) as cam:
        assert [cam.read().t for _ in range(5)] == pytest.approx([10 + 2 * i for i in range(5)])
    bad = tmp_path / "bad.txt"
    bad.write_text("0\n1\n1\n2\n3")
    with pytest.raises(CameraError, match="increasing"):
        ImageFolderCamera(d, timestamps=bad)


def test_image_folder_skips_undecodable_files(tmp_path):
    d = _write_folder(tmp_path / "imgs", n=3)
    (d / "000001.png").write_bytes(b"broken")
    with ImageFolderCamera(d, fps=1.0) as cam:
        got = [cam.read(), cam.read()]
        with pytest.raises(EndOfStream):
            cam.read()
        assert cam.skipped == 1
    assert [frame_number(f.image) for f in got] == [0, 2]
    assert [f.index for f in got] == [0, 1]


def test_kitti_frames_as_a_folder():
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti" / "image_2"
    if not folder.is_dir():
        pytest.skip(f"{folder} is not there (shared data not checked out)")
    with open_camera(CameraConfig(source=str(folder), fps=10.0)) as cam:
        assert isinstance(cam, ImageFolderCamera)
        f = cam.read()
    assert f.image.ndim == 3 and f.intrinsics.width == f.width


def test_open_camera_factory(clips, tmp_path):
    assert isinstance(open_camera(CameraConfig(source=str(clips["mp4v"]))), VideoFileCamera)
    with pytest.raises(CameraError, match="neither"):
        open_camera(CameraConfig(source=str(tmp_path / "missing")))
    assert tello_stream_url() == "udp://0.0.0.0:11111?overrun_nonfatal=1&fifo_size=5000000"


class GatedCapture:
    """A real file capture whose frames are released by the test: a live source that can stall."""

    def __init__(self, path, free_frames):
        self.cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
        self.free = free_frames
        self.gate = threading.Event()

    def isOpened(self):
        return self.cap.isOpened()

    def read(self):
        if self.free <= 0:
            self.gate.wait(10)
        self.free -= 1
        return self.cap.read()

    def release(self):
        self.gate.set()
        self.cap.release()


def test_stream_stale_then_disconnect_are_distinct(clips):
    gated = GatedCapture(clips["mjpg"], free_frames=3)
    cam = StreamCamera("gated", capture_factory=lambda src: gated, reconnect=False)
    try:
        got = []
        deadline = time.monotonic() + 5
        while len(got) < 1 and time.monotonic() < deadline:
            f = cam.read(timeout=0.5)
            if f is not None:
                got.append(f)
        assert got
        while cam.read(timeout=0.2) is not None:  # take whatever the three free frames left
            pass
        assert cam.status is CameraStatus.STALE  # no new frame within the timeout: stale, not an error
        gated.gate.set()  # the source resumes, plays to its end and stops
        frames = []
        with pytest.raises(CameraDisconnected):
            while True:
                f = cam.read(timeout=2.0)
                if f is not None:
                    frames.append(f)
        assert cam.status is CameraStatus.DISCONNECTED
        idx = [f.index for f in got + frames]
        assert idx == sorted(set(idx))
    finally:
        cam.close()


def test_stream_keeps_only_the_newest_frame(clips):
    cam = StreamCamera(str(clips["h264"]), reconnect=False)
    try:
        deadline = time.monotonic() + 10
        while cam.decoded < N and time.monotonic() < deadline:
            time.sleep(0.02)  # a slow consumer: the reader decodes everything meanwhile
        assert cam.decoded == N
        f = cam.read(timeout=1.0)
        assert frame_number(f.image) == N - 1  # the newest, not the oldest
        assert cam.dropped == N - 1
        with pytest.raises(CameraDisconnected):
            cam.read(timeout=1.0)
    finally:
        cam.close()


def test_closed_camera_refuses_reads(clips):
    cam = VideoFileCamera(clips["mp4v"])
    cam.close()
    with pytest.raises(CameraError, match="closed"):
        cam.read()


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_live_udp_h264_like_a_tello():
    # About 4 s here: FFmpeg probes a UDP stream for ~2 s before the first frame.
    pytest.importorskip("av")
    from sim_sitl.h264 import H264UdpSender

    port = _free_udp_port()
    cam = TelloCamera(port, "127.0.0.1", open_timeout=8.0, read_timeout=2.0, reconnect=False)
    sender = H264UdpSender(("127.0.0.1", port), W, H, fps=30.0)
    stop = threading.Event()

    def stream():
        i = 0
        while not stop.is_set():
            sender.send(synthetic(i % 20))
            i += 1
            time.sleep(1 / 30)

    th = threading.Thread(target=stream, daemon=True)
    th.start()
    try:
        frames = []
        deadline = time.monotonic() + 15
        while len(frames) < 10 and time.monotonic() < deadline:
            f = cam.read(timeout=1.0)
            if f is not None:
                frames.append(f)
        assert len(frames) >= 10 and frames[0].image.shape == (H, W, 3)
        ts = [f.t for f in frames]
        assert all(b > a for a, b in zip(ts, ts[1:]))
        stop.set()
        th.join()
        assert cam.read(timeout=0.3) is None or cam.read(timeout=0.3) is None
        assert cam.status is CameraStatus.STALE
        with pytest.raises(CameraDisconnected):
            for _ in range(20):
                cam.read(timeout=1.0)
    finally:
        stop.set()
        cam.close()
        sender.close()
