"""What the workers ask of the store about the jobs they run: claim one (with the per-owner
running limit), report progress and renew the lease, end the run (fenced to it), give it back;
and the sweep's recovery of abandoned runs and lost queue messages."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import sqlalchemy as sa

from app.records import DUB_JOB, SUBJECT_JOB, Job, JobState
from app.store.engine import Database
from app.store.schema import CANCELED, FAILED, QUEUED, RUNNING, Row, ended, fence, jobs, subjects, workers


class Runs(Database):
    """Running jobs: claims, leases, ends and recovery."""

    def claim(self, job_id: str, worker: str, lease_seconds: float,
              running_limit: Callable[[str], int | None] | None = None) -> Job | None:
        """Start a run of a queued job: the returned job has the new ``attempt`` number; None if
        the job is not queued (canceled, already taken, finished) or if its owner already has
        ``running_limit(owner)`` jobs running (it stays queued; the sweep offers it again).

        Claims of one owner's jobs are serialised (SQLite: the write lock taken at ``BEGIN``;
        PostgreSQL: a transaction-scoped advisory lock on the owner), so concurrent workers cannot
        both pass the running limit."""
        now = time.time()
        with self.write() as conn:
            owner = conn.execute(sa.select(jobs.c.owner).where(jobs.c.id == job_id, jobs.c.state == QUEUED)).scalar()
            limit = running_limit(owner) if owner is not None and running_limit is not None else None
            if limit is not None:
                if conn.dialect.name == "postgresql":
                    conn.execute(sa.select(sa.func.pg_advisory_xact_lock(sa.func.hashtext(owner))))
                running = conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
                    jobs.c.owner == owner, jobs.c.state == RUNNING)).scalar_one()
                if running >= limit:
                    return None
            claimed = conn.execute(jobs.update().where(jobs.c.id == job_id, jobs.c.state == QUEUED).values(
                state=RUNNING, attempt=jobs.c.attempt + 1, worker=worker, lease_until=now + lease_seconds,
                started_at=sa.func.coalesce(jobs.c.started_at, now), updated_at=now, stage=None,
                progress=0.0, stages={})).rowcount
            row = conn.execute(sa.select(jobs).where(jobs.c.id == job_id)).first() if claimed else None
        return Job(**row._mapping) if row else None

    def report_progress(self, job_id: str, attempt: int, *, lease_seconds: float, stage: str | None = None,
                        progress: float | None = None, stages: dict[str, float] | None = None) -> bool | None:
        """Renew the lease (and record progress). Returns whether cancellation was requested, or
        None if this run lost the job (lease expired and it was re-queued, or it ended)."""
        now = time.time()
        values: dict[str, Any] = {"lease_until": now + lease_seconds}
        if stage is not None:
            values.update(stage=stage, progress=progress, stages=stages, updated_at=now)
        with self.write() as conn:
            if not conn.execute(jobs.update().where(fence(job_id, attempt)).values(**values)).rowcount:
                return None
            return bool(conn.execute(sa.select(jobs.c.cancel_requested).where(jobs.c.id == job_id)).scalar_one())

    def finish(self, job_id: str, attempt: int, state: JobState, *, subject: dict[str, Any] | None = None,
               result_bytes: int = 0,
               **values: Any) -> bool:
        """End a run (fenced): state and result fields (``result_bytes`` is added to the job's
        stored bytes), and for a subject's analysis the built subject (``path``, ``report``) in
        the same transaction, so a subject is ready exactly when its job has succeeded."""
        if result_bytes:
            values["stored_bytes"] = sa.func.coalesce(jobs.c.stored_bytes, 0) + result_bytes
        with self.write() as conn:
            done = conn.execute(jobs.update().where(fence(job_id, attempt)).values(
                state=state, **ended(time.time()), **values)).rowcount
            if done and subject is not None:
                subject_id = conn.execute(sa.select(jobs.c.subject_id).where(jobs.c.id == job_id)).scalar_one()
                conn.execute(subjects.update().where(subjects.c.id == subject_id).values(**subject))
        return bool(done)

    def release(self, job_id: str, attempt: int) -> bool:
        """Give a job back to the queue (the worker is shutting down)."""
        now = time.time()
        with self.write() as conn:
            return bool(conn.execute(jobs.update().where(fence(job_id, attempt)).values(
                state=QUEUED, lease_until=None, worker=None, enqueued_at=now, updated_at=now)).rowcount)

    def waiting_for_subject(self, subject_id: str) -> list[str]:
        """Queued dub jobs of a subject (created while it was still being analysed)."""
        with self.read() as conn:
            return list(conn.execute(sa.select(jobs.c.id).where(
                jobs.c.subject_id == subject_id, jobs.c.kind == DUB_JOB, jobs.c.state == QUEUED)).scalars())

    def fail_waiting(self, subject_id: str, code: str, message: str) -> int:
        """Fail the queued dub jobs of a subject that will never be ready."""
        now = time.time()
        with self.write() as conn:
            return conn.execute(jobs.update().where(
                jobs.c.subject_id == subject_id, jobs.c.kind == DUB_JOB, jobs.c.state == QUEUED).values(
                state=FAILED, error_code=code, error_message=message, **ended(now))).rowcount

    def mark_enqueued(self, job_ids: Sequence[str]) -> None:
        """Record that these jobs were (re-)queued now, so the sweep does not queue them again."""
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id.in_(list(job_ids))).values(enqueued_at=time.time()))

    @staticmethod
    def _abandoned(now: float, silent_since: float | None) -> sa.ColumnElement[bool]:
        """A running job's lease ran out, or (``silent_since`` given) its worker process has not
        checked in since then (killed: its heartbeat stopped, which shows long before the lease)."""
        expired = jobs.c.lease_until < now
        if silent_since is None:
            return expired
        alive = sa.exists().where(workers.c.id == jobs.c.worker, workers.c.seen_at >= silent_since)
        return sa.or_(expired, ~alive)

    def expired_runs(self, silent_since: float | None = None) -> list[Row]:
        """Running jobs whose worker died or hangs (see :meth:`_abandoned`)."""
        with self.read() as conn:
            columns = (jobs.c.id, jobs.c.attempt, jobs.c.kind, jobs.c.subject_id, jobs.c.lease_until)
            rows = conn.execute(sa.select(*columns).where(
                jobs.c.state == RUNNING, self._abandoned(time.time(), silent_since))).all()
        return [dict(r._mapping) for r in rows]

    def recover(self, job_id: str, attempt: int, max_attempts: int,
                silent_since: float | None = None) -> JobState | None:
        """Take an abandoned run back: re-queue it, or end it if canceled meanwhile or out of
        attempts. Returns the new state, or None if someone else already did."""
        now = time.time()
        still_expired = sa.and_(fence(job_id, attempt), self._abandoned(now, silent_since))
        final = ended(now)
        with self.write() as conn:
            row = conn.execute(sa.select(jobs.c.cancel_requested).where(still_expired)).first()
            if row is None:
                return None
            if row.cancel_requested:
                conn.execute(jobs.update().where(still_expired).values(state=CANCELED, **final))
                return CANCELED
            if attempt >= max_attempts:
                conn.execute(jobs.update().where(still_expired).values(
                    state=FAILED, error_code="worker_lost",
                    error_message=f"the worker running this job stopped {attempt} times (crash or out of "
                                  "memory); the input may be too large for the workers", **final))
                return FAILED
            conn.execute(jobs.update().where(still_expired).values(
                state=QUEUED, worker=None, lease_until=None, enqueued_at=now, updated_at=now))
            return QUEUED

    def stale_queued(self, older_than: float) -> list[Row]:
        """Queued jobs last enqueued before ``older_than`` whose subject is ready (or that build
        one): candidates for a lost queue message."""
        query = (sa.select(jobs.c.id, jobs.c.kind, jobs.c.subject_id)
                 .select_from(jobs.outerjoin(subjects, subjects.c.id == jobs.c.subject_id))
                 .where(jobs.c.state == QUEUED, sa.func.coalesce(jobs.c.enqueued_at, 0) < older_than,
                        sa.or_(jobs.c.kind == SUBJECT_JOB, subjects.c.path.is_not(None))))
        with self.read() as conn:
            return [dict(r._mapping) for r in conn.execute(query).all()]
