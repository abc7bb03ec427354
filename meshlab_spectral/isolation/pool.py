"""A crash-resilient process pool for per-mesh work (benchmark and batch).

pymeshlab can abort the whole process on some inputs (double frees and
segfaults no exception can catch), so each task runs in a worker process
and the parent watches it: a worker that dies or exceeds the time limit is
replaced and only its task is reported failed; the others go on. Workers
are fresh interpreters (:mod:`.worker`, no inherited threads or pymeshlab
state, the caller's ``__main__`` never re-run) with one BLAS thread each,
and may run under an address-space limit (memory guard).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait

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


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class _Slot:
    """One worker: ``python -m meshlab_spectral.isolation.worker`` on two private pipes."""

    def __init__(self, memory_limit_mb, env):
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        # The parent's sys.path before anything is imported (python -m would put the
        # working directory first and could import another copy of the package).
        boot = (f"import sys; sys.path[:] = {list(sys.path)!r}; "
                "from meshlab_spectral.isolation.worker import main; "
                f"main([{str(to_child_r)!r}, {str(from_child_w)!r}])")
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", boot],
                pass_fds=(to_child_r, from_child_w), env=env, stdin=subprocess.DEVNULL,
                close_fds=True)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self.send_conn = Connection(to_child_w, readable=False)
        self.conn = Connection(from_child_r, writable=False)
        self.send_conn.send((list(sys.path), memory_limit_mb))
        self.task = None
        self.started = 0.0

    def alive(self):
        return self.proc.poll() is None

    def exit_reason(self):
        try:
            code = self.proc.wait(2)
        except subprocess.TimeoutExpired:
            code = None
        return f"signal {-code}" if code is not None and code < 0 else f"exit code {code}"

    def kill(self):
        if self.alive():
            self.proc.kill()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            pass
        for c in (self.conn, self.send_conn):
            try:
                c.close()
            except OSError:
                pass


def _importable(func):
    """``func``, in a form a worker can unpickle.

    A function of the script being run lives in ``__main__``, which a worker
    cannot import: it is sent as a :class:`_ScriptFunction` (the script's file
    and the function's name), which the worker imports from the file. Nothing
    is imported or run in the caller's process for it.
    """
    if getattr(func, "__module__", None) != "__main__":
        return func
    path = getattr(sys.modules["__main__"], "__file__", None)
    if not path:
        raise ValueError(f"{func.__name__} is defined in an interactive __main__: move it into "
                         "a module the workers can import")
    return _ScriptFunction(os.path.abspath(path), func.__name__)


@dataclass(frozen=True)
class _ScriptFunction:
    """A function of a script, called in a worker: the script is imported there
    from its file under the file's name (its ``if __name__ == "__main__"`` part
    does not run), once per worker."""

    path: str
    name: str

    def __call__(self, *args, **kwargs):
        import importlib.util

        module_name = os.path.splitext(os.path.basename(self.path))[0]
        module = sys.modules.get(module_name)
        if module is None or getattr(module, "__file__", None) != self.path:
            spec = importlib.util.spec_from_file_location(module_name, self.path)
            if spec is None or spec.loader is None:
                raise ImportError(f"cannot import {self.path}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[module_name] = module
            spec.loader.exec_module(module)
        return getattr(module, self.name)(*args, **kwargs)


def worker_env():
    """The workers' environment: the caller's, with one BLAS/OpenMP thread unless
    the caller chose a number (the pool is the parallelism)."""
    env = dict(os.environ)
    for var in _THREAD_VARS:
        env.setdefault(var, "1")
    return env


def run_tasks(func, tasks, jobs=None, *, timeout=None, memory_limit_mb=None, on_result=None):
    """Run ``func(*args, **kwargs)`` for every task in worker processes.

    Workers are fresh interpreters with the caller's ``sys.path`` (see
    :mod:`.worker`), not multiprocessing children: the caller's ``__main__`` is
    never re-executed, so this works from scripts without a ``__main__``
    guard, notebooks and standard input. A function defined in the script
    being run is imported from the script's file by name, in the workers
    only. The caller's environment and ``sys.modules`` are not changed.

    Parameters
    ----------
    func : picklable module-level callable (importable from the caller's ``sys.path``).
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
    func = _importable(func)
    env = worker_env()
    pending = list(reversed(tasks))
    slots = [_Slot(memory_limit_mb, env) for _ in range(jobs)]
    results = []

    def finish(res):
        results.append(res)
        if on_result is not None:
            on_result(res)

    def replace(i):
        slots[i].kill()
        slots[i] = _Slot(memory_limit_mb, env)

    try:
        while pending or any(s.task is not None for s in slots):
            for i, s in enumerate(slots):
                if s.task is None and pending:
                    if not s.alive():
                        replace(i)
                        s = slots[i]
                    key, args, kwargs = pending.pop()
                    try:
                        s.send_conn.send((key, func, tuple(args), dict(kwargs)))
                    except (BrokenPipeError, OSError):
                        pending.append((key, args, kwargs))
                        replace(i)
                        continue
                    s.task, s.started = key, time.perf_counter()
            busy = [s for s in slots if s.task is not None]
            if not busy:
                continue
            wait_for = None
            if timeout:
                wait_for = max(0.0, min(s.started + timeout - time.perf_counter() for s in busy))
            ready = wait([s.conn for s in busy], timeout=wait_for)
            for i, s in enumerate(slots):
                if s.task is None:
                    continue
                elapsed = time.perf_counter() - s.started
                if s.conn in ready:
                    try:
                        key, ok, value, error, secs = s.conn.recv()
                    except (EOFError, OSError):
                        # The worker died mid-task: its pipe closed.
                        finish(TaskResult(s.task, False, None,
                                          f"worker process died ({s.exit_reason()}) - a crash "
                                          "inside pymeshlab or the memory limit", elapsed))
                        replace(i)
                    else:
                        s.task = None
                        finish(TaskResult(key, ok, value, error, secs))
                elif timeout and elapsed > timeout:
                    finish(TaskResult(s.task, False, None, f"timed out after {timeout:g} s",
                                      elapsed))
                    replace(i)
    finally:
        for s in slots:
            try:
                s.send_conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for s in slots:
            try:
                s.proc.wait(2)
            except subprocess.TimeoutExpired:
                s.proc.kill()
            s.kill()
    return results
