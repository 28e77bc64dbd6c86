"""`neo-flight campaign`: scenarios × seeds × profiles on a local process pool or a Ray cluster, resumable."""
from __future__ import annotations

import argparse
import sys
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="fly scenarios × seeds × profiles (local pool or Ray), resumable, one report",
                       description="Fly every scenario × profile × seed of SPEC.yaml in lockstep, each run in "
                                   "DIR/runs/<scenario>-<profile>-<seed>-<hash>/, then write DIR/campaign.json and "
                                   "DIR/report.md. Re-running the same command resumes: finished runs are kept.")
    p.add_argument("spec", nargs="?", help="campaign spec YAML")
    p.add_argument("--out", help="campaign folder (required to run)")
    p.add_argument("--workers", type=int, default=None, help="runs at once (default: the CPU count); "
                                                             "with --ray local, the CPUs of the local Ray")
    p.add_argument("--ray", metavar="ADDRESS|local", default=None,
                   help="run the runs as Ray tasks on the cluster at ADDRESS (e.g. ray://head:10001 or auto), "
                        "or on a local Ray started with --workers CPUs")
    p.add_argument("--check", metavar="SPEC", default=None, help="check a spec: list every problem and exit")
    p.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"), default=None,
                   help="compare two campaign folders (A before, B after) and flag regressions (exit 1 if any)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.check:
        return _check(args.check)
    if args.compare:
        return _compare(*args.compare)
    if not args.spec or not args.out:
        print("neo-flight campaign: give SPEC.yaml --out DIR (or --check SPEC, or --compare DIR_A DIR_B)",
              file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"neo-flight campaign: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    from sim_sitl.campaign.local_pool import cpu_count
    from sim_sitl.campaign.report import write_campaign_json, write_report
    from sim_sitl.campaign.run import run_campaign
    from sim_sitl.campaign.spec import load_spec

    spec = load_spec(args.spec)
    workers = args.workers or cpu_count()
    bar = CampaignProgress(workers)
    backend = f"Ray ({args.ray})" if args.ray else f"{workers} local worker(s)"
    print(f"neo-flight campaign: {len(spec.runs())} runs ({len(spec.scenarios)} scenarios × {len(spec.profiles)} "
          f"profiles × {len(spec.seeds)} seeds) on {backend} into {args.out}")
    result = run_campaign(spec, args.out, workers, ray=args.ray, on_plan=bar.plan, on_start=bar.start,
                          on_done=bar.done)
    bar.close()
    body = write_campaign_json(result.out, spec.to_json(), result.outcomes)
    report = write_report(result.out, body)
    s = body["summary"]
    print(f"{s['runs']} runs ({result.resumed} already finished, {result.flown} flown now): {s['ok']} ok, "
          f"{s['failed']} crashed or timed out")
    print(f"wrote {result.out / 'campaign.json'} and {report}")
    return 0


def _check(path: str) -> int:
    from sim_sitl.campaign.spec import check_spec, load_spec

    problems = check_spec(path)
    if problems:
        print(f"{path}: {len(problems)} problem(s):")
        for p in problems:
            print(f"  - {p}")
        return 1
    spec = load_spec(path)
    print(f"{path}: ok ({len(spec.runs())} runs: {len(spec.scenarios)} scenarios × {len(spec.profiles)} profiles × "
          f"{len(spec.seeds)} seeds)")
    return 0


def _compare(a: str, b: str) -> int:
    from sim_sitl.campaign.compare import compare_campaigns, format_comparison
    from sim_sitl.campaign.report import load_campaign

    try:
        ca, cb = load_campaign(a), load_campaign(b)
    except (OSError, ValueError) as exc:
        print(f"neo-flight campaign --compare: cannot read a campaign.json ({exc}); give two campaign folders",
              file=sys.stderr)
        return 2
    cmp = compare_campaigns(ca, cb)
    print(format_comparison(cmp, a, b))
    return 1 if cmp.regressions else 0


class CampaignProgress:
    """One status line (runs done, running, failed, ETA) and a line for each failure."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.total = self.done_n = self.failed = self.running = self.resumed = 0
        self.t0 = time.monotonic()
        self._tty = sys.stdout.isatty()
        self._last = 0.0

    def plan(self, finished: int, todo: int) -> None:
        self.resumed, self.total = finished, finished + todo
        self.done_n = finished
        if finished:
            print(f"resuming: {finished} of {self.total} runs already finished, {todo} to fly")
        self._draw(force=True)

    def start(self, task) -> None:
        self.running += 1
        self._draw()

    def done(self, outcome: dict) -> None:
        self.running = max(0, self.running - 1)
        self.done_n += 1
        if outcome["status"] != "ok":
            self.failed += 1
            msg = f"FAILED {outcome['dir']}: {outcome['status']}: {outcome['error']}"
            print(("\r\033[K" if self._tty else "") + msg, flush=True)
        self._draw(force=True)

    def _eta(self) -> str:
        flown = self.done_n - self.resumed
        left = self.total - self.done_n
        if flown <= 0 or left <= 0:
            return "--"
        s = (time.monotonic() - self.t0) / flown * left
        return f"{int(s // 3600)}h{int(s % 3600 // 60):02d}m" if s >= 3600 else f"{int(s // 60)}m{int(s % 60):02d}s"

    def _draw(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < (0.2 if self._tty else 5.0):
            return
        self._last = now
        frac = self.done_n / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        line = (f"[{bar}] {self.done_n}/{self.total} done, {self.running} running, {self.failed} failed, "
                f"ETA {self._eta()}")
        print(("\r" + line) if self._tty else line, end="" if self._tty else "\n", flush=True)

    def close(self) -> None:
        if self._tty:
            print()
