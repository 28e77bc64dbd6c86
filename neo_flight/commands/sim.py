"""`neo-flight sim`: a closed-loop simulated VIP-following flight; `neo-flight sim dataset`: paper-protocol data."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="fly a simulated VIP-following mission (no files needed)",
                       description="Fly a simulated VIP-following mission end to end in SITL. "
                                   "`neo-flight sim dataset --protocol paper --out DIR` renders labelled datasets instead.")
    p.add_argument("action", nargs="?", choices=("dataset",), help="dataset: render a labelled dataset")
    p.add_argument("--scenario", default="default", help="scenario name (see --list) or a YAML file")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--out", default=None, help="output folder (default runs/<scenario>-<seed>)")
    p.add_argument("--realtime", action="store_true", help="run in real time instead of lockstep")
    p.add_argument("--vehicle", choices=("builtin", "tello", "external"), default="builtin")
    p.add_argument("--link", default=None, help="MAVLink URL of an external vehicle (e.g. tcp:127.0.0.1:5760)")
    p.add_argument("--perception", choices=("sim", "onnx", "vest"), default="sim")
    p.add_argument("--config", default=None, help="flight config YAML (models for --perception onnx, gains, bands)")
    p.add_argument("--duration", type=float, default=None, help="scenario seconds (default: the scenario's)")
    p.add_argument("--video", action="store_true", help="also write an annotated MP4 of the camera view")
    p.add_argument("--rgb", action="store_true", help="render the RGB frame even when nothing needs it (benchmark)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--protocol", default="paper", choices=("paper",), help="dataset protocol (with `dataset`)")
    p.add_argument("--frames", type=int, default=None, help="dataset: frames per static setting")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action == "dataset":
        return _dataset(args)
    from sim_sitl.scenario import list_scenarios, load_scenario

    if args.list:
        for name in list_scenarios():
            sc = load_scenario(name)
            print(f"{name:14s} {sc.duration_s:5.0f} s  {sc.description}")
        return 0
    from neo_flight.config import load_config
    from sim_sitl.runner import RunOptions, SimRunner

    cfg = load_config(args.config) if args.config else None
    scenario = load_scenario(args.scenario)
    seed = scenario.seed if args.seed is None else args.seed
    out = Path(args.out or Path("runs") / f"{scenario.name}-{seed}")
    bar = _ProgressBar()
    opts = RunOptions(scenario=scenario, seed=seed, out_dir=out, realtime=args.realtime, vehicle=args.vehicle,
                      link_url=args.link, perception=args.perception, duration=args.duration, video=args.video, rgb=args.rgb,
                      plots=not args.no_plots, config=cfg, progress=bar)
    print(f"neo-flight sim: scenario {scenario.name}, seed {seed}, vehicle {args.vehicle}, "
          f"perception {args.perception}, {'real time' if args.realtime else 'lockstep'} (Ctrl-C lands and stops)")
    runner = SimRunner(opts)
    try:
        metrics = runner.run()
    except KeyboardInterrupt:
        print("\ninterrupted: the mission landed the drone before exiting", file=sys.stderr)
        return 130
    bar.done()
    _print_summary(metrics, out)
    return 0


def _print_summary(m: dict, out: Path) -> None:
    f, c = m["follow"], m["cues"]
    filt = m["vip_distance_error_m"]["filtered"]
    rt = m["realtime_factor"]
    print(f"simulated {m['sim_seconds']:.1f} s in {m['wall_seconds']:.1f} s (realtime factor {rt:.1f}x)")
    print(f"outcome: {m['failsafe']['outcome']}; collisions: {m['collisions']}")
    if f["time_in_band_frac"] is not None:
        print(f"time in [2, 4] m: {100 * f['time_in_band_frac']:.1f} %  closest: {f['min_vip_distance_m']:.2f} m  "
              f"h' RMS error: {f['h_offset_rms_error_m']:.3f} m")
    if filt.get("median_abs") is not None:
        print(f"filtered VIP distance error: median {filt['median_abs']:.3f} m, p95 {filt['p95_abs']:.3f} m")
    if c["recall"] is not None:
        print(f"hazards: {c['hazards_cued']}/{c['hazards_true']} cued, {c['false_alarms_per_min']:.2f} false alarms/min")
    print(f"setpoints: {m['setpoint_rate_hz'] or 0:.1f} Hz")
    for ev in m["failsafe"]["events"][-4:]:
        print(f"  t={ev['t']:6.1f}  {ev['state']:9s} {ev['reason']}")
    print(f"wrote {out}/ (metrics.json, report.md, flight.jsonl, flight.tlog, plots)")


class _ProgressBar:
    """One status line: scenario time, state, VIP distance, hazards."""

    def __init__(self) -> None:
        self._last = 0.0
        self._tty = sys.stdout.isatty()

    def __call__(self, p) -> None:
        now = time.monotonic()
        if now - self._last < (0.2 if self._tty else 5.0):
            return
        self._last = now
        frac = min(1.0, p.scenario_t / max(p.duration, 1e-9))
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        est = f"{p.vip_distance:4.2f}" if p.vip_distance is not None else " -- "
        true = f"{p.true_distance:4.2f}" if p.true_distance is not None else " -- "
        line = (f"[{bar}] {p.scenario_t:5.1f}/{p.duration:.0f} s  {p.state:9s} VIP est {est} m true {true} m  "
                f"hazards {p.hazards}")
        print(("\r" + line) if self._tty else line, end="" if self._tty else "\n", flush=True)

    def done(self) -> None:
        if self._tty:
            print()


def _dataset(args: argparse.Namespace) -> int:
    from sim_sitl.dataset import generate_paper_dataset

    if not args.out:
        print("neo-flight sim dataset: --out DIR is required", file=sys.stderr)
        return 2
    kw = {}
    if args.frames is not None:
        kw["frames_per_setting"] = args.frames
    t0 = time.monotonic()

    def progress(done: int, total: int, sequence: str) -> None:
        print(f"\rrendering {done}/{total} frames ({sequence})", end="", flush=True)

    info = generate_paper_dataset(args.out, seed=args.seed or 0, progress=progress, **kw)
    print(f"\nwrote the paper-protocol dataset to {args.out} in {time.monotonic() - t0:.1f} s")
    if isinstance(info, dict):
        print(json.dumps({k: v for k, v in info.items() if isinstance(v, (int, float, str))}, indent=1))
    return 0
