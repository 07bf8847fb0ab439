"""Where the service keeps media in the data dir (shared by every API and worker process).

Only server-chosen names are used as paths; a client's filename is kept as metadata only::

    DATA_DIR/uploads/<random>/            an upload being received (moved away or deleted)
    DATA_DIR/jobs/<job id>/input/         the job's validated inputs (video-0.mp4, audio.wav, ...)
    DATA_DIR/jobs/<job id>/work-<n>/      run n writing its output
    DATA_DIR/jobs/<job id>/out-<n>/       run n's finished output (renamed from work-<n> when done)

A run writes only inside its own ``work-<n>`` directory and publishes it with one rename, so a
crash leaves either nothing or a complete directory; the job store records which run won.
"""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path
from typing import Any

from app.errors import ApiError

_RUN_DIR = re.compile(r"^(work|out)-\d+$")


def uploads_dir(data_dir: Path) -> Path:
    """Where uploads are received before they are validated and moved to a job."""
    return data_dir / "uploads"


def job_dir(data_dir: Path, job_id: str) -> Path:
    """Everything of one job: its inputs and its runs."""
    return data_dir / "jobs" / job_id


INPUT = "input"
"""The name of a job's input directory inside its job directory."""


def input_dir(data_dir: Path, job_id: str) -> Path:
    """The job's validated inputs, written once by the API and read by each run."""
    return job_dir(data_dir, job_id) / INPUT


def work_dir(data_dir: Path, job_id: str, attempt: int) -> Path:
    """Where run ``attempt`` writes (no other run touches it)."""
    return job_dir(data_dir, job_id) / f"work-{attempt}"


def out_dir(data_dir: Path, job_id: str, attempt: int) -> Path:
    """Run ``attempt``'s output once complete (renamed from :func:`work_dir`)."""
    return job_dir(data_dir, job_id) / f"out-{attempt}"


def remove_runs(data_dir: Path, job_id: str, keep: Path | None = None) -> None:
    """Delete every run directory of a job except ``keep`` (leftovers of crashed or lost runs)."""
    root = job_dir(data_dir, job_id)
    if not root.is_dir():
        return
    for child in root.iterdir():
        if _RUN_DIR.match(child.name) and child != keep:
            shutil.rmtree(child, ignore_errors=True)


def remove_stale_uploads(data_dir: Path, older_than_seconds: float) -> None:
    """Delete upload directories left by an API process that died mid-request."""
    root = uploads_dir(data_dir)
    if not root.is_dir():
        return
    limit = time.time() - older_than_seconds
    for child in root.iterdir():
        try:
            if child.stat().st_mtime < limit:
                shutil.rmtree(child, ignore_errors=True)
        except FileNotFoundError:
            pass


def check_space(data_dir: Path, incoming: int, floor_mb: float) -> None:
    """507 if writing ``incoming`` bytes would leave less than ``floor_mb`` free in the data dir:
    uploads are refused before the disk is full, so running jobs can still write their results."""
    free = shutil.disk_usage(data_dir).free
    if free - incoming < floor_mb * 1024 * 1024:
        raise ApiError(507, "insufficient_storage", f"the service is short of disk space ({free // 2**20} MB free, "
                                                    f"{floor_mb:g} MB kept free); retry later",
                       headers={"Retry-After": "300"})


def stored_bytes(directories: list[Path], seen: set[tuple[int, int]] | None = None) -> int:
    """Bytes of the files under ``directories``, each file counted once (hard links share bytes;
    pass ``seen`` to count across several calls)."""
    seen = set() if seen is None else seen
    total = 0
    for directory in directories:
        for path in directory.rglob("*"):
            info = path.lstat()
            if path.is_file() and (info.st_dev, info.st_ino) not in seen:
                seen.add((info.st_dev, info.st_ino))
                total += info.st_size
    return total


def relative(data_dir: Path, path: Path) -> str:
    """How the job store records a path: relative to the data dir, which may be mounted elsewhere
    on another host."""
    return os.path.relpath(path, data_dir)


_STORED_INPUT = re.compile(INPUT + r"/(video-(\d+)|audio|background)\.[A-Za-z0-9]+")


def with_client_names(message: str, inputs: dict[str, Any]) -> str:
    """``message`` with each stored input path (``input/video-0.mp4``) followed by the name the
    client uploaded it as, so a failed job says which of the user's files is at fault.

    >>> with_client_names("input/audio.wav: no speech found", {"audio": {"filename": "line 12.wav"}})
    "input/audio.wav ('line 12.wav'): no speech found"
    """
    def named(match: re.Match[str]) -> str:
        if match[2] is not None:
            videos = inputs.get("videos") or []
            described = videos[int(match[2])] if int(match[2]) < len(videos) else None
        else:
            described = inputs.get(match[1])
        filename = described.get("filename") if isinstance(described, dict) else None
        return f"{match[0]} ({filename!r})" if filename else match[0]
    return _STORED_INPUT.sub(named, message)
