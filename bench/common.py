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
