"""`neo-flight sim`: a closed-loop simulated VIP-following flight; `neo-flight sim dataset`: paper-protocol data."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from neo_flight.app.commands.cli_args import add_force, interrupted_line, positive_seconds
from neo_flight.app.commands.view_support import add_view_argument


def _latency_seconds(text: str) -> float:
    """--latency: a finite number of seconds in [0, 5]."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, e.g. 0.2, got {text!r}") from None
    if not (0.0 <= v <= 5.0):
        raise argparse.ArgumentTypeError(f"expected 0 to 5 seconds, got {text!r}")
    return v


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
    p.add_argument("--link", default=None, help="MAVLink URL of an external vehicle (e.g. tcp:127.0.0.1:5760); "
                                                "default: the link section of --config")
    p.add_argument("--autopilot", choices=("auto", "ardupilot", "px4"), default=None,
                   help="external vehicle's autopilot (default: the config's link.autopilot, auto)")
    p.add_argument("--perception", choices=("sim", "onnx", "vest"), default="sim")
    p.add_argument("--errors", choices=("realistic", "ideal"), default=None,
                   help="simulated perception errors: realistic (fitted to real networks; the scenario default) "
                        "or ideal (the paper-calibrated upper bound)")
    p.add_argument("--config", default=None, help="flight config YAML (models for --perception onnx, gains, bands)")
    p.add_argument("--duration", type=positive_seconds, default=None, help="scenario seconds (default: the scenario's)")
    p.add_argument("--latency", type=_latency_seconds, default=None, metavar="SECONDS",
                   help="mean perception delay in lockstep (default: the scenario's perception.latency_s)")
    p.add_argument("--video", action="store_true", help="also write an annotated MP4 of the camera view")
    p.add_argument("--rgb", action="store_true", help="render the RGB frame even when nothing needs it (benchmark)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--protocol", default="paper", choices=("paper",), help="dataset protocol (with `dataset`)")
    p.add_argument("--frames", type=int, default=None, help="dataset: frames per static setting")
    add_view_argument(p, "with --realtime: serve the ground view page on [HOST:]PORT (default 127.0.0.1:8765)")
    add_force(p)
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
    if args.view is not None and not args.realtime and args.vehicle == "builtin":
        print("neo-flight sim: --view needs --realtime (a lockstep run is faster than anyone can watch)", file=sys.stderr)
        return 2
    from neo_flight.config import load_config
    from sim_sitl.gc_tuning import steady_gc
    from sim_sitl.runner import RunOptions, SimRunner

    from neo_flight.run_dir import mark_finished, prepare_out_dir

    cfg = load_config(args.config) if args.config else None
    if args.link:
        from neo_flight.config import parse_link_url

        parse_link_url(args.link)  # ConfigError naming what is wrong, before anything starts
    scenario = load_scenario(args.scenario)
    seed = scenario.seed if args.seed is None else args.seed
    out = prepare_out_dir(args.out or Path("runs") / f"{scenario.name}-{seed}", "sim", force=args.force)
    if cfg is not None and cfg.estimation.calibration_file:
        print(f"note: sim calibrates itself in the simulated world; estimation.calibration_file "
              f"({cfg.estimation.calibration_file}) is for the real camera and is not used here")
    bar = _ProgressBar()
    opts = RunOptions(scenario=scenario, seed=seed, out_dir=out, realtime=args.realtime, vehicle=args.vehicle,
                      link_url=args.link, autopilot=args.autopilot, perception=args.perception, errors=args.errors, duration=args.duration, latency=args.latency, video=args.video, rgb=args.rgb,
                      plots=not args.no_plots, config=cfg, progress=bar)
    print(f"neo-flight sim: scenario {scenario.name}, seed {seed}, vehicle {args.vehicle}, "
          f"perception {args.perception}, {_clock_words(args)} (Ctrl-C lands and stops)")
    from neo_flight.app.commands.view_support import SimView

    view = SimView(args.view, opts) if args.view is not None else None
    runner = SimRunner(opts)
    if view is not None:
        view.attach(runner)
    try:
        with steady_gc():  # sim_sitl/gc_tuning.py: fewer, cheaper collections; the same results
            metrics = runner.run()
    except KeyboardInterrupt:
        print(f"\n{interrupted_line(runner.mission)}", file=sys.stderr)
        return 130
    finally:
        if view is not None:
            view.close()
    bar.done()
    _print_summary(metrics, out)
    mark_finished(out, "sim", {"scenario": scenario.name, "seed": seed})
    if runner.mission is not None and runner.mission.interrupts:
        print(interrupted_line(runner.mission), file=sys.stderr)
        return 130
    return 0


def _clock_words(args: argparse.Namespace) -> str:
    """How the run keeps time: an external vehicle's run follows the autopilot's clock, never lockstep."""
    if args.vehicle == "external":
        return "on the autopilot's clock"
    return "real time" if args.realtime else "lockstep"


def _print_summary(m: dict, out: Path) -> None:
    f, c = m["follow"], m["cues"]
    filt = m["vip_distance_error_m"]["filtered"]
    rt = m["realtime_factor"]
    ap = m.get("autopilot_clock")
    if ap:  # an external vehicle: scenario seconds are the autopilot's
        print(f"flew {m['sim_seconds']:.1f} s of the autopilot's clock in {m['wall_seconds']:.1f} s wall (autopilot at "
              f"{ap['rate']:.2f}x wall time; {ap['late_frames']} frames late, worst {ap['worst_late_s']:.2f} s)")
    else:
        print(f"simulated {m['sim_seconds']:.1f} s in {m['wall_seconds']:.1f} s (realtime factor {rt:.1f}x)")
    print(f"outcome: {m['failsafe']['outcome']}; collisions: {m['collisions']}")
    if f["time_in_band_frac"] is not None:
        print(f"time in [2, 4] m: {100 * f['time_in_band_frac']:.1f} %  closest: {f['min_vip_distance_m']:.2f} m  "
              f"h' RMS error: {f['h_offset_rms_error_m']:.3f} m")
    if filt.get("median_abs") is not None:
        print(f"filtered VIP distance error: median {filt['median_abs']:.3f} m, p95 {filt['p95_abs']:.3f} m")
    strict = c.get("strict")
    if strict:  # by object and level (sim_sitl.strict_cues); the lenient keys stay in metrics.json
        imm = strict["by_level"]["imminent"]
        fa = strict["false_alarms_per_min"]
        print(f"hazards (strict): {strict['cued_in_time']}/{strict['episodes']} episodes cued in time "
              f"(imminent {imm['cued_in_time']}/{imm['episodes']}), precision {_pct(strict['precision'])}, "
              f"{fa if fa is not None else 0.0:.2f} false alarms/min")
    elif c["recall"] is not None:
        print(f"hazards: {c['hazards_cued']}/{c['hazards_true']} cued, {c['false_alarms_per_min']:.2f} false alarms/min")
    print(f"setpoints: {m['setpoint_rate_hz'] or 0:.1f} Hz")
    for ev in m["failsafe"]["events"][-4:]:
        print(f"  t={ev['t']:6.1f}  {ev['state']:9s} {ev['reason']}")
    print(f"wrote {out}/ (metrics.json, report.md, flight.jsonl, flight.tlog, plots)")


def _pct(x: float | None) -> str:
    return "--" if x is None else f"{100 * x:.0f} %"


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

    from neo_flight.run_dir import mark_finished, prepare_out_dir

    if not args.out:
        print("neo-flight sim dataset: --out DIR is required", file=sys.stderr)
        return 2
    prepare_out_dir(args.out, "sim dataset", force=args.force)
    kw = {}
    if args.frames is not None:
        kw["frames_per_setting"] = args.frames
    t0 = time.monotonic()

    def progress(done: int, total: int, sequence: str) -> None:
        print(f"\rrendering {done}/{total} frames ({sequence})", end="", flush=True)

    info = generate_paper_dataset(args.out, seed=args.seed or 0, progress=progress, **kw)
    mark_finished(args.out, "sim dataset", {"protocol": args.protocol})
    print(f"\nwrote the paper-protocol dataset to {args.out} in {time.monotonic() - t0:.1f} s")
    if isinstance(info, dict):
        print(json.dumps({k: v for k, v in info.items() if isinstance(v, (int, float, str))}, indent=1))
    return 0
