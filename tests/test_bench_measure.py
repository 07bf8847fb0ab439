"""bench.common.run_measured: the CPU of a command counts its process pool's workers too."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.common import run_measured

POOL = """
import concurrent.futures, multiprocessing
def burn(n):
    total = 0
    for i in range(n):
        total += i * i
    return total
if __name__ == "__main__":
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("forkserver")) as pool:
        print(sum(pool.map(burn, [4_000_000, 4_000_000])))
"""


def test_cpu_of_forkserver_workers_is_counted(tmp_path: Path):
    script = tmp_path / "pool.py"
    script.write_text(POOL)
    run = run_measured([sys.executable, str(script)], env=dict(os.environ), cwd=tmp_path, quiet=True)
    # the workers are the fork server's children, not the command's: wait4's rusage misses them
    child = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.DEVNULL)
    _, _, usage = os.wait4(child.pid, 0)
    own = usage.ru_utime + usage.ru_stime
    assert run.processes >= 4  # the command, the fork server, two workers
    assert run.cpu_s > own + 0.3, (run.cpu_s, own)
    assert run.wall_s > 0 and run.peak_mb > 0


def test_a_failing_command_raises(tmp_path: Path):
    with pytest.raises(subprocess.CalledProcessError):
        run_measured([sys.executable, "-c", "raise SystemExit(3)"], env=dict(os.environ), cwd=tmp_path)
