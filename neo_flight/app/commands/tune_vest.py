"""`neo-flight tune-vest IMAGE [--box x1,y1,x2,y2] --out CONFIG.yaml`: vest HSV thresholds from a sample frame."""
from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune-vest", help="derive hazard-vest colour thresholds from a sample frame")
    p.add_argument("image", help="a frame showing the VIP's vest")
    p.add_argument("--box", help="x1,y1,x2,y2 of the vest in the image (default: the best vest the current "
                                 "thresholds find)")
    p.add_argument("--config", help="flight YAML to start from (its vest section is updated)")
    p.add_argument("--out", required=True, help="YAML file to write (the flight config with the new vest section)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2
    import yaml

    from neo_flight.app.wiring import make_vest_detector
    from neo_flight.config import config_from_mapping, config_to_mapping, load_config
    from neo_flight.errors import InvalidInputError
    from neo_flight.perception.vest import hsv_ranges_from_pixels

    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        raise InvalidInputError(f"cannot read image {args.image}: give a PNG/JPEG frame that shows the vest")
    cfg = load_config(args.config)
    if args.box:
        try:
            x1, y1, x2, y2 = (int(round(float(v))) for v in args.box.split(","))
        except ValueError as exc:
            raise InvalidInputError(f"--box must be x1,y1,x2,y2 in pixels, got {args.box!r}") from exc
        if not (0 <= x1 < x2 <= image.shape[1] and 0 <= y1 < y2 <= image.shape[0]):
            raise InvalidInputError(f"--box {args.box} is not inside the {image.shape[1]}x{image.shape[0]} image")
    else:
        found = make_vest_detector(cfg.vest).detect(image)
        if not found:
            raise InvalidInputError("the current thresholds find no vest: give --box x1,y1,x2,y2 around it")
        b = found[0].box
        x1, y1, x2, y2 = int(b.x1), int(b.y1), int(b.x2), int(b.y2)
    ranges = hsv_ranges_from_pixels(image[y1:y2, x1:x2].reshape(-1, 3))
    data = config_to_mapping(cfg)
    data["vest"]["hsv_ranges"] = ranges
    new = config_from_mapping(data)  # validates the new ranges
    found = make_vest_detector(new.vest).detect(image)
    Path(args.out).write_text(yaml.safe_dump(config_to_mapping(new), sort_keys=False), encoding="utf-8")
    print(f"vest HSV ranges {ranges} from box ({x1}, {y1}, {x2}, {y2}) written to {args.out}")
    if found:
        print(f"check: the new thresholds find the vest at {tuple(round(v) for v in found[0].box.as_tuple())} "
              f"(score {found[0].score:.2f})")
    else:
        print("check: the new thresholds find no vest in this image: widen the box or pick a clearer frame")
        return 1
    return 0
