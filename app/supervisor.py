"""Keeps N worker processes (``python -m app.worker``) running beside ``rewrite serve``.

Workers are separate processes, not threads: the pipeline is CPU-bound Python/numpy, and a crash
or an out-of-memory kill of one must not take the API down. A worker that dies is restarted
(its job is recovered through its lease, see :mod:`app.worker`).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time

log = logging.getLogger("rewrite.supervisor")

# One thread per numeric library per worker: N workers should use N cores, not N x cores.
PARENT_ENV = "REWRITE_SUPERVISOR_PID"  # a worker whose supervisor is gone stops (see app.worker)
_SINGLE_THREADED = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                           "NUMEXPR_NUM_THREADS")}


class Supervisor:
    """``count`` worker processes, restarted when they exit, stopped together."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.processes: list[subprocess.Popen[bytes]] = []
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="supervisor", daemon=True)

    def _spawn(self) -> subprocess.Popen[bytes]:
        """One worker process, single-threaded and told our pid (it stops if we are gone)."""
        env = {**_SINGLE_THREADED, **os.environ, PARENT_ENV: str(os.getpid())}
        return subprocess.Popen([sys.executable, "-m", "app.worker"], env=env)

    def start(self) -> None:
        """Start the workers and the thread that restarts those that die."""
        self.processes = [self._spawn() for _ in range(self.count)]
        if self.count:
            self._thread.start()

    def _watch(self) -> None:
        """Restart workers that exit, pausing when they keep dying (a broken setup, not a crash)."""
        restarts: list[float] = []
        while not self._stopping.wait(0.5):
            for index, process in enumerate(self.processes):
                if process.poll() is None or self._stopping.is_set():
                    continue
                restarts = [t for t in restarts if t > time.monotonic() - 60] + [time.monotonic()]
                if len(restarts) > 5 * self.count:
                    log.error("workers keep dying (%d restarts in a minute); waiting before the next", len(restarts))
                    self._stopping.wait(10)
                log.warning("worker %d exited with %s; starting a new one", process.pid, process.returncode)
                self.processes[index] = self._spawn()

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM (a worker hands its running job back to the queue), then SIGKILL stragglers."""
        self._stopping.set()
        for process in self.processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for process in self.processes:
            try:
                process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
