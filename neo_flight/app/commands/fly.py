"""`neo-flight fly --config FILE [--dry-run]`: a real (or external-SITL) VIP-following flight."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from neo_flight.app.commands.cli_args import interrupted_line, positive_seconds


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly a real VIP-following mission from a flight config")
    p.add_argument("--config", required=True, help="flight configuration YAML (see neo-flight config show)")
    p.add_argument("--dry-run", action="store_true",
                   help="connect and run perception, print the commands it would send, never arm")
    p.add_argument("--out", default=None, help="folder for the flight log (default: recorder.out_dir/<time>)")
    p.add_argument("--max-seconds", type=positive_seconds, default=None, help="land after this long")
    from neo_flight.app.commands.view_support import add_view_argument

    add_view_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from neo_flight.app.wiring import make_camera, make_link, make_mission, make_perception, make_stop_input
    from neo_flight.config import load_config
    from neo_flight.recorder import FlightRecorder, FrameSaver
    from neo_flight.types import MonotonicClock

    cfg = load_config(args.config)
    out = Path(args.out or Path(cfg.recorder.out_dir) / time.strftime("%Y%m%d-%H%M%S"))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from neo_flight.run_dir import OutDirError

        raise OutDirError(f"--out {out}: cannot write the flight log there ({exc.strerror or exc}); "
                          f"choose a folder you can write to") from exc
    clock = MonotonicClock()
    link = make_link(cfg.link)
    print(f"connecting to {cfg.link.kind} at {cfg.link.url if cfg.link.kind == 'mavlink' else cfg.link.tello_host} ...")
    link.connect(timeout=cfg.link.connect_timeout_s)
    camera = make_camera(cfg, clock=clock)  # after connect: a Tello streams video only once told to
    perception = make_perception(cfg, clock=clock)
    stop = make_stop_input(cfg, stdin=sys.stdin)
    recorder = FlightRecorder(out / "flight.jsonl", header={"config": args.config, "dry_run": args.dry_run})
    saver = FrameSaver(out / "frames") if cfg.recorder.save_frames else None
    mission = make_mission(cfg, perception=perception, link=link, camera=camera, clock=clock, recorder=recorder,
                           stop_input=stop, dry_run=args.dry_run, frame_saver=saver)
    last = [0.0]

    def show(r) -> None:
        if r.t - last[0] >= 0.5:
            last[0] = r.t
            d = f"{r.track.distance:4.2f} m" if r.track is not None else "  -  "
            cmd = r.guarded
            c = f"vx={cmd.vx:+.2f} vz={cmd.vz:+.2f} yaw={cmd.yaw_rate:+.2f}" if cmd is not None else "no command"
            print(f"\r[{r.state:9s}] VIP {d}  hazards {len(r.hazards)}  {c}  {r.reason[:40]:40s}", end="", flush=True)

    view = None
    try:
        if args.view is not None:  # the page's STOP goes through `stop`, like the key and UDP stop
            from neo_flight.app.commands.view_support import link_setpoints, start_live_view

            view = start_live_view(args.view, cfg, stop, setpoint_count=link_setpoints(mission))
            mission.publisher = view[0]
        summary = mission.run(on_step=show, max_seconds=args.max_seconds)
    except KeyboardInterrupt:
        print(f"\n{interrupted_line(mission)}", file=sys.stderr)
        return 130
    finally:
        print()
        if view is not None:
            from neo_flight.app.commands.view_support import close_view

            close_view(view[1], view[0])
        for part in (stop, perception, camera, recorder):
            try:
                part.close()
            except Exception:  # closing must not mask the flight's own error
                pass
        link.close()
    print(f"flight ended in {summary.final_state} after {summary.frames} frames; log: {out / 'flight.jsonl'}")
    for tr in summary.transitions:
        print(f"  t={tr['t']:7.2f}  {tr['from']} -> {tr['to']}: {tr['reason']}")
    if mission.interrupts:
        print(interrupted_line(mission), file=sys.stderr)
        return 130
    return 0 if summary.final_state == "landed" else 1
