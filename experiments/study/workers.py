"""Trials in worker processes that can be stopped.

Every trial runs in a worker process (also with one worker), so a trial that
exceeds its wall-clock limit (a custom depth source that hangs, a renderer stuck in
C code) is stopped by killing its worker; the study records the trial as an error
and goes on with a fresh worker. A worker whose process dies (a segfault) is
recorded the same way. Workers never outlive the study: they are killed when the
study ends or is interrupted, and each one dies with its parent (Linux
PR_SET_PDEATHSIG, plus a watchdog thread elsewhere) when the study is killed
with SIGKILL.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from multiprocessing.connection import wait
from typing import Callable, Iterator

# 5x the slowest shipped trial (d435-pbr in the loop, 232 s on an idle 2-core machine)
DEFAULT_TRIAL_TIMEOUT = 1800.0
MAX_TRIALS_PER_WORKER = 20  # a fresh process now and then bounds leaks in native libraries
STARTUP_ALLOWANCE = 300.0  # s a fresh worker may take to start (imports on a loaded machine), not counted


def _die_with_parent(parent_pid: int) -> None:
    """Make this process exit when `parent_pid` goes away, even by SIGKILL."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=watch, daemon=True, name="parent-watchdog").start()


def _serve(conn, fn: Callable, parent_pid: int) -> None:
    """Worker loop: receive a job, send fn(job) back, until None or the pipe closes."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the study's to handle
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(("started", None))  # the wall-clock limit counts from here
        try:
            result = ("done", fn(job))
        except Exception:  # fn's own failures are its to report; this is a bug around it
            result = ("raised", traceback.format_exc(limit=8))
        conn.send(result)


class _Worker:
    def __init__(self, ctx, fn: Callable) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, fn, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.job = None
        self.deadline = 0.0
        self.served = 0

    def give(self, job, limit: float) -> None:
        self.job, self.limit = job, limit
        self.deadline = time.monotonic() + limit + STARTUP_ALLOWANCE  # until it says it started
        self.conn.send(job)

    def stop(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=10)
        self.conn.close()


def run_stoppable(jobs: list, fn: Callable, workers: int, limit: float,
                  on_failure: Callable[[object, str], dict]) -> Iterator[dict]:
    """Yield fn(job) for every job, computed in `workers` processes, in completion order.

    A job still running after `limit` seconds of wall-clock time is stopped (its worker
    killed and replaced) and yields on_failure(job, reason); so does a job whose worker
    died. `fn` must be importable by name (spawned processes pickle it).
    """
    ctx = mp.get_context("spawn")
    pending = list(jobs)
    pool: list[_Worker] = []
    try:
        pool = [_Worker(ctx, fn) for _ in range(min(workers, len(pending)))]
        while pending or any(w.job is not None for w in pool):
            for i, w in enumerate(pool):
                if w.job is None and pending:
                    if w.served >= MAX_TRIALS_PER_WORKER or not w.proc.is_alive():
                        w.stop()
                        pool[i] = w = _Worker(ctx, fn)
                    try:
                        w.give(pending[0], limit)
                    except OSError:  # died while idle: replace it, the job goes out next round
                        w.job = None
                        w.stop()
                        continue
                    pending.pop(0)
            busy = [w for w in pool if w.job is not None]
            if not busy:
                continue  # every idle worker had died: replaced on the next round
            timeout = max(0.0, min(w.deadline for w in busy) - time.monotonic())
            wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout)
            for w in busy:
                result = _collect(w, limit, on_failure)
                if result is not None:
                    w.job, w.served = None, w.served + 1
                    yield result
    finally:
        for w in pool:
            w.stop()


def _collect(w: _Worker, limit: float, on_failure: Callable[[object, str], dict]) -> dict | None:
    """The finished job's result, a failure record (the worker is then stopped), or None."""
    try:
        while w.conn.poll():
            kind, value = w.conn.recv()
            if kind == "done":
                return value
            if kind == "raised":
                return on_failure(w.job, f"its worker raised:\n{value}")
            w.deadline = time.monotonic() + w.limit  # started: the limit runs from now
    except (EOFError, OSError):
        pass  # the worker died mid-send: handled below
    if not w.proc.is_alive():
        w.proc.join(timeout=1)
        code = w.proc.exitcode
        w.stop()
        return on_failure(w.job, f"its worker process died (exit code {code})")
    if time.monotonic() >= w.deadline:
        w.stop()
        return on_failure(w.job, f"it exceeded the wall-clock limit of {limit:g} s (--trial-timeout); "
                                 "its worker was stopped")
    return None
