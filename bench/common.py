"""What the benchmarks share: the bundled ffmpeg, CPU time, and the JSON result every run writes.

A result records the figures a benchmark printed together with what is needed to trust them later:
the command and its options, when, on what machine under what load, and at which commit.
``bench.tables`` reads these files; nothing else writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import imageio_ffmpeg

ROOT = Path(__file__).resolve().parents[1]
RESULTS_DIR = ROOT / "bench" / "results"
FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()

_STARTED = datetime.now(timezone.utc)
_LOAD_AT_START = os.getloadavg()


def _git(*args: str) -> str:
    done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else ""


# The code that runs is the code at the start: a commit made during a long run does not count.
_COMMIT = _git("rev-parse", "HEAD")
_UNCOMMITTED = bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!bench/results"))


def ffmpeg(*args: str | Path, **kwargs: Any) -> subprocess.CompletedProcess:
    """The bundled ffmpeg CLI, quiet, overwriting its output; raises if it fails."""
    return subprocess.run([FFMPEG, "-hide_banner", "-loglevel", "error", "-y", *map(str, args)], check=True, **kwargs)


def cpu_seconds() -> float:
    """CPU time (user + system) of this process and its finished children: less sensitive to a busy
    machine than wall time."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


CLK_TCK = os.sysconf("SC_CLK_TCK")


def process_tree_cpu(pid: int, stop: threading.Event, seen: dict[int, float]) -> None:
    """Until ``stop``: every 0.1 s, the CPU seconds (user + system, all threads) of ``pid`` and its
    descendants, the last value of each kept in ``seen`` (a process's last 0.1 s can be missed).

    Polled from ``/proc`` because the rusage of ``wait4`` misses what a command's own children did
    unless it waited for them: a process pool's workers (started by a fork server) are not.
    """
    while not stop.is_set():
        parents: dict[int, int] = {}
        times: dict[int, float] = {}
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
            times[int(entry.name)] = (int(fields[11]) + int(fields[12])) / CLK_TCK
        for p, t in times.items():
            q = p
            while q in parents and q != pid and q > 1:
                q = parents[q]
            if q == pid:
                seen[p] = max(seen.get(p, 0.0), t)
        stop.wait(0.1)


@dataclass(frozen=True)
class Measured:
    """What :func:`run_measured` saw of one command."""

    wall_s: float
    peak_mb: float
    """Peak resident memory of the command's process (or of a child it waited for, if larger)."""
    cpu_s: float
    """CPU seconds of the command and every process it started (:func:`process_tree_cpu`)."""
    processes: int


def run_measured(argv: list[str], *, env: dict[str, str], cwd: Path, quiet: bool = False) -> Measured:
    """Run ``argv`` to its end and measure it; raises :class:`subprocess.CalledProcessError` if it fails."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, env=env, cwd=cwd, stdout=subprocess.DEVNULL if quiet else None)
    stop, seen = threading.Event(), {}
    poller = threading.Thread(target=process_tree_cpu, args=(child.pid, stop, seen), daemon=True)
    poller.start()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    stop.set()
    poller.join()
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise subprocess.CalledProcessError(child.returncode, argv)
    return Measured(wall, usage.ru_maxrss / 1024, sum(seen.values()), len(seen))


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """``--json PATH``; without it the result goes to ``bench/results/<name>.json`` (see :func:`save`)."""
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="where to write the figures (default: bench/results/<name>.json)")


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as JSON values (anything else is a bug in the caller)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not a JSON value: {value!r}")


def save(name: str, figures: Any, path: Path | None = None) -> Path:
    """Write ``figures`` (what the run printed, as JSON values) with the command, dates, machine load
    and commit to ``path`` (default ``bench/results/<name>.json``); returns the path."""
    path = path or RESULTS_DIR / f"{name}.json"
    module = Path(sys.argv[0]).stem
    result = {
        "name": name,
        "command": shlex.join(["python", "-m", f"bench.{module}", *sys.argv[1:]]),
        "environment": {key: os.environ[key] for key in ("OMP_NUM_THREADS", "REWRITE_GRID_DIR") if key in os.environ},
        "started": _STARTED.isoformat(timespec="seconds"),
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"nproc": os.cpu_count(), "load_at_start": [round(x, 2) for x in _LOAD_AT_START],
                    "load_at_end": [round(x, 2) for x in os.getloadavg()]},
        "commit": _COMMIT,
        "uncommitted_changes": _UNCOMMITTED,
        "figures": figures,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1, default=_plain) + "\n")
    print(f"figures written to {path}", file=sys.stderr)
    return path
