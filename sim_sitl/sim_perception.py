"""Simulated perception: a detector and a Monodepth2-like depth network from the renderer's ground truth.

Both read `frame.meta["truth"]` (a `RenderResult`, see `sim_sitl.render`) and honour
`frame.meta["hidden"]` (object ids to leave out, for fault injection). Every error parameter lives in
the scenario (`perception.detector`, `perception.depth`); the defaults are calibrated to the paper's
reported magnitudes and each names the figure it reproduces. Randomness comes from the seed only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import cv2
import numpy as np

from neo_flight.config import F
from neo_flight.errors import PerceptionError
from neo_flight.types import Box, DepthMap, Detection, Frame
from sim_sitl.render import GroundTruthObject, RenderResult

__all__ = [
    "VIP_VEST_CLASS",
    "DetectorParams",
    "SceneDepthParams",
    "DepthParams",
    "PerceptionParams",
    "SimDetector",
    "SimDepthModel",
    "truth_of",
    "disp_to_depth",
]

#: Class name of the VIP's vest box.
VIP_VEST_CLASS = "vip_vest"


def _default_size_bias() -> dict[str, float]:
    # vip_vest 0.965: the detector's vest box is a little tight, so Geometric (vest 0.63 m) overestimates
    # the VIP by 2-6 % = -6..-18 cm over 2-4 m (Fig. comparison-over-vip: Geometric -18..-2 cm).
    return {"vip_vest": 0.965, "person": 1.0, "car": 1.0, "bicycle": 1.0, "motorcycle": 1.0}


def _default_posture_shrink() -> dict[str, float]:
    # Extra box-height shrink of YOLO on a bent / seated body beyond the geometry (world.VipSpec):
    # with the 0.85 / 0.90 vest foreshortening, Regression/Geometric err by 60-90 cm at 2.5 m
    # (Fig. adversarial).
    return {"bend": 0.9, "sit": 0.9}


@dataclass(frozen=True)
class DetectorParams:
    """Errors of the simulated detector (boxes in frame pixels)."""

    #: Box-edge noise: sigma per edge = jitter_frac * box size + jitter_px. 3.5 % per edge gives the
    #: Regression VIP spread of Fig. comparison-over-vip (Q1-Q3 within about +-20 cm over 2-4 m).
    jitter_frac: float = F(0.035, lo=0.0, hi=0.5)
    jitter_px: float = F(0.5, lo=0.0)
    #: Frame-to-frame correlation of the edge noise (AR(1)); real detectors wobble, they do not flicker.
    jitter_corr: float = F(0.6, lo=0.0, hi=0.99)
    #: Box scale about its centre per class (1 = unbiased).
    size_bias: dict[str, float] = F(factory=_default_size_bias)
    posture_shrink: dict[str, float] = F(factory=_default_posture_shrink)
    #: Miss probability per frame: VIP 0.6 % (the paper's retrained YOLOv8-nano: 99.4 %, §5.1),
    #: obstacles 3 %.
    p_miss_vip: float = F(0.006, lo=0.0, hi=1.0)
    p_miss: float = F(0.03, lo=0.0, hi=1.0)
    #: Objects hidden or cut off beyond this fraction are not detected.
    max_occluded: float = F(0.7, lo=0.0, hi=1.0)
    min_box_px: float = F(6.0, lo=0.0)
    #: False positives per frame (Poisson), random obstacle class, low score.
    fp_rate: float = F(0.01, lo=0.0)
    score_mean: float = F(0.85, lo=0.0, hi=1.0)
    #: Report the VIP's person box too (class "person"), besides the vest box.
    vip_person_box: bool = True
    classes: list[str] = F(factory=lambda: ["person", "car", "bicycle", "motorcycle"])


@dataclass(frozen=True)
class SceneDepthParams:
    """How the network's inverse depth relates to the truth in one lighting scene.

    scaled_disp = scale / depth + shift (then Monodepth2's sigmoid range); reflective surfaces read
    nearer by `vest_bias` / `car_bias` (fraction of disparity) with `*_spread` per-pixel glints.
    """

    scale: float = F(5.4, lo=0.0, lo_open=True)
    shift: float = 0.02
    vest_bias: float = F(0.0, lo=-0.5, hi=0.5)
    vest_spread: float = F(0.02, lo=0.0)
    noise: float = F(0.03, lo=0.0, hi=0.5)


def _default_scenes() -> dict[str, SceneDepthParams]:
    return {
        # Calibration scene: Neo is fitted here (§5.3), so its own offsets cancel.
        "AM_Simple": SceneDepthParams(scale=5.4, shift=0.02, vest_bias=0.02, vest_spread=0.02, noise=0.03),
        # Bright sun: the vest and foliage reflect; Neo's VIP median ~+20 cm with a wider spread
        # (Fig. comparison-over-vip, "higher variability in AM_Complex").
        "AM_Complex": SceneDepthParams(scale=5.5, shift=0.02, vest_bias=0.045, vest_spread=0.05, noise=0.05),
        # Evening: uniform vest brightness; Neo's VIP median ~-20 cm (Fig. comparison-over-vip).
        "PM_Complex": SceneDepthParams(scale=5.15, shift=0.02, vest_bias=0.0, vest_spread=0.015, noise=0.035),
    }


@dataclass(frozen=True)
class DepthParams:
    """Errors of the simulated depth network."""

    #: Output size (width, height): Monodepth2's 1024x320 (the paper) or 640x192.
    size: list[int] = F(factory=lambda: [1024, 320])
    min_depth_m: float = F(0.1, lo=0.0, lo_open=True)
    max_depth_m: float = F(100.0, lo=0.0, lo_open=True)
    scenes: dict[str, SceneDepthParams] = F(factory=_default_scenes)
    #: Slow drift of the scale within a scene (fraction, period s): lighting changes as clouds pass.
    drift_frac: float = F(0.02, lo=0.0, hi=0.5)
    drift_period_s: float = F(40.0, lo=0.0, lo_open=True)
    #: Frame-to-frame flicker of the whole map's scale (fraction).
    flicker_frac: float = F(0.01, lo=0.0, hi=0.5)
    #: Car paint and glass read nearer: 10 % of disparity plus half-normal glints of 6 % grow the
    #: error with distance (Fig. static-comparison-over-objects: Neo up to ~56 cm for cars, a
    #: positive error = an underestimate).
    car_bias: float = F(0.10, lo=-0.5, hi=0.5)
    car_spread: float = F(0.06, lo=0.0)
    #: Share of the pixel noise that is spatially smooth (blobs of ~1/12 of the map), the rest iid.
    smooth_share: float = F(0.7, lo=0.0, hi=1.0)
    #: Box blur of the disparity (px): networks smear object edges into the background.
    blur_px: int = F(3, lo=1)


@dataclass(frozen=True)
class PerceptionParams:
    detector: DetectorParams = F(factory=DetectorParams)
    depth: DepthParams = F(factory=DepthParams)
    #: Error profile: "realistic" (fitted to real networks, sim_sitl.realistic) or "ideal" (this module alone).
    #: The default is "realistic": closed-loop figures are then predictions, not upper bounds (issue 14).
    errors: str = F("realistic", choices=("realistic", "ideal"))
    #: Perception delay, s: a frame captured at t reaches the mission at t + latency (sim_sitl/latency.py).
    #: Default: this machine's real pipeline, YOLOX-nano + PyDNet 192x640 through onnxruntime, unloaded
    #: (README, Simulator: 218-231 ms a frame at best, 350 ms median with the 2 cores shared).
    latency_s: float = F(0.23, lo=0.0, hi=5.0)
    #: Standard deviation of the per-frame latency, s (normal, clipped at 0; in-order delivery).
    latency_jitter_s: float = F(0.03, lo=0.0, hi=5.0)


def truth_of(frame: Frame) -> RenderResult:
    """The ground truth a simulated frame carries; a typed error for frames from elsewhere."""
    truth = frame.meta.get("truth") if frame.meta else None
    if not isinstance(truth, RenderResult):
        raise PerceptionError(
            "simulated perception needs frame.meta['truth'] (a sim_sitl RenderResult); "
            "use --perception onnx|vest for real camera frames"
        )
    return truth


def disp_to_depth(disp: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    """Monodepth2's conversion of its sigmoid output to depth (layers.disp_to_depth)."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    scaled = disp * np.asarray(max_disp - min_disp, dtype=disp.dtype)
    scaled += np.asarray(min_disp, dtype=disp.dtype)
    return np.reciprocal(scaled, out=scaled)


class SimDetector:
    """Boxes from ground truth with jitter, size bias, misses, false positives and posture shrink."""

    def __init__(self, params: DetectorParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else DetectorParams()
        self._rng = np.random.default_rng([int(seed), 101])
        self._noise: dict[tuple[str, str], np.ndarray] = {}

    def detect(self, frame: Frame) -> list[Detection]:
        return [d for d, _ in self.detect_with_truth(frame)]

    def detect_with_truth(self, frame: Frame) -> list[tuple[Detection, GroundTruthObject | None]]:
        """Detections paired with the ground-truth object each came from (None: a false positive)."""
        truth = truth_of(frame)
        p = self.params
        hidden = frame.meta.get("hidden", ()) or ()
        W, H = truth.intrinsics.width, truth.intrinsics.height
        out: list[tuple[Detection, GroundTruthObject | None]] = []
        for obj in truth.objects:
            if obj.object_id in hidden:
                continue
            cands = []
            if obj.class_name in p.classes and (not obj.is_vip or p.vip_person_box):
                cands.append(("person" if obj.is_vip else obj.class_name, obj.box, obj.full_box, obj.occluded_fraction, False))
            if obj.hi_vis_vest:
                cands.append((VIP_VEST_CLASS, obj.vest_box, obj.vest_full_box, obj.vest_occluded_fraction, True))
            for cls, box, full, occ, is_vest in cands:
                if box is None:
                    continue
                hidden_frac = occ
                if full is not None and full.area > 0:
                    # A box cut by the frame edge counts as hidden too.
                    clipped = full.clipped(W, H)
                    cut = 1.0 - (clipped.area / full.area if clipped is not None else 0.0)
                    hidden_frac = 1.0 - (1.0 - occ) * (1.0 - cut)
                p_miss = p.p_miss_vip if (is_vest and obj.is_vip) or (obj.is_vip and cls == "person") else p.p_miss
                u = self._rng.random()
                noisy = self._noisy_box(obj, cls, box, W, H)
                if hidden_frac > p.max_occluded or u < p_miss or noisy is None:
                    continue
                score = float(np.clip(p.score_mean + 0.08 * self._rng.standard_normal(), 0.3, 0.99))
                out.append((Detection(noisy, cls, score, is_vip=is_vest), obj))
        n_fp = self._rng.poisson(p.fp_rate)
        for _ in range(int(n_fp)):
            cls = p.classes[int(self._rng.integers(len(p.classes)))]
            w = self._rng.uniform(0.04, 0.2) * W
            h = w * self._rng.uniform(0.6, 2.5)
            x1 = self._rng.uniform(0, W - w)
            y1 = self._rng.uniform(0.35 * H, max(0.35 * H + 1, H - h))
            box = Box(x1, y1, x1 + w, min(H, y1 + h))
            out.append((Detection(box, cls, float(self._rng.uniform(0.3, 0.5))), None))
        return out

    def _noisy_box(self, obj: GroundTruthObject, cls: str, box: Box, W: int, H: int) -> Box | None:
        p = self.params
        key = (obj.object_id, cls)
        white = self._rng.standard_normal(4)
        prev = self._noise.get(key)
        rho = p.jitter_corr
        n = white if prev is None else rho * prev + math.sqrt(1 - rho * rho) * white
        self._noise[key] = n
        bw, bh = box.width, box.height
        s = p.size_bias.get(cls, 1.0)
        sh = p.posture_shrink.get(obj.posture, 1.0) if obj.kind == "vip" or cls == VIP_VEST_CLASS else 1.0
        # Scale about the centre; the posture shrink pulls the top down (the body folds downwards).
        x1, x2 = box.x1 + 0.5 * bw * (1 - s), box.x2 - 0.5 * bw * (1 - s)
        y2 = box.y2 - 0.5 * bh * (1 - s)
        y1 = box.y1 + 0.5 * bh * (1 - s) + bh * s * (1 - sh)
        sig_x = p.jitter_frac * bw + p.jitter_px
        sig_y = p.jitter_frac * bh + p.jitter_px
        x1 += sig_x * n[0]
        x2 += sig_x * n[1]
        y1 += sig_y * n[2]
        y2 += sig_y * n[3]
        x1, y1 = max(0.0, x1), max(0.0, y1)
        x2, y2 = min(float(W), x2), min(float(H), y2)
        if x2 - x1 < p.min_box_px or y2 - y1 < p.min_box_px:
            return None
        return Box(x1, y1, x2, y2)


def _apply_gain(disp: np.ndarray, bank: np.ndarray, noise: np.float32, vi: np.ndarray, f_vest: np.ndarray | None,
                ci: np.ndarray | None, f_car: np.ndarray | None, may_overlap: bool = True) -> None:
    """disp *= gain, gain = 1 + noise * bank, then * f_vest at vi, then * f_car at ci (float32, in place).

    Without pixel noise (the realistic profile carries it in its own fields) the gain is exactly 1 except
    at the vest and car pixels, and multiplying by 1.0 changes nothing: those pixels are multiplied
    directly, the same float32 products, unless a pixel is in both sets (then its gain is a product).
    `may_overlap=False` says the caller knows vi and ci are disjoint (skips the set test)."""
    disjoint = (f_vest is None or f_car is None or not may_overlap
                or not np.isin(ci, vi, assume_unique=True).any())
    if noise == 0.0 and disjoint:
        flat = disp.reshape(-1)
        if f_vest is not None:
            flat[vi] *= f_vest
        if f_car is not None:
            flat[ci] *= f_car
        return
    gain = bank * noise
    gain += np.float32(1.0)
    flat = gain.reshape(-1)
    if f_vest is not None:
        flat[vi] *= f_vest
    if f_car is not None:
        flat[ci] *= f_car
    disp *= gain


class SimDepthModel:
    """Monodepth2-like output from the true depth: `raw` sigmoid disparity, `scores` its depth."""

    _BANK = 6

    def __init__(self, params: DepthParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else DepthParams()
        p = self.params
        if len(p.size) != 2 or min(p.size) <= 0:
            raise PerceptionError(f"depth size must be [width, height] > 0, got {p.size!r}")
        self.size = (int(p.size[0]), int(p.size[1]))
        rng = np.random.default_rng([int(seed), 202])
        w, h = self.size
        self._rng = rng
        self._phase = float(rng.uniform(0, 2 * math.pi))
        bank = []
        for _ in range(self._BANK):
            coarse = rng.standard_normal((max(2, h // 24), max(2, w // 24))).astype(np.float32)
            smooth = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
            smooth /= max(1e-6, float(smooth.std()))
            iid = rng.standard_normal((h, w)).astype(np.float32)
            a = math.sqrt(p.smooth_share)
            bank.append(a * smooth + math.sqrt(1 - p.smooth_share) * iid)
        self._bank = bank
        self._glint = [np.abs(rng.standard_normal((h, w))).astype(np.float32) for _ in range(2)]
        self._buf_disp = np.empty((h, w), dtype=np.float32)
        self._scene_key: tuple | None = None
        self._scene_val: SceneDepthParams | None = None

    def _scene(self, weights: Mapping[str, float]) -> SceneDepthParams:
        # the lighting's weights change only while one scene blends into the next: the blend of the previous
        # frame is kept (the same arithmetic on the same weights gives the same parameters)
        key = tuple(weights.items())
        if key != self._scene_key:
            self._scene_key, self._scene_val = key, self._blend(weights)
        return self._scene_val

    def _blend(self, weights: Mapping[str, float]) -> SceneDepthParams:
        scenes = self.params.scenes
        acc = {"scale": 0.0, "shift": 0.0, "vest_bias": 0.0, "vest_spread": 0.0, "noise": 0.0}
        total = 0.0
        for name, wgt in weights.items():
            if wgt <= 0:
                continue
            sp = scenes.get(name) or scenes.get("AM_Simple") or SceneDepthParams()
            total += wgt
            for k in acc:
                acc[k] += wgt * getattr(sp, k)
        if total <= 0:
            return scenes.get("AM_Simple", SceneDepthParams())
        return SceneDepthParams(**{k: v / total for k, v in acc.items()})

    def infer(self, frame: Frame) -> DepthMap:
        truth = truth_of(frame)
        p = self.params
        depth = truth.depth
        ids, vest = truth.ids, truth.vest_mask
        if depth.shape[::-1] != self.size:
            depth = cv2.resize(depth, self.size, interpolation=cv2.INTER_NEAREST)
            ids = cv2.resize(ids, self.size, interpolation=cv2.INTER_NEAREST)
            vest = cv2.resize(vest.astype(np.uint8), self.size, interpolation=cv2.INTER_NEAREST).astype(bool)
        sp = self._scene(truth.lighting.weights)
        drift = 1.0 + p.drift_frac * math.sin(2 * math.pi * truth.t / p.drift_period_s + self._phase)
        flicker = 1.0 + p.flicker_frac * float(self._rng.standard_normal())
        k = int(self._rng.integers(self._BANK))
        # Multiplicative disparity error per pixel: noise, then reflective surfaces read nearer.
        # (In-place float32 arithmetic: this runs on every frame of a lockstep flight.)
        # Masked updates go through the masks' flat indices (one scan of the map each, not three); the
        # same values are multiplied in the same order as `gain[mask] *= ...`.
        vi = np.flatnonzero(vest)
        f_vest = f_car = ci = None
        if vi.size:
            g = self._glint[int(self._rng.integers(2))]
            f_vest = 1.0 + sp.vest_bias + sp.vest_spread * g.reshape(-1)[vi]
        objs = truth.objects
        reflective = [i for i, o in enumerate(objs) if o.class_name == "car"]
        # A body's `visible_px` counts its pixels in `ids` (the renderer's contract), so cars that show no pixel
        # need no scan of the map; nearest-neighbour resizing cannot make pixels of a body that had none.
        if reflective and any(objs[i].visible_px > 0 for i in reflective):
            # ids: -2 background, -1 ground, i >= 0 objects; one comparison per car (a lookup-table gather
            # over the whole map was a third of this function's time)
            car = ids == reflective[0]
            for i in reflective[1:]:
                car |= ids == i
            ci = np.flatnonzero(car)
            if ci.size:
                g = self._glint[int(self._rng.integers(2))]
                f_car = 1.0 + p.car_bias + p.car_spread * g.reshape(-1)[ci]
        blurred = p.blur_px > 1
        # before the blur the map is a work buffer (the blur makes the new array that is returned)
        buf = self._buf_disp if blurred and self._buf_disp.shape == depth.shape else None
        disp = np.divide(np.float32(sp.scale * drift * flicker), depth, dtype=np.float32, out=buf)
        # vest pixels belong to the body wearing the vest in `ids` (the renderer's contract): vest and car
        # pixels can only overlap when a car wears a vest
        _apply_gain(disp, self._bank[k], np.float32(sp.noise), vi, f_vest, ci, f_car,
                    may_overlap=any(objs[i].hi_vis_vest for i in reflective))
        disp += np.float32(sp.shift)
        if blurred:
            disp = cv2.blur(disp, (p.blur_px, p.blur_px))
        min_disp, max_disp = 1.0 / p.max_depth_m, 1.0 / p.min_depth_m
        disp -= np.float32(min_disp)
        disp *= np.float32(1.0 / (max_disp - min_disp))
        raw = np.clip(disp, np.float32(1e-6), np.float32(1.0), out=disp)
        scores = disp_to_depth(raw, p.min_depth_m, p.max_depth_m)
        K = truth.intrinsics
        return DepthMap(scores=scores, raw=raw, frame_width=K.width, frame_height=K.height)
