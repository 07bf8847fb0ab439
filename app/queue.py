"""The job queue: huey, on SQLite in the data dir by default or on Redis (``REWRITE_QUEUE_URL``).

A message carries only a job id and means "job X may be runnable". Whether it is, and which run
it is, is decided by the job store (:meth:`app.store.Store.claim`), so a duplicated message is
harmless and a lost one is found again by the sweep (:mod:`app.worker`).
"""

from __future__ import annotations

from collections.abc import Callable

import redis
from huey import Huey, RedisHuey, SqliteHuey

from app.settings import ConfigError, Settings

RUN_JOB = "rewrite.run_job"


class JobQueue:
    """A huey instance with the one task the service has: run a job. Workers pass the
    ``handler`` that runs it; the API only enqueues."""

    def __init__(self, settings: Settings, handler: Callable[[str], None] | None = None) -> None:
        url = settings.queue_url
        if url.startswith(("redis://", "rediss://", "unix://")):
            # bounded waits (longer than huey's 1 s blocking read): a Redis that does not answer
            # is an outage, not a hung request or worker
            pool = redis.ConnectionPool.from_url(url, socket_connect_timeout=3, socket_timeout=5)
            self.huey: Huey = RedisHuey(settings.queue_name, connection_pool=pool, results=False)
        elif not url:
            settings.data_dir.mkdir(parents=True, exist_ok=True)
            self.huey = SqliteHuey(settings.queue_name, filename=str(settings.data_dir / "queue.sqlite3"),
                                   results=False, timeout=30)
        else:
            raise ConfigError(f"REWRITE_QUEUE_URL={url!r}: use redis://HOST:PORT/DB, or leave it unset "
                              "for the embedded queue in the data dir")
        self.blocking = bool(self.huey.storage.blocking)

        def run_job(job_id: str) -> None:
            if handler is None:
                raise RuntimeError("this process only enqueues jobs; run them with `rewrite worker`")
            handler(job_id)

        self._task = self.huey.task(name=RUN_JOB)(run_job)

    def enqueue(self, job_id: str) -> None:
        """Tell the workers that job ``job_id`` may be runnable (a duplicate message is harmless)."""
        self.huey.enqueue(self._task.s(job_id))

    def pending_job_ids(self) -> set[str]:
        """Job ids of the messages still waiting in the queue."""
        return {str(task.args[0]) for task in self.huey.pending() if task.args}

    def depth(self) -> int:
        """Messages waiting in the queue (``/readyz``, ``/metrics``)."""
        return int(self.huey.pending_count())
