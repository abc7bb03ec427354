"""A crash-resilient process pool for per-mesh work (benchmark and batch).

pymeshlab can abort the whole process on some inputs (the notes list
double frees and segfaults no exception can catch), so each task runs in a
worker process and the parent watches it: a worker that dies or exceeds the
time limit is replaced and only its task is reported failed; the others go
on. Workers start with the ``spawn`` method (no inherited threads or
pymeshlab state) and may run under an address-space limit (memory guard).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import wait

__all__ = ["TaskResult", "run_tasks", "peak_rss_mb", "reset_peak_rss"]


@dataclass
class TaskResult:
    """Outcome of one task.

    Attributes
    ----------
    key : the task's key.
    ok : bool
    value : the function's return value (None on failure).
    error : str, what went wrong (None on success).
    seconds : float, wall time in the worker (or until the worker was lost).
    """

    key: object
    ok: bool
    value: object = None
    error: str | None = None
    seconds: float = 0.0


def reset_peak_rss():
    """Reset this process's peak resident set size (Linux; no-op elsewhere)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def peak_rss_mb():
    """Peak resident set size of this process since the last reset, in MiB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker(conn, memory_limit_mb):
    if memory_limit_mb:
        import resource

        limit = int(memory_limit_mb * 1024 * 1024)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        key, func, args, kwargs = msg
        t = time.perf_counter()
        try:
            value = func(*args, **kwargs)
            conn.send((key, True, value, None, time.perf_counter() - t))
        except MemoryError:
            conn.send((key, False, None, f"out of memory (limit {memory_limit_mb} MiB)",
                       time.perf_counter() - t))
        except Exception as exc:  # reported, never raised: one bad mesh must not stop the rest
            detail = f"{type(exc).__name__}: {exc}"
            if not hasattr(exc, "__module__") or not str(type(exc).__module__).startswith(
                    "meshlab_spectral"):
                detail += "\n" + traceback.format_exc(limit=3)
            conn.send((key, False, None, detail, time.perf_counter() - t))


class _Slot:
    def __init__(self, ctx, memory_limit_mb):
        parent, child = ctx.Pipe()
        self.conn = parent
        self.proc = ctx.Process(target=_worker, args=(child, memory_limit_mb), daemon=True)
        self.proc.start()
        child.close()
        self.task = None
        self.started = 0.0

    def kill(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


def run_tasks(func, tasks, jobs=None, *, timeout=None, memory_limit_mb=None, on_result=None):
    """Run ``func(*args, **kwargs)`` for every task in worker processes.

    Parameters
    ----------
    func : picklable module-level callable.
    tasks : iterable of (key, args, kwargs).
    jobs : int, worker processes (default: all cores).
    timeout : float, seconds per task; a task over it is killed and failed.
    memory_limit_mb : float, address-space limit per worker.
    on_result : callable(TaskResult), called in the parent as results arrive.

    Returns
    -------
    list of TaskResult in completion order.
    """
    tasks = list(tasks)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks) or 1))
    ctx = mp.get_context("spawn")
    # One BLAS/OpenMP thread per worker: the pool is the parallelism. Spawned
    # children read these at start-up, before numpy loads; replacement workers
    # start during the run, so the variables stay set until it ends and are
    # then removed again (the caller's environment is left as it was).
    added = [var for var in _THREAD_VARS if var not in os.environ]
    for var in added:
        os.environ[var] = "1"
    try:
        return _run(ctx, func, tasks, jobs, timeout, memory_limit_mb, on_result)
    finally:
        for var in added:
            os.environ.pop(var, None)


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _run(ctx, func, tasks, jobs, timeout, memory_limit_mb, on_result):
    pending = list(reversed(tasks))
    slots = [_Slot(ctx, memory_limit_mb) for _ in range(jobs)]
    results = []

    def finish(res):
        results.append(res)
        if on_result is not None:
            on_result(res)

    try:
        while pending or any(s.task is not None for s in slots):
            for i, s in enumerate(slots):
                if s.task is None and pending:
                    if not s.proc.is_alive():
                        s.kill()
                        slots[i] = s = _Slot(ctx, memory_limit_mb)
                    key, args, kwargs = pending.pop()
                    s.conn.send((key, func, tuple(args), dict(kwargs)))
                    s.task, s.started = key, time.perf_counter()
            busy = [s for s in slots if s.task is not None]
            if not busy:
                continue
            now = time.perf_counter()
            wait_for = None
            if timeout:
                wait_for = max(0.0, min(s.started + timeout - now for s in busy))
            ready = wait([s.conn for s in busy] + [s.proc.sentinel for s in busy],
                         timeout=wait_for)
            for i, s in enumerate(slots):
                if s.task is None:
                    continue
                if s.conn in ready:
                    try:
                        key, ok, value, error, secs = s.conn.recv()
                    except (EOFError, OSError):
                        ready.append(s.proc.sentinel)
                    else:
                        s.task = None
                        finish(TaskResult(key, ok, value, error, secs))
                        continue
                elapsed = time.perf_counter() - s.started
                if s.proc.sentinel in ready or not s.proc.is_alive():
                    s.proc.join(1)
                    code = s.proc.exitcode
                    why = (f"signal {-code}" if code is not None and code < 0 else f"exit code {code}")
                    finish(TaskResult(s.task, False, None,
                                      f"worker process died ({why}) - a crash inside pymeshlab "
                                      "or the memory limit", elapsed))
                    s.kill()
                    slots[i] = _Slot(ctx, memory_limit_mb)
                elif timeout and elapsed > timeout:
                    finish(TaskResult(s.task, False, None, f"timed out after {timeout:g} s",
                                      elapsed))
                    s.kill()
                    slots[i] = _Slot(ctx, memory_limit_mb)
    finally:
        for s in slots:
            try:
                s.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for s in slots:
            s.proc.join(2)
            if s.proc.is_alive():
                s.proc.kill()
    return results
