"""Shared by the video tests: read every frame of a video file back with OpenCV."""
from __future__ import annotations

import cv2


def read_video_frames(path) -> list:
    """All frames of the video at `path` (fails the test if it does not open)."""
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"{path} does not open"
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames
