"""`neo-flight perceive SOURCE --detector FILE --depth FILE [--config C] --out DIR`: see what the drone would see.

No link and no flight: the real perception pipeline (detector, depth network, vest detector,
every estimator, the calibration from the config) runs over a video file, a camera (device
index or URL) or a folder of images. Hazard zones are measured around the VIP where one is
found, else around the camera (as if the VIP stood at the drone). Writes

- `OUT/perception.jsonl`: one JSON line per frame (estimates, hazards, what they were measured
  around, depth-map age, stage timings);
- `OUT/perception.mp4`: the frames annotated as `--video` annotates a flight (`neo_flight.video`).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from neo_flight.app.commands.cli_args import add_force

    p = sub.add_parser("perceive", help="run perception alone over a video, camera or image folder (no flight)",
                       description="Run the real perception pipeline over SOURCE and write per-frame estimates "
                                   "(JSON lines) and an annotated MP4. No link, no flight.")
    p.add_argument("source", help="video file, camera device index or URL, or a folder of images")
    p.add_argument("--detector", metavar="FILE", help="ONNX detector (overrides models.detector)")
    p.add_argument("--depth", metavar="FILE", help="ONNX depth network (overrides models.depth)")
    p.add_argument("--depth-kind", help="depth network kind: monodepth2, midas or pydnet (overrides models.depth_kind)")
    p.add_argument("--config", metavar="C", help="flight config YAML (models, camera, estimation, calibration)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--max-frames", type=int, default=0, help="stop after this many frames (0 = until the end)")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default: the camera's, else 10)")
    p.add_argument("--no-video", action="store_true", help="write the JSON lines only")
    add_force(p)
    p.set_defaults(func=run)


def _config(args: argparse.Namespace) -> Any:
    from neo_flight.config import load_config

    cfg = load_config(args.config)
    models = {"worker": False}
    if args.detector:
        models["detector"] = args.detector
    if args.depth:
        models["depth"] = args.depth
    if args.depth_kind:
        models["depth_kind"] = args.depth_kind
    return dataclasses.replace(cfg, models=dataclasses.replace(cfg.models, **models),
                               camera=dataclasses.replace(cfg.camera, source=str(args.source)))


def _camera_origin() -> Any:
    """A stand-in VIP at the camera: zones around the drone where no VIP is seen."""
    from neo_flight.types import Box, Detection, ObjectEstimate

    return ObjectEstimate(Detection(Box(0.0, 0.0, 1.0, 1.0), "camera", 1.0), "camera", 0.0, 0.0, (0.0, 0.0, 0.0))


def frame_record(scene: Any, update: Any, around: str) -> dict[str, Any]:
    """The JSON line of one frame (the drawable parts as `neo_flight.video.record_from_step` makes them)."""
    from types import SimpleNamespace

    from neo_flight.recorder import to_jsonable
    from neo_flight.video import record_from_step

    step = SimpleNamespace(t=scene.t, state="perceive", reason=f"perception only; zones around the {around}",
                           hazards=list(update.hazards) if update is not None else [], scene=scene)
    rec = record_from_step(step)
    rec.update({"type": "frame", "zones_around": around, "depth_age_s": scene.depth_age_s,
                "vip_measurements": to_jsonable(list(scene.vip_measurements)),
                "timings": to_jsonable(dict(scene.timings)), "rejected": dict(scene.rejected),
                "neo_coefficients": to_jsonable(scene.neo_coefficients)})
    for e, src in zip(rec["estimates"]["vip"] + rec["estimates"]["obstacles"],
                      list(scene.vip_estimates) + list(scene.obstacles)):
        e["depth_age_s"] = src.depth_age_s
    return rec


def run(args: argparse.Namespace) -> int:
    from drivers.camera import EndOfStream
    from neo_flight.app.wiring import make_camera, make_perception
    from neo_flight.errors import InvalidInputError
    from neo_flight.run_dir import mark_finished, prepare_out_dir
    from safety.zones import HazardZones

    if args.max_frames < 0:
        raise InvalidInputError(f"--max-frames must be >= 0, got {args.max_frames}")
    cfg = _config(args)
    out = prepare_out_dir(args.out, "perceive", force=args.force)
    camera = make_camera(cfg)
    perception = make_perception(cfg)
    zones = HazardZones(cfg.safety.zones)
    video, n, t0 = None, 0, time.monotonic()
    try:
        with (out / "perception.jsonl").open("w", encoding="utf-8") as fh:
            while not args.max_frames or n < args.max_frames:
                try:
                    frame = camera.read(timeout=2.0)
                except EndOfStream:
                    break
                if frame is None:
                    continue
                scene = perception.process(frame)
                vip = next((e for e in scene.vip_estimates if e.method == cfg.safety.zones.method), None) \
                    or (scene.vip_estimates[0] if scene.vip_estimates else None)
                around = "vip" if vip is not None else "camera"
                update = zones.update(scene.t, vip if vip is not None else _camera_origin(), scene.obstacles)
                rec = frame_record(scene, update, around)
                fh.write(json.dumps(rec, default=float) + "\n")
                if not args.no_video and frame.image is not None:
                    video = video or _video(out, args, frame, camera)
                    video.add(frame.image, rec)
                n += 1
    finally:
        if video is not None:
            video.close()
        perception.close()
        camera.close()
    dt = time.monotonic() - t0
    mark_finished(out, "perceive", {"frames": n, "source": str(args.source)})
    print(f"perceive: {n} frames in {dt:.1f} s ({n / max(dt, 1e-9):.1f} FPS); wrote {out / 'perception.jsonl'}"
          + ("" if args.no_video or video is None else f" and {video.path}"))
    return 0 if n else 1


def _video(out: Path, args: argparse.Namespace, frame: Any, camera: Any) -> Any:
    from neo_flight.video import MissionVideo

    fps = args.fps or getattr(camera, "fps", None) or 10.0
    return MissionVideo(out / "perception.mp4", float(fps), (frame.image.shape[1], frame.image.shape[0]))
