"""``--timeout`` for a run: a watchdog child process that stops this one (a timer thread would wait for a native filter to return)."""

from __future__ import annotations

import os
import sys


_WATCHDOG = r"""
import os, signal, sys, time
pid, seconds, what = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
deadline = time.monotonic() + seconds
while time.monotonic() < deadline:
    time.sleep(min(0.5, max(deadline - time.monotonic(), 0.01)))
    if os.getppid() != pid:  # the run ended (this process was handed to init)
        sys.exit(0)
sys.stderr.write(f"meshlab-spectral: {what}: time limit of {seconds:g} s reached, stopping "
                 "(OUT is not written)\n")
sys.stderr.flush()
os.kill(pid, signal.SIGTERM)
"""


class _Watchdog:
    """A child process that sends SIGTERM to this one after ``seconds``.

    A timer inside this process would wait for pymeshlab: a native filter does not return
    to Python (nor let another Python thread run) until it is done.
    """

    def __init__(self, seconds, what):
        import subprocess

        self.proc = subprocess.Popen([sys.executable, "-c", _WATCHDOG, str(os.getpid()),
                                      repr(float(seconds)), what], stdin=subprocess.DEVNULL)

    def stop(self):
        self.proc.kill()
        self.proc.wait()
