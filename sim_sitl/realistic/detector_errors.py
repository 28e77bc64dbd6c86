"""Realistic detector errors: bursty per-object misses, persistent ghosts, class confusion.

`RealisticDetector` wraps the simulated detector (`SimDetector`: true boxes, size bias, posture
shrink, AR(1) box jitter, occlusion cut-off), with its independent per-frame misses and one-frame
false positives switched off, and adds:

- Misses: a two-state (Gilbert-Elliott) chain per object and class. Its stationary miss rate is
  1 - recall, recall = YOLOX-nano's logistic recall by apparent box height (`YOLOX_FIT`, measured),
  times an occlusion/truncation factor and a lighting factor (ASSUMED); the bad state's mean length
  is ASSUMED (still frames hold no time series). The VIP's vest box keeps the paper's retrained
  detector's 99.4 % recall, less vest-colour failures under evening light and lighting changes (ASSUMED).
- Ghosts: false positives that stay at one place in the image for seconds; as many on average per
  frame as YOLOX-nano gave on the KITTI frames (measured), lifetime ASSUMED.
- Class confusion: a per-object two-state chain (`CONFUSION`, ASSUMED rates from the usual COCO
  confusions: bicycle <-> motorcycle, a person on a bicycle).
Measured (`python -m sim_sitl.realistic.fit_yolox`): YOLOX-nano, 416 input, conf 0.25, the nine
shared KITTI frames, 23 labelled objects matched at IoU >= 0.5 (recall 0/1 below 5 % of the image
height, 3/9 at 5-10 %, 5/7 at 10-20 %, 1/2 at 20-40 %, 4/4 above), 0.56 unmatched detections a frame.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from neo_flight.types import Box, Detection, Frame
from sim_sitl.render import GroundTruthObject
from sim_sitl.sim_perception import VIP_VEST_CLASS, DetectorParams, SimDetector, truth_of

__all__ = ["YOLOX_FIT", "CONFUSION", "RealisticDetector"]

#: YOLOX-nano recall(h) = 1 / (1 + exp(-(h - h50) / width)), h = box height in network-input px
#: (KITTI: 375 px tall frames at 416/1242 -> h50 0.12 x 375 x 0.335 = 15.1 px, width 0.09 -> 11.3 px).
YOLOX_FIT = {"h50_px": 15.1, "width_px": 11.3, "input_px": 416, "fp_per_frame": 0.56}
#: The paper's retrained VIP detector (YOLOv8-nano, vest class): 99.4 % (§5.1).
VIP_RECALL = 0.994
#: ASSUMED: mean length of a miss burst (bad state), frames at 30 fps; miss probability in each state.
ASSUMED_BURST_FRAMES = 10.0
ASSUMED_MISS_GOOD, ASSUMED_MISS_BAD = 0.005, 0.9
#: ASSUMED: recall falls by this much per unit of hidden fraction (occluded or cut by the frame edge).
ASSUMED_OCCLUSION_SLOPE = 0.5
#: ASSUMED: darker light (brightness below 1) raises the miss rate by this factor per unit of darkness.
ASSUMED_DARK_MISS_GAIN = 2.0
#: ASSUMED: vest-colour failures (the hue leaves the vest's colour window): extra vest miss rate in
#: evening light per unit of darkness, and while the lighting is changing.
ASSUMED_VEST_DARK_MISS = 0.08
ASSUMED_VEST_TRANSITION_MISS = 0.10
#: ASSUMED: a ghost stays this long on average, frames (2 s).
ASSUMED_GHOST_FRAMES = 60.0
#: ASSUMED: per-object confusion (true class -> (reported class, stationary probability)), mean
#: length of a confused spell 15 frames.
CONFUSION = {"bicycle": ("motorcycle", 0.08), "motorcycle": ("bicycle", 0.10), "car": ("truck", 0.0),
             "person": ("person", 0.0)}
ASSUMED_CONFUSION_FRAMES = 15.0


def size_recall(h_px: float, frame_long_px: float) -> float:
    """YOLOX-nano's recall for a box `h_px` tall in a frame whose longer side is `frame_long_px`."""
    h = h_px * YOLOX_FIT["input_px"] / max(1.0, frame_long_px)
    return 1.0 / (1.0 + math.exp(-(h - YOLOX_FIT["h50_px"]) / YOLOX_FIT["width_px"]))


class _Chain:
    """A two-state chain with a given stationary 'bad' probability and mean bad-spell length."""

    __slots__ = ("bad",)

    def __init__(self) -> None:
        self.bad = False

    def step(self, rng: np.random.Generator, p_bad: float, spell: float) -> bool:
        p_bad = min(0.98, max(0.0, p_bad))
        leave = 1.0 / max(1.0, spell)
        enter = p_bad * leave / max(1e-6, 1.0 - p_bad)
        u = rng.random()
        self.bad = (u >= leave) if self.bad else (u < enter)
        return self.bad


class RealisticDetector:
    """`SimDetector` with the realistic miss, ghost and confusion processes (module doc)."""

    def __init__(self, params: DetectorParams | None = None, seed: int = 0) -> None:
        p = params if params is not None else DetectorParams()
        self.params = p
        self.inner = SimDetector(dataclasses.replace(p, p_miss=0.0, p_miss_vip=0.0, fp_rate=0.0), seed=seed)
        self._rng = np.random.default_rng([int(seed), 404])
        self._miss: dict[tuple[str, str], _Chain] = {}
        self._conf: dict[str, _Chain] = {}
        self._ghosts: list[list] = []  # [box, class, frames left, score]

    def detect(self, frame: Frame) -> list[Detection]:
        return [d for d, _ in self.detect_with_truth(frame)]

    def _recall(self, det: Detection, obj: GroundTruthObject, W: int, H: int, truth) -> float:
        light = truth.lighting
        dark = max(0.0, 1.0 - light.brightness)
        if det.class_name == VIP_VEST_CLASS:
            changing = max(light.weights.values()) < 0.999
            return VIP_RECALL - ASSUMED_VEST_DARK_MISS * dark - (ASSUMED_VEST_TRANSITION_MISS if changing else 0.0)
        r = size_recall(det.box.height, max(W, H))
        hidden = obj.occluded_fraction
        if obj.full_box is not None and obj.full_box.area > 0:
            clipped = obj.full_box.clipped(W, H)
            cut = 1.0 - (clipped.area / obj.full_box.area if clipped is not None else 0.0)
            hidden = 1.0 - (1.0 - hidden) * (1.0 - cut)
        r *= 1.0 - ASSUMED_OCCLUSION_SLOPE * hidden
        miss = (1.0 - r) * (1.0 + ASSUMED_DARK_MISS_GAIN * dark)
        return 1.0 - min(1.0, miss)

    def detect_with_truth(self, frame: Frame) -> list[tuple[Detection, GroundTruthObject | None]]:
        truth = truth_of(frame)
        W, H = truth.intrinsics.width, truth.intrinsics.height
        rng = self._rng
        out: list[tuple[Detection, GroundTruthObject | None]] = []
        for det, obj in self.inner.detect_with_truth(frame):
            if obj is None:
                continue
            miss = 1.0 - self._recall(det, obj, W, H, truth)
            p_bad = (miss - ASSUMED_MISS_GOOD) / (ASSUMED_MISS_BAD - ASSUMED_MISS_GOOD)
            chain = self._miss.setdefault((obj.object_id, det.class_name), _Chain())
            bad = chain.step(rng, p_bad, ASSUMED_BURST_FRAMES)
            if rng.random() < (ASSUMED_MISS_BAD if bad else ASSUMED_MISS_GOOD):
                continue
            if not det.is_vip and det.class_name in CONFUSION:
                other, p = CONFUSION[det.class_name]
                c = self._conf.setdefault(obj.object_id, _Chain())
                if p > 0 and c.step(rng, p, ASSUMED_CONFUSION_FRAMES):
                    det = dataclasses.replace(det, class_name=other)
            out.append((det, obj))
        out.extend((g, None) for g in self._ghost_step(W, H))
        return out

    def _ghost_step(self, W: int, H: int) -> list[Detection]:
        rng = self._rng
        for _ in range(int(rng.poisson(YOLOX_FIT["fp_per_frame"] / ASSUMED_GHOST_FRAMES))):
            cls = self.params.classes[int(rng.integers(len(self.params.classes)))]
            h = float(np.exp(rng.uniform(math.log(0.03 * H), math.log(0.25 * H))))  # small, like KITTI's
            w = h * (0.45 if cls == "person" else 1.4) * rng.uniform(0.8, 1.25)
            x1 = rng.uniform(0, max(1.0, W - w))
            y1 = rng.uniform(0.4 * H, max(0.4 * H + 1, H - h))
            self._ghosts.append([Box(x1, y1, x1 + w, min(float(H), y1 + h)), cls,
                                 rng.exponential(ASSUMED_GHOST_FRAMES), float(rng.uniform(0.25, 0.5))])
        alive = []
        for g in self._ghosts:
            g[2] -= 1
            if g[2] > 0:
                alive.append(g)
        self._ghosts = alive
        return [Detection(g[0], g[1], g[3]) for g in alive]
