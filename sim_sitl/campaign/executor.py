"""One campaign run, as executed on a worker (a local process or a Ray task).

A run is one lockstep `neo-flight sim` run with plots off, written into `runs/.tmp-<name>-<random>/`:
metrics.json, flight.jsonl, report.md, the worker's log (run.log) and result.json (status, error, expect
check). When it is complete the finished-run marker is written into it and the folder is renamed to
`runs/<name>/` in one `os.replace`, so a folder under its final name is always a finished run. A run that
raises or passes its time limit is recorded the same way, with status `failed` / `timeout` and its error.
"""
from __future__ import annotations

import json
import logging
import os
import resource
import shutil
import signal
import threading
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from neo_flight.run_dir import is_finished, mark_finished
from sim_sitl.campaign.spec import Profile, RunKey, scenario_with_profile

__all__ = ["RUN_COMMAND", "RunTask", "RunTimeout", "execute_run", "record_failure", "read_outcome", "WALL_CLOCK_KEYS"]

#: The command named in each run folder's finished-run marker.
RUN_COMMAND = "campaign-run"
RESULT_FILE = "result.json"
#: metrics.json keys that measure the wall clock (they differ between repeats; everything else may not).
WALL_CLOCK_KEYS = ("wall_seconds", "realtime_factor")

log = logging.getLogger(__name__)


class RunTimeout(BaseException):
    """The run passed its time limit (a BaseException, so the mission's own error handling cannot swallow it)."""


@dataclass(frozen=True)
class RunTask:
    key: RunKey
    profile: Profile
    runs_dir: str
    duration_s: float | None = None
    timeout_s: float | None = None
    extra: dict = field(default_factory=dict)
    #: The local campaign process: a worker that outlives it (killed campaign) does not commit its run.
    owner_pid: int | None = None


def execute_run(task: RunTask) -> dict:
    """Fly one run into its folder (see the module docstring) and return its outcome (with the metrics)."""
    final = Path(task.runs_dir) / task.key.dir_name
    if is_finished(final, RUN_COMMAND):
        return read_outcome(final)
    tmp = Path(task.runs_dir) / f".tmp-{task.key.dir_name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    handler = _log_to(tmp / "run.log")
    t0 = time.perf_counter()
    status, error, metrics, expect = "ok", None, None, None
    try:
        with _time_limit(task.timeout_s):
            metrics, expect = _fly(task, tmp)
    except RunTimeout:
        status, error = "timeout", f"the run passed its time limit of {task.timeout_s:g} s (run_timeout_s)"
    except Exception as exc:  # noqa: BLE001 - a crashing run is recorded, never fatal to the campaign
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        (tmp / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    finally:
        logging.getLogger().removeHandler(handler)
        handler.close()
    outcome = _outcome(task, status, error, metrics, expect, time.perf_counter() - t0)
    if task.owner_pid is not None and not _alive(task.owner_pid):
        log.warning("the campaign that started %s is gone: not committing the run", final.name)
        return outcome  # its temporary folder is swept when the campaign is started again
    return _finalize(tmp, final, outcome)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fly(task: RunTask, out: Path) -> tuple[dict, dict | None]:
    from sim_sitl.gc_tuning import steady_gc
    from sim_sitl.runner import RunOptions, SimRunner

    scenario = scenario_with_profile(task.key.source, task.profile, task.duration_s)
    runner = SimRunner(RunOptions(scenario=scenario, seed=task.key.seed, out_dir=out, plots=False))
    with steady_gc():  # sim_sitl/gc_tuning.py: fewer, cheaper collections; the same results
        metrics = runner.run()
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))  # as written (NaN -> null)
    return metrics, _check_expect(scenario, metrics)


def _check_expect(scenario: Any, metrics: dict) -> dict | None:
    try:
        from sim_sitl.expect import check_expect
    except ImportError:  # the expect checker is not installed in this tree: no pass/fail verdict
        return None
    res = check_expect(scenario.expect, metrics)
    return {"passed": bool(res.passed), "failures": list(res.failures)}


def _outcome(task: RunTask, status: str, error: str | None, metrics: dict | None, expect: dict | None,
             wall_s: float) -> dict:
    return {"scenario": task.key.scenario, "seed": task.key.seed, "profile": task.key.profile,
            "status": status, "error": error, "dir": f"runs/{task.key.dir_name}", "metrics": metrics,
            "expect": expect, "scenario_file": task.key.source, "file_hash": task.key.file_hash,
            "worker": _worker_info(wall_s)}


def _worker_info(wall_s: float) -> dict:
    """Where and how the run flew: its wall and CPU seconds and the worker's peak memory (the process's
    lifetime figures: a local worker flies one run; a Ray worker may have flown earlier ones too)."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"pid": os.getpid(), "host": os.uname().nodename, "wall_s": wall_s,
            "process_cpu_s": ru.ru_utime + ru.ru_stime, "max_rss_mb": ru.ru_maxrss / 1024.0}


def _finalize(tmp: Path, final: Path, outcome: dict) -> dict:
    (tmp / RESULT_FILE).write_text(json.dumps(outcome, indent=1, default=str), encoding="utf-8")
    mark_finished(tmp, RUN_COMMAND, {"status": outcome["status"], "run": final.name})
    try:
        os.replace(tmp, final)
    except OSError:
        if not is_finished(final, RUN_COMMAND):
            raise
        shutil.rmtree(tmp, ignore_errors=True)  # another worker finished the same run first: keep theirs
        return read_outcome(final)
    return outcome


def record_failure(task: RunTask, status: str, error: str) -> dict:
    """Record a run whose worker died (or was killed) before it could record itself."""
    final = Path(task.runs_dir) / task.key.dir_name
    if is_finished(final, RUN_COMMAND):
        return read_outcome(final)
    tmp = Path(task.runs_dir) / f".tmp-{task.key.dir_name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    outcome = _outcome(task, status, error, None, None, 0.0)
    outcome["worker"] = None
    return _finalize(tmp, final, outcome)


def read_outcome(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / RESULT_FILE).read_text(encoding="utf-8"))


def _log_to(path: Path) -> logging.Handler:
    """Send this worker's log records to the run folder while the run flies."""
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.setLevel(logging.INFO)
    root = logging.getLogger()
    root.addHandler(handler)
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.INFO)
    return handler


class _time_limit:
    """Raise `RunTimeout` in this (main) thread after `seconds` of wall time (SIGALRM; no-op elsewhere)."""

    def __init__(self, seconds: float | None) -> None:
        self.seconds = seconds
        self.armed = False

    def __enter__(self) -> "_time_limit":
        if self.seconds and threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGALRM, self._fire)
            signal.setitimer(signal.ITIMER_REAL, float(self.seconds))
            self.armed = True
        return self

    @staticmethod
    def _fire(signum: int, frame: Any) -> None:
        raise RunTimeout()

    def __exit__(self, *exc: Any) -> None:
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._old)
