"""The local backend: at most N runs at once, each in its own worker process.

Each run gets a fresh process forked from a forkserver that has already imported the simulator (so a run
starts in milliseconds, not the seconds of a fresh interpreter). One process per run means the campaign
knows exactly which run a crashed worker was flying, can kill a run that overstays its limit even where
it is stuck in C code, and reads each worker's peak memory. Workers die with the campaign (Linux
PR_SET_PDEATHSIG), so a killed campaign leaves no orphan writing into its folder.
"""
from __future__ import annotations

import ctypes
import dataclasses
import logging
import multiprocessing as mp
import os
import signal
import time
from multiprocessing.connection import wait
from typing import Callable, Sequence

from sim_sitl.campaign.executor import RunTask, execute_run, record_failure

__all__ = ["run_local"]

log = logging.getLogger(__name__)

#: A run that outlives its limit by this much more (its own SIGALRM did not stop it) is killed, s.
HARD_KILL_GRACE_S = 30.0
_PRELOAD = ["sim_sitl.runner", "sim_sitl.campaign.executor"]


def _child(task: RunTask, conn, threads: int | None) -> None:
    _die_with_parent()
    _limit_threads(threads)
    try:
        conn.send(execute_run(task))
    finally:
        conn.close()


def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: workers may outlive a killed campaign
        pass


def _limit_threads(threads: int | None) -> None:
    """One core per worker: OpenCV's own thread pool would only fight the other workers for it."""
    if threads is None:
        return
    import cv2

    cv2.setNumThreads(threads)


def _context() -> mp.context.BaseContext:
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        return ctx
    return mp.get_context("spawn")


def run_local(tasks: Sequence[RunTask], workers: int, on_start: Callable[[RunTask], None],
              on_done: Callable[[dict], None]) -> list[dict]:
    """Fly `tasks` with at most `workers` at once; call on_start/on_done as they go; return the outcomes."""
    ctx = _context()
    queue = list(tasks)
    running: dict = {}  # sentinel -> (process, conn, task, started)
    outcomes: list[dict] = []
    threads = 1 if workers > 1 else None  # None: OpenCV's default
    try:
        while queue or running:
            while queue and len(running) < workers:
                task = dataclasses.replace(queue.pop(0), owner_pid=os.getpid())
                recv, send = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(task, send, threads), name=f"run-{task.key.dir_name}")
                proc.start()
                send.close()
                running[proc.sentinel] = (proc, recv, task, time.monotonic())
                on_start(task)
            ready = wait([*running, *(r[1] for r in running.values())], timeout=0.5)
            for sentinel, (proc, recv, task, started) in list(running.items()):
                outcome = _collect(proc, recv, task, started, sentinel in ready or recv in ready)
                if outcome is None:
                    continue
                del running[sentinel]
                recv.close()
                outcomes.append(outcome)
                on_done(outcome)
    finally:
        for proc, recv, _task, _t in running.values():
            proc.kill()
            proc.join(5)
    return outcomes


def _collect(proc, recv, task: RunTask, started: float, ready: bool) -> dict | None:
    """The run's outcome once its worker has answered or died; None while it is still flying."""
    if ready and recv.poll():
        try:
            outcome = recv.recv()
        except (EOFError, OSError):
            outcome = None
        proc.join(10)
        if outcome is not None:
            return outcome
    if not proc.is_alive():
        proc.join()
        code = proc.exitcode
        why = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        return record_failure(task, "failed", f"the worker process died ({why}) before recording the run")
    limit = task.timeout_s
    if limit and time.monotonic() - started > limit + HARD_KILL_GRACE_S:
        proc.kill()
        proc.join(10)
        return record_failure(task, "timeout", f"the run passed its time limit of {limit:g} s and was killed")
    return None


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
