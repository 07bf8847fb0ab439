"""Telling a dependency outage (the job store or the queue unreachable) from a bug, and riding it out.

An outage is not the client's fault and not a bug: the API answers ``503`` with ``Retry-After``
naming the dependency (never its address), and a worker waits for it with backoff, logging once
when it starts and once when it ends instead of a traceback per try, rather than failing the job.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import redis.exceptions
import sqlalchemy as sa

from app import files

if TYPE_CHECKING:
    from app.queue import JobQueue
    from app.store import Store

log = logging.getLogger("rewrite.outages")

STORE, QUEUE = "job store", "queue"
RETRY_AFTER_SECONDS = 5
_BACKOFF_START, _BACKOFF_MAX = 0.2, 5.0

T = TypeVar("T")


class Unavailable(Exception):
    """A dependency was down for longer than the caller could wait."""

    def __init__(self, dependency: str) -> None:
        super().__init__(f"the {dependency} is unreachable")
        self.dependency = dependency


# The exception types an outage shows up as (:func:`down_dependency` says which ones are).
OUTAGE_ERRORS: tuple[type[Exception], ...] = (sa.exc.DBAPIError, sa.exc.TimeoutError, redis.exceptions.ConnectionError,
                                              redis.exceptions.TimeoutError, redis.exceptions.BusyLoadingError,
                                              Unavailable)


def down_dependency(error: BaseException) -> str | None:
    """Which dependency ``error`` says is unreachable (:data:`STORE` or :data:`QUEUE`), or None
    if it is something else (a bug, bad input). A lost connection, a refused one, a timeout, a
    database shutting down or restarting, SQLite's lock timeout all count."""
    if isinstance(error, (sa.exc.OperationalError, sa.exc.InterfaceError, sa.exc.TimeoutError)):
        return STORE
    if isinstance(error, sa.exc.DBAPIError) and error.connection_invalidated:
        return STORE
    if isinstance(error, (redis.exceptions.ConnectionError, redis.exceptions.TimeoutError,
                          redis.exceptions.BusyLoadingError)):
        return QUEUE
    return None


def retrying(action: Callable[[], T], what: str, log: logging.Logger, *, stop: threading.Event | None = None,
             give_up_after: float | None = None) -> T:
    """Run ``action``, retrying with exponential backoff while a dependency is down.

    Other errors propagate at once. Stops retrying (raising :class:`Unavailable`) when ``stop``
    is set or after ``give_up_after`` seconds; waits for ever otherwise.
    """
    delay = _BACKOFF_START
    started: float | None = None
    while True:
        try:
            result = action()
        except Exception as error:
            dependency = down_dependency(error)
            if dependency is None:
                raise
            now = time.monotonic()
            if started is None:
                started = now
                log.warning("%s: the %s is unreachable (%s); retrying until it is back", what, dependency,
                            type(error).__name__)
            if (stop is not None and stop.is_set()) or (give_up_after is not None and now - started > give_up_after):
                raise Unavailable(dependency) from error
            (stop or threading.Event()).wait(delay)
            delay = min(_BACKOFF_MAX, delay * 2)
            continue
        if started is not None:
            log.warning("%s: the dependency is back after %.1f s", what, time.monotonic() - started)
        return result


def unreachable(store: Store, queue: JobQueue, data_dir: Path, min_free_mb: float) -> tuple[dict[str, str], int | None]:
    """What ``/readyz`` finds broken: ``{"store" | "queue" | "data_dir" | "disk": what is wrong}``
    (the messages name dependencies, never their addresses: ``/readyz`` is unauthenticated), and
    the queue's depth, which the queue's check reads (None if the queue is down): one round trip."""
    down: dict[str, str] = {}
    depth: list[int] = []
    checks = {"store": (store.ping, f"the {STORE} ({store.url.split(':')[0].split('+')[0]}) is unreachable"),
              "queue": (lambda: depth.append(queue.depth()), f"the {QUEUE} is unreachable"),
              "data_dir": (lambda: _probe_write(data_dir), "the data dir is not writable"),
              "disk": (lambda: files.check_space(data_dir, 0, min_free_mb), "the data dir is below its free-space "
                                                                             "floor (REWRITE_MIN_FREE_MB)")}
    for name, (check, message) in checks.items():
        try:
            check()
        except Exception as error:  # noqa: BLE001 - any failure means not ready; logged, not shown
            log.warning("readyz: %s (%s)", message, type(error).__name__)
            down[name] = message
    return down, depth[0] if depth else None


def _probe_write(data_dir: Path) -> None:
    """Write and remove a small file in the data dir."""
    probe_file = data_dir / f".ready-{os.getpid()}"
    probe_file.write_bytes(b"ok")
    probe_file.unlink()
