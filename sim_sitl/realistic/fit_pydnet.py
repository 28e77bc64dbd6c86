"""Measure PyDNet's depth error structure against projected LiDAR on the shared KITTI frames.

`python -m sim_sitl.realistic.fit_pydnet [KITTI_ROOT] [MODEL]` prints the per-frame and pooled
`DepthErrorStats`; the pooled numbers are stored as constants in `sim_sitl.realistic.depth_errors`
(`PYDNET_FIT`). Needs onnxruntime and the research-only PyDNet weights (never shipped); the frames are
the seven of `../shared/data/kitti/` with LiDAR (000000-02, 04-06, 08).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from neo_flight.evaluation.kitti import densify_nearest, read_kitti
from sim_sitl.realistic.depth_stats import DepthErrorStats, depth_error_stats

__all__ = ["pydnet_depth", "fit_pydnet", "INPUT_WH"]

#: PyDNet's input size: 640x192 keeps KITTI's aspect (its README).
INPUT_WH = (640, 192)


def _session(model: str | Path):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.log_severity_level = 3
    so.intra_op_num_threads = 2
    return ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])


def pydnet_depth(session, bgr: np.ndarray, fx: float) -> np.ndarray:
    """PyDNet's metric stereo-scale depth at the image's size: 0.54 fx / (W disp) (its README)."""
    h, w = bgr.shape[:2]
    rgb = cv2.cvtColor(cv2.resize(bgr, INPUT_WH, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
    blob = (rgb.astype(np.float32) / 255.0)[None]
    out = session.run(None, {session.get_inputs()[0].name: blob})[0][0, :, :, 0]
    disp = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
    return 0.54 * fx / (w * np.maximum(disp, 1e-6))


def fit_pydnet(kitti_root: str | Path, model: str | Path) -> dict:
    """Per-frame stats and their mean over the frames with LiDAR ("pooled")."""
    sess = _session(model)
    per: dict[str, dict] = {}
    for fr in read_kitti(kitti_root):
        if fr.velodyne_path is None:
            continue
        bgr = cv2.imread(str(fr.image_path), cv2.IMREAD_COLOR)
        true = fr.depth_map()
        pred = pydnet_depth(sess, bgr, float(fr.calib.P2[0, 0]))
        # the LiDAR covers the lower ~2/3 of the image; edge detection on its densified map there
        # edge_px 6 at 1242 px = 3 px at the 640-wide map the network sees
        st = depth_error_stats(pred, true, densify_nearest(true), edge_px=6, d_range=(3.0, 80.0))
        per[fr.frame_id] = st.as_dict()
    keys = [k for k in DepthErrorStats.__dataclass_fields__ if k != "points"]
    pooled = {k: float(np.mean([p[k] for p in per.values()])) for k in keys}
    return {"frames": per, "pooled": pooled}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else "../shared/data/kitti"
    model = argv[1] if len(argv) > 1 else "../shared/models/pydnet_kitti/pydnet_kitti.onnx"
    print(json.dumps(fit_pydnet(root, model), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
