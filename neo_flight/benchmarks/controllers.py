"""`neo-flight bench` stage: one frame of control = three source updates + the follow update."""
from __future__ import annotations

import math
from typing import Any

from neo_flight.benchmarks import StageResult, time_stage
from neo_flight.config import CameraConfig, FilterConfig, FollowConfig
from neo_flight.geometry import camera_vfov_rad
from neo_flight.types import Telemetry, VipMeasurement

__all__ = ["stages", "TARGET_MEDIAN_S"]

#: Issue 4: filter updates for three sources + controller update, median per frame.
TARGET_MEDIAN_S = 0.5e-3


def stages(args: Any = None) -> list[StageResult]:
    """Time the controllers on a synthetic 30 FPS walk (`args.n` samples when given)."""
    from controllers import FollowController, VipFilter

    n = int(getattr(args, "n", None) or 2000)
    filt = VipFilter(FilterConfig())
    ctrl = FollowController(FollowConfig(), vfov_rad=camera_vfov_rad(CameraConfig()), pitch_rad=0.0)
    state = {"k": 0}
    dt = 1.0 / 30.0

    def frame() -> object:
        k = state["k"] = state["k"] + 1
        t = k * dt
        d = 3.0 + 0.3 * math.sin(0.5 * t)  # a VIP drifting between 2.7 and 3.3 m
        ms = (
            VipMeasurement(t, d + 0.02, "regression", bearing=0.01),
            VipMeasurement(t, d - 0.03, "neo", bearing=0.01),
            VipMeasurement(t, d + 0.05, "geometric", bearing=0.01),
        )
        track = filt.update_measurements(t, ms)
        tel = Telemetry(t, True, "GUIDED", (0.0, 0.0, -1.5), 1.5, (0.8, 0.0, 0.0), (0.0, 0.0, 0.0), 90.0, 0.0, True)
        return ctrl.update(track, track.bearing, tel)

    notes: dict[str, float | str] = {"what": "3 source updates + follow update", "target_ms": TARGET_MEDIAN_S * 1e3}
    res = time_stage("controllers.frame", frame, n=n, warmup=50, notes=notes)
    res.notes["within_target"] = "yes" if res.median <= TARGET_MEDIAN_S else "NO"
    filt2 = VipFilter(FilterConfig())
    st2 = {"k": 0}

    def filter_only() -> object:
        k = st2["k"] = st2["k"] + 1
        t = k * dt
        filt2.predict(t)
        for src in ("regression", "neo", "geometric"):
            filt2.update(t, 3.0 + 0.01 * (k % 7), src)
        return filt2.track()

    res2 = time_stage("controllers.filter", filter_only, n=n, warmup=50, notes={"what": "predict + 3 updates"})
    return [res, res2]
