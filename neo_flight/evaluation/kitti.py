"""KITTI object-benchmark reader: labels, calibration, and the Velodyne cloud as a sparse true depth map.

Layout (training split): `image_2/NNNNNN.png`, `label_2/NNNNNN.txt`, `calib/NNNNNN.txt`,
`velodyne/NNNNNN.bin`. Ground truth distance is the z of the label's 3D location (camera frame,
x right, y down, z forward; the centre of the 3D box's bottom face in x/z), so a nearest-surface
estimate sits below it by up to half the object's extent along z.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from neo_flight.errors import InvalidInputError
from neo_flight.types import Box, CameraIntrinsics, Detection

__all__ = [
    "KITTI_CLASS_MAP",
    "KittiError",
    "KittiObject",
    "KittiCalib",
    "KittiFrame",
    "read_kitti_labels",
    "read_kitti_calib",
    "project_velodyne",
    "read_kitti_frame",
    "read_kitti",
    "densify_nearest",
    "match_detections",
    "KittiObjectResult",
    "box_depth_crop",
    "evaluate_kitti",
    "KITTI_DEPTH_M",
    "KITTI_DEPTH_S",
]

#: KITTI type -> the class name our estimators use (COCO-like; "cyclist" and "misc" have no COCO twin).
KITTI_CLASS_MAP = {
    "Pedestrian": "person",
    "Person_sitting": "person",
    "Car": "car",
    "Van": "car",
    "Truck": "truck",
    "Tram": "train",
    "Cyclist": "cyclist",
    "Misc": "misc",
}


class KittiError(InvalidInputError):
    """A KITTI file is missing or malformed."""


@dataclass(frozen=True)
class KittiObject:
    """One row of a KITTI label file."""

    type: str
    truncated: float
    occluded: int
    alpha: float
    box: Box
    #: 3D size, m: height, width, length.
    height: float
    width: float
    length: float
    #: 3D location (camera frame, m) of the box's bottom-centre.
    location: tuple[float, float, float]
    rotation_y: float

    @property
    def distance(self) -> float:
        """The ground-truth distance we evaluate against: z of the 3D location."""
        return self.location[2]

    @property
    def class_name(self) -> str:
        return KITTI_CLASS_MAP.get(self.type, self.type.lower())


@dataclass(frozen=True)
class KittiCalib:
    """The matrices needed to project Velodyne points into image_2."""

    P2: np.ndarray  # 3x4
    R0_rect: np.ndarray  # 3x3
    Tr_velo_to_cam: np.ndarray  # 3x4

    def intrinsics(self, width: int, height: int) -> CameraIntrinsics:
        return CameraIntrinsics(int(width), int(height), float(self.P2[0, 0]), float(self.P2[1, 1]),
                                float(self.P2[0, 2]), float(self.P2[1, 2]))


@dataclass(frozen=True)
class KittiFrame:
    """One KITTI frame: image path and size, labelled objects (DontCare dropped), calibration."""

    frame_id: str
    image_path: Path
    width: int
    height: int
    objects: tuple[KittiObject, ...]
    calib: KittiCalib
    velodyne_path: Path | None = None
    detections: tuple[Detection, ...] = field(default=())

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.calib.intrinsics(self.width, self.height)

    def depth_map(self) -> np.ndarray:
        """Sparse true depth (m, camera z) at image size, NaN where no LiDAR point lands."""
        if self.velodyne_path is None or not self.velodyne_path.is_file():
            raise KittiError(f"frame {self.frame_id}: no velodyne file; the depth map needs velodyne/{self.frame_id}.bin")
        pts = np.fromfile(self.velodyne_path, dtype=np.float32)
        if pts.size % 4:
            raise KittiError(f"{self.velodyne_path}: size is not a multiple of 4 float32 (x, y, z, reflectance)")
        return project_velodyne(pts.reshape(-1, 4)[:, :3], self.calib, self.width, self.height)


def read_kitti_labels(path: str | Path, keep_dontcare: bool = False) -> list[KittiObject]:
    """Parse a label_2 file (15 columns per row)."""
    p = Path(path)
    if not p.is_file():
        raise KittiError(f"KITTI label file {p} does not exist")
    out: list[KittiObject] = []
    for lineno, line in enumerate(p.read_text().splitlines(), start=1):
        cols = line.split()
        if not cols:
            continue
        if len(cols) == 16:
            raise KittiError(f"{p}:{lineno}: 16 columns: this is a detection file (KITTI's results format adds a "
                             f"score), not ground truth; give label_2 files with 15 columns")
        if len(cols) != 15:
            raise KittiError(f"{p}:{lineno}: expected 15 columns (type ... rotation_y), got {len(cols)}")
        if cols[0] == "DontCare" and not keep_dontcare:
            continue
        try:
            v = [float(c) for c in cols[1:15]]
            box = Box(v[3], v[4], v[5], v[6])
        except (ValueError, InvalidInputError) as exc:
            raise KittiError(f"{p}:{lineno}: {exc}") from exc
        if cols[0] != "DontCare" and (v[0] < 0 or v[1] < 0):
            raise KittiError(f"{p}:{lineno}: truncated {cols[1]} / occluded {cols[2]}: -1 tags mark detector output "
                             f"(or DontCare), not a labelled {cols[0]}; give ground-truth label_2 files")
        out.append(KittiObject(cols[0], v[0], int(v[1]), v[2], box, v[7], v[8], v[9], (v[10], v[11], v[12]), v[13]))
    return out


def read_kitti_calib(path: str | Path) -> KittiCalib:
    """Parse a calib file for P2, R0_rect and Tr_velo_to_cam."""
    p = Path(path)
    if not p.is_file():
        raise KittiError(f"KITTI calib file {p} does not exist")
    vals: dict[str, np.ndarray] = {}
    for line in p.read_text().splitlines():
        if ":" not in line:
            continue
        key, rest = line.split(":", 1)
        try:
            vals[key.strip()] = np.array([float(x) for x in rest.split()], dtype=np.float64)
        except ValueError as exc:
            raise KittiError(f"{p}: row {key!r} is not numeric: {exc}") from exc
    sizes = {"P2": 12, "R0_rect": 9, "Tr_velo_to_cam": 12}
    for key, n in sizes.items():
        if key not in vals or vals[key].size != n:
            raise KittiError(f"{p}: needs {key} with {n} numbers")
    return KittiCalib(vals["P2"].reshape(3, 4), vals["R0_rect"].reshape(3, 3), vals["Tr_velo_to_cam"].reshape(3, 4))


def project_velodyne(points: np.ndarray, calib: KittiCalib, width: int, height: int,
                     min_depth: float = 0.5) -> np.ndarray:
    """Project Velodyne xyz (N x 3) through Tr_velo_to_cam, R0_rect and P2: nearest z per pixel, else NaN."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise KittiError(f"velodyne points must be N x 3, got {pts.shape}")
    homo = np.hstack([pts[:, :3], np.ones((len(pts), 1))])
    cam = calib.R0_rect @ (calib.Tr_velo_to_cam @ homo.T)  # 3 x N, rectified camera frame
    cam = cam[:, cam[2] > min_depth]
    img = calib.P2 @ np.vstack([cam, np.ones((1, cam.shape[1]))])
    z = img[2]
    u = np.floor(img[0] / z).astype(np.int64)
    v = np.floor(img[1] / z).astype(np.int64)
    depth = cam[2]  # rectified camera z, the label's distance convention
    ok = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, depth = u[ok], v[ok], depth[ok]
    out = np.full((height, width), np.inf)
    np.minimum.at(out, (v, u), depth)  # several points in one pixel: the nearest surface wins
    out[~np.isfinite(out)] = np.nan
    return out.astype(np.float32)


def densify_nearest(sparse: np.ndarray) -> np.ndarray:
    """Fill NaN pixels with the value of the nearest valid pixel (for point-sampling normalisations)."""
    import cv2

    valid = np.isfinite(sparse)
    if not valid.any():
        raise KittiError("depth map has no valid pixel to densify from")
    # distanceTransformWithLabels labels each zero pixel's nearest zero: make valid pixels the zeros.
    src = np.where(valid, 0, 255).astype(np.uint8)
    _, labels = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    lut = np.zeros(labels.max() + 1, dtype=np.float32)
    vy, vx = np.nonzero(valid)
    lut[labels[vy, vx]] = sparse[vy, vx]
    return lut[labels]


def read_kitti_frame(root: str | Path, frame_id: str) -> KittiFrame:
    """One frame of a KITTI object-benchmark folder."""
    r = Path(root)
    img = r / "image_2" / f"{frame_id}.png"
    if not img.is_file():
        raise KittiError(f"{img} does not exist (expected the KITTI layout image_2/, label_2/, calib/, velodyne/)")
    import cv2

    im = cv2.imread(str(img), cv2.IMREAD_UNCHANGED)
    if im is None:
        raise KittiError(f"{img}: not a readable image")
    h, w = im.shape[:2]
    velo = r / "velodyne" / f"{frame_id}.bin"
    return KittiFrame(
        frame_id=frame_id,
        image_path=img,
        width=int(w),
        height=int(h),
        objects=tuple(read_kitti_labels(r / "label_2" / f"{frame_id}.txt")),
        calib=read_kitti_calib(r / "calib" / f"{frame_id}.txt"),
        velodyne_path=velo if velo.is_file() else None,
    )


def read_kitti(root: str | Path, frame_ids: Sequence[str] | None = None) -> list[KittiFrame]:
    """Every frame of a KITTI folder (or the listed ids), in id order."""
    r = Path(root)
    if not (r / "label_2").is_dir():
        raise KittiError(f"{r} is not a KITTI object folder: no label_2/ (expected image_2/, label_2/, calib/, velodyne/)")
    ids = list(frame_ids) if frame_ids is not None else sorted(p.stem for p in (r / "label_2").glob("*.txt"))
    if not ids:
        raise KittiError(f"{r}/label_2 holds no label files")
    return [read_kitti_frame(r, i) for i in ids]


def match_detections(objects: Sequence[KittiObject], detections: Sequence[Detection],
                     min_iou: float = 0.5) -> list[tuple[KittiObject, Detection | None, float]]:
    """(object, detection or None, IoU) per object: optimal one-to-one, gated, class-compatible.

    See `neo_flight.evaluation.matching`; for an unmatched object the IoU is the best IoU of any
    compatible detection (below the gate, or taken by a better match).
    """
    from neo_flight.evaluation.matching import match_objects

    ms = match_objects([o.box for o in objects], [o.type for o in objects], detections, min_iou=min_iou)
    return [(o, m.detection, m.iou if m.detection is not None else m.best_iou) for o, m in zip(objects, ms)]


@dataclass(frozen=True)
class KittiObjectResult:
    """Every estimate for one labelled KITTI object from one box source (label or detector)."""

    frame_id: str
    type: str
    class_name: str
    label_distance: float
    height: float
    occluded: int
    box_source: str  # "label" | "detector"
    box: tuple[float, float, float, float]
    iou: float | None
    #: method -> distance (m); methods: geometric, geometric_star, and depth[<normalisation>].
    estimates: dict[str, float]
    notes: tuple[str, ...] = ()
    truncated: float = 0.0
    #: Index of the object among its frame's labelled (non-DontCare) objects.
    object_index: int = -1

    def error_pct(self, method: str) -> float:
        """(estimate - label) / label, percent: negative = nearer than the label."""
        return 100.0 * (self.estimates[method] - self.label_distance) / self.label_distance

    def to_json(self) -> dict:
        return {
            "frame": self.frame_id, "type": self.type, "class": self.class_name,
            "label_distance": self.label_distance, "height": self.height, "occluded": self.occluded,
            "truncated": self.truncated, "object": self.object_index,
            "box_source": self.box_source, "box": list(self.box), "iou": self.iou,
            "estimates": dict(self.estimates),
            "error_pct": {k: self.error_pct(k) for k in self.estimates},
            "notes": list(self.notes),
        }


#: The LiDAR gives metres, so the depth-like score is used as is: Neo with m = 1, s = 0 (no calibration).
KITTI_DEPTH_M, KITTI_DEPTH_S = 1.0, 0.0


def box_depth_crop(sparse: np.ndarray, box: Box) -> np.ndarray:
    """The box's pixels of a sparse depth map, NaNs filled from the nearest LiDAR point inside the box.

    Filling only from inside the box keeps the normalisations on the object's own points and the
    background seen through it; a fill from the whole image would pull in neighbours' depths.
    """
    h, w = sparse.shape
    x1, y1 = max(0, int(np.floor(box.x1))), max(0, int(np.floor(box.y1)))
    x2, y2 = min(w, int(np.ceil(box.x2))), min(h, int(np.ceil(box.y2)))
    if x2 <= x1 or y2 <= y1:
        raise KittiError(f"box {box.as_tuple()} lies outside the {w}x{h} depth map")
    crop = sparse[y1:y2, x1:x2]
    if not np.isfinite(crop).any():
        raise KittiError(f"box {box.as_tuple()} holds no LiDAR point")
    return densify_nearest(crop)


def _estimate_kitti_box(frame: KittiFrame, obj: KittiObject, box: Box, class_name: str, sparse: np.ndarray | None,
                        est: object, heights: dict) -> tuple[dict[str, float], list[str]]:
    estimates: dict[str, float] = {}
    notes: list[str] = []
    geo = est.GeometricEstimator(frame.intrinsics.fy, heights)  # type: ignore[attr-defined]
    try:
        estimates["geometric"] = float(geo.distance(box, class_name))
    except Exception as exc:  # EstimationError: class not in the table
        notes.append(f"geometric: {exc}")
    estimates["geometric_star"] = float(geo.distance(box, class_name, true_height=obj.height))
    if sparse is not None:
        try:
            crop = box_depth_crop(sparse, box)
        except KittiError as exc:
            notes.append(str(exc))
        else:
            full = Box(0.0, 0.0, float(crop.shape[1]), float(crop.shape[0]))
            for n in est.NORMALIZATIONS:  # type: ignore[attr-defined]
                estimates[f"depth[{n}]"] = KITTI_DEPTH_M * float(est.normalize_score(crop, full, n)) + KITTI_DEPTH_S  # type: ignore[attr-defined]
    return estimates, notes


def evaluate_kitti(root: str | Path, detector: object | None = None, frame_ids: Sequence[str] | None = None,
                   class_heights: dict | None = None, min_iou: float = 0.5,
                   progress: Callable[[int, int, str], None] | None = None) -> list[KittiObjectResult]:
    """Geometric, Geometric* and every normalisation on projected LiDAR, for label boxes and detector boxes."""
    from neo_flight import estimation as est

    heights = dict(class_heights) if class_heights is not None else dict(est.DEFAULT_CLASS_HEIGHTS)
    frames = read_kitti(root, frame_ids)
    out: list[KittiObjectResult] = []
    for i, fr in enumerate(frames):
        if progress is not None:
            progress(i + 1, len(frames), fr.frame_id)
        sparse = fr.depth_map() if fr.velodyne_path is not None else None
        for k, obj in enumerate(fr.objects):
            e, notes = _estimate_kitti_box(fr, obj, obj.box, obj.class_name, sparse, est, heights)
            out.append(KittiObjectResult(fr.frame_id, obj.type, obj.class_name, obj.distance, obj.height,
                                         obj.occluded, "label", obj.box.as_tuple(), None, e, tuple(notes),
                                         obj.truncated, k))
        if detector is None:
            continue
        import cv2

        image = cv2.imread(str(fr.image_path), cv2.IMREAD_COLOR)
        dets = list(detector.detect(image))  # type: ignore[attr-defined]
        for k, (obj, det, iou) in enumerate(match_detections(fr.objects, dets, min_iou)):
            if det is None:
                out.append(KittiObjectResult(fr.frame_id, obj.type, obj.class_name, obj.distance, obj.height,
                                             obj.occluded, "detector", obj.box.as_tuple(), None, {},
                                             (f"not detected (best compatible IoU {iou:.2f}, gate {min_iou})",),
                                             obj.truncated, k))
                continue
            e, notes = _estimate_kitti_box(fr, obj, det.box, det.class_name, sparse, est, heights)
            out.append(KittiObjectResult(fr.frame_id, obj.type, det.class_name, obj.distance, obj.height,
                                         obj.occluded, "detector", det.box.as_tuple(), iou, e,
                                         tuple(notes) + (f"detector score {det.score:.2f}",), obj.truncated, k))
    return out
