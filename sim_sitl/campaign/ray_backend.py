"""The Ray backend: each run is one Ray task (1 CPU, no retries) that flies the run on the worker, writes its
folder there (the `--out` path must be one the workers share: see the README) and returns its outcome with
the metrics. `--ray local` starts a local Ray with N CPUs; `--ray ADDRESS` joins a running cluster; a Ray
that the caller already started (`ray.init(...)`) is used as it is.
"""
from __future__ import annotations

import logging
from typing import Callable, Sequence

from neo_flight.errors import NeoFlightError
from sim_sitl.campaign.executor import RunTask, execute_run, record_failure

__all__ = ["run_ray", "RayUnavailable"]

log = logging.getLogger(__name__)


class RayUnavailable(NeoFlightError):
    """Ray is not installed or the cluster cannot be reached."""


def _task(task: RunTask) -> dict:
    import cv2

    cv2.setNumThreads(1)  # one CPU per task, as in the local pool
    return execute_run(task)


def _init(address: str, workers: int) -> bool:
    """Start or join Ray; True when this call started it (so it shuts it down afterwards)."""
    try:
        import ray
    except ImportError as exc:
        raise RayUnavailable("--ray needs Ray: pip install 'neo-flight[cluster]'") from exc
    if ray.is_initialized():
        return False
    try:
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - Ray raises many kinds; the operator needs one message
        raise RayUnavailable(f"--ray {address}: cannot start or reach Ray ({type(exc).__name__}: {exc}); "
                             f"check the address (ray status on the head node) or use --ray local") from exc
    return True


def run_ray(tasks: Sequence[RunTask], address: str, workers: int, on_start: Callable[[RunTask], None],
            on_done: Callable[[dict], None]) -> list[dict]:
    """Submit every run as a Ray task and collect the outcomes as they finish."""
    started_here = _init(address, workers)
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(_task)
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending = {remote.remote(t): t for t in tasks}
        order = list(pending)
        for t in tasks[:cpus]:
            on_start(t)
        next_start = min(cpus, len(tasks))
        outcomes = []
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                task = pending.pop(ref)
                outcome = _get(ray, ref, task)
                outcomes.append(outcome)
                on_done(outcome)
                if next_start < len(order):
                    on_start(tasks[next_start])
                    next_start += 1
        return outcomes
    finally:
        if started_here:
            ray.shutdown()


def _get(ray, ref, task: RunTask) -> dict:
    try:
        return ray.get(ref)
    except Exception as exc:  # noqa: BLE001 - a lost worker or task is recorded, never fatal
        log.warning("ray task for %s failed: %s", task.key.dir_name, exc)
        return record_failure(task, "failed", f"the Ray task failed: {type(exc).__name__}: {str(exc)[:500]}")
