"""The worker registry (who is alive, for ``/readyz`` and for taking over a killed worker's job)
and the counts behind ``/metrics``."""

from __future__ import annotations

import time
from collections.abc import Sequence

import sqlalchemy as sa

from app.store.engine import Database
from app.store.schema import SUCCEEDED, Row, fence, jobs, workers


class Registry(Database):
    """Live workers and job counts."""

    def worker_seen(self, worker: str, host: str, pid: int, started_at: float,
                    run: tuple[str, int] | None = None, lease_seconds: float = 0.0) -> bool | None:
        """Record that a worker is alive (and forget workers not seen for an hour); with ``run``
        (job id, attempt), renew that run's lease in the same transaction (one write per
        heartbeat, which matters under SQLite's single writer) and answer as :meth:`report_progress`."""
        now = time.time()
        with self.write() as conn:
            if not conn.execute(workers.update().where(workers.c.id == worker).values(seen_at=now)).rowcount:
                conn.execute(workers.insert().values(id=worker, host=host, pid=pid, started_at=started_at, seen_at=now))
            conn.execute(workers.delete().where(workers.c.seen_at < now - 3600))
            if run is None:
                return None
            if not conn.execute(jobs.update().where(fence(*run)).values(lease_until=now + lease_seconds)).rowcount:
                return None
            return bool(conn.execute(sa.select(jobs.c.cancel_requested).where(jobs.c.id == run[0])).scalar_one())

    def worker_gone(self, worker: str) -> None:
        """Forget a worker that stopped cleanly, so ``/readyz`` stops counting it at once."""
        with self.write() as conn:
            conn.execute(workers.delete().where(workers.c.id == worker))

    def live_workers(self, within_seconds: float) -> list[Row]:
        """Workers seen within the last ``within_seconds``."""
        with self.read() as conn:
            rows = conn.execute(sa.select(workers).where(workers.c.seen_at >= time.time() - within_seconds)).all()
        return [dict(r._mapping) for r in rows]

    def job_counts(self) -> list[Row]:
        """``(kind, state, error_code, n)`` over all jobs, for /metrics."""
        query = sa.select(jobs.c.kind, jobs.c.state, jobs.c.error_code, sa.func.count().label("n")).group_by(
            jobs.c.kind, jobs.c.state, jobs.c.error_code)
        with self.read() as conn:
            return [dict(r._mapping) for r in conn.execute(query).all()]

    def duration_histogram(self, bounds: Sequence[float]) -> list[Row]:
        """Per kind: count of succeeded jobs with run time <= each bound, total count and sum."""
        seconds = jobs.c.finished_at - jobs.c.started_at
        columns = [sa.func.sum(sa.case((seconds <= b, 1), else_=0)).label(f"le_{i}") for i, b in enumerate(bounds)]
        query = (sa.select(jobs.c.kind, sa.func.count().label("count"), sa.func.sum(seconds).label("sum"), *columns)
                 .where(jobs.c.state == SUCCEEDED, jobs.c.started_at.is_not(None)).group_by(jobs.c.kind))
        with self.read() as conn:
            return [dict(r._mapping) for r in conn.execute(query).all()]
