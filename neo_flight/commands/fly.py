"""`neo-flight fly --config FILE [--dry-run]`: a real (or external-SITL) VIP-following flight."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a real VIP-following mission from a flight config")
    p.add_argument("--config", required=True, help="flight configuration YAML (see neo-flight config show)")
    p.add_argument("--dry-run", action="store_true",
                   help="connect and run perception, print the commands it would send, never arm")
    p.add_argument("--out", default=None, help="folder for the flight log (default: recorder.out_dir/<time>)")
    p.add_argument("--max-seconds", type=float, default=None, help="land after this long")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from drivers.camera import open_camera
    from neo_flight.app import FollowMission
    from neo_flight.config import load_config
    from neo_flight.recorder import FlightRecorder, FrameSaver
    from neo_flight.types import MonotonicClock
    from neo_flight.app import make_cue_sinks, make_link, make_perception
    from safety.stop import StopInput

    cfg = load_config(args.config)
    out = Path(args.out or Path(cfg.recorder.out_dir) / time.strftime("%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    clock = MonotonicClock()
    link = make_link(cfg.link)
    print(f"connecting to {cfg.link.kind} at {cfg.link.url if cfg.link.kind == 'mavlink' else cfg.link.tello_host} ...")
    link.connect(timeout=cfg.link.connect_timeout_s)
    camera = open_camera(cfg.camera, clock=clock)
    perception = make_perception(cfg, clock=clock)
    stop = StopInput(cfg.safety.supervisor, stdin=sys.stdin if cfg.safety.supervisor.stop_key else None).start()
    recorder = FlightRecorder(out / "flight.jsonl", header={"config": args.config, "dry_run": args.dry_run})
    saver = FrameSaver(out / "frames") if cfg.recorder.save_frames else None
    mission = FollowMission(cfg, perception=perception, link=link, camera=camera, clock=clock, recorder=recorder,
                            cue_sinks=make_cue_sinks(cfg, link), stop_input=stop, dry_run=args.dry_run,
                            frame_saver=saver)
    last = [0.0]

    def show(r) -> None:
        if r.t - last[0] >= 0.5:
            last[0] = r.t
            d = f"{r.track.distance:4.2f} m" if r.track is not None else "  -  "
            cmd = r.guarded
            c = f"vx={cmd.vx:+.2f} vz={cmd.vz:+.2f} yaw={cmd.yaw_rate:+.2f}" if cmd is not None else "no command"
            print(f"\r[{r.state:9s}] VIP {d}  hazards {len(r.hazards)}  {c}  {r.reason[:40]:40s}", end="", flush=True)

    try:
        summary = mission.run(on_step=show, max_seconds=args.max_seconds)
    finally:
        print()
        for part in (stop, perception, camera, recorder):
            try:
                part.close()
            except Exception:  # closing must not mask the flight's own error
                pass
        link.close()
    print(f"flight ended in {summary.final_state} after {summary.frames} frames; log: {out / 'flight.jsonl'}")
    for tr in summary.transitions:
        print(f"  t={tr['t']:7.2f}  {tr['from']} -> {tr['to']}: {tr['reason']}")
    return 0 if summary.final_state == "landed" else 1
