"""What the API asks of the store: create subjects, batches and jobs atomically with their
idempotency record, read them (keyset pages, newest first), cancel and delete them; and the
retention sweep that expires old dub jobs and idempotency records."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import sqlalchemy as sa

from app.records import DUB_JOB, FINAL_STATES, Batch, Job, JobState, Subject
from app.store.engine import Database
from app.store.schema import (CANCELED, QUEUED, RUNNING, Row, batches, decode_cursor, encode_cursor, ended,
                              idempotency, jobs, subjects)

_RECORDS: dict[str, type[Job] | type[Subject]] = {"jobs": Job, "subjects": Subject}


def _by_id(table: sa.Table, owned: bool) -> sa.Select:
    """A row of ``table`` by id (``:ident``), the owner's only if ``owned`` (``:owner``)."""
    query = sa.select(table).where(table.c.id == sa.bindparam("ident"))
    return query.where(table.c.owner == sa.bindparam("owner")) if owned else query


# Built once: a status call is mostly this lookup, and building and caching a new statement per
# call cost more than running it.
_BY_ID = {(table.name, owned): _by_id(table, owned) for table in (jobs, subjects, batches) for owned in (False, True)}


class Catalog(Database):
    """Subjects, batches and jobs as the API sees them."""

    # --- creating work (API) -------------------------------------------------------------------

    def find_idempotent(self, owner: str, key: str) -> Row | None:
        """The idempotency record of the owner's ``key``: the request's hash and the resource it made."""
        with self.read() as conn:
            row = conn.execute(sa.select(idempotency).where(
                idempotency.c.owner == owner, idempotency.c.key == key)).first()
        return dict(row._mapping) if row else None

    def create(self, *, owner: str, idempotency_key: str | None, request_hash: str, resource: str,
               subject: Subject | None = None, batch: Batch | None = None, new_jobs: Sequence[Job] = ()) -> bool:
        """Insert a subject, a batch and/or jobs with the idempotency record, atomically.

        Returns False (and inserts nothing) when the idempotency key was taken meanwhile by a
        concurrent request; the caller then answers as for a replay.
        """
        try:
            with self.write() as conn:
                if idempotency_key is not None:
                    conn.execute(idempotency.insert().values(
                        owner=owner, key=idempotency_key, request_hash=request_hash,
                        resource=resource, created_at=time.time()))
                if subject is not None:
                    conn.execute(subjects.insert().values(**asdict(subject)))
                if batch is not None:
                    conn.execute(batches.insert().values(**asdict(batch)))
                if new_jobs:
                    conn.execute(jobs.insert(), [asdict(job) for job in new_jobs])
        except sa.exc.IntegrityError:
            if idempotency_key is not None and self.find_idempotent(owner, idempotency_key):
                return False
            raise
        return True

    # --- reading (API) -------------------------------------------------------------------------

    def _get(self, table: sa.Table, owner: str | None, ident: str) -> sa.Row | None:
        """A row by id, or None if it does not exist or belongs to another owner (None = any)."""
        params = {"ident": ident} if owner is None else {"ident": ident, "owner": owner}
        with self.read() as conn:
            return conn.execute(_BY_ID[table.name, owner is not None], params).first()

    def get_job(self, owner: str | None, job_id: str) -> Job | None:
        """A job by id (``owner`` None: any owner's, for the workers)."""
        row = self._get(jobs, owner, job_id)
        return Job(**row._mapping) if row else None

    def get_subject(self, owner: str | None, subject_id: str) -> Subject | None:
        """A subject by id (``owner`` None: any owner's, for the workers)."""
        row = self._get(subjects, owner, subject_id)
        return Subject(**row._mapping) if row else None

    def get_batch(self, owner: str, batch_id: str) -> Batch | None:
        """The owner's batch by id."""
        row = self._get(batches, owner, batch_id)
        return Batch(**row._mapping) if row else None

    def jobs_by_id(self, job_ids: Sequence[str]) -> dict[str, Job]:
        """Several jobs in one query, by id (a page of subjects and their analysis jobs)."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(jobs.c.id.in_(list(job_ids)))).all()
        return {row.id: Job(**row._mapping) for row in rows}

    def batch_jobs(self, batch_id: str) -> list[Job]:
        """A batch's jobs in the order they were submitted."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(jobs.c.batch_id == batch_id)
                                .order_by(jobs.c.created_at, jobs.c.id)).all()
        return [Job(**row._mapping) for row in rows]

    def page(self, table: sa.Table, owner: str, *, limit: int, cursor: str | None = None,
             **filters: Any) -> tuple[list[Job] | list[Subject], str | None]:
        """Newest first, keyset-paginated: ``(records, next_cursor)`` of the ``jobs`` or the
        ``subjects`` table; filters are column equalities (a list means "any of")."""
        query = sa.select(table).where(table.c.owner == owner)
        for column, value in filters.items():
            if value is None:
                continue
            query = query.where(table.c[column].in_(value) if isinstance(value, list) else table.c[column] == value)
        if cursor is not None:
            created, ident = decode_cursor(cursor)
            query = query.where(sa.or_(table.c.created_at < created,
                                       sa.and_(table.c.created_at == created, table.c.id < ident)))
        query = query.order_by(table.c.created_at.desc(), table.c.id.desc()).limit(limit + 1)
        with self.read() as conn:
            rows = [_RECORDS[table.name](**r._mapping) for r in conn.execute(query).all()]
        more = len(rows) > limit
        rows = rows[:limit]
        return rows, (encode_cursor(rows[-1]) if more else None)

    # --- changing work (API) -------------------------------------------------------------------

    def cancel(self, job_id: str) -> Job | None:
        """Cancel: a queued job ends now; a running one is asked to stop at its next stage."""
        now = time.time()
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id == job_id, jobs.c.state == QUEUED).values(
                state=CANCELED, cancel_requested=True, **ended(now)))
            conn.execute(jobs.update().where(jobs.c.id == job_id, jobs.c.state == RUNNING).values(
                cancel_requested=True, updated_at=now))
            row = conn.execute(sa.select(jobs).where(jobs.c.id == job_id)).first()
        return Job(**row._mapping) if row else None

    def delete_subject(self, subject_id: str) -> int:
        """Delete a subject whose jobs have all ended; returns how many jobs are still active (then
        nothing is deleted). The subject's finished dub jobs stay; its analysis job goes."""
        with self.write() as conn:
            active = conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
                jobs.c.subject_id == subject_id, jobs.c.state.in_([QUEUED, RUNNING]))).scalar_one()
            if active:
                return int(active)
            job_id = conn.execute(sa.select(subjects.c.job_id).where(subjects.c.id == subject_id)).scalar_one()
            conn.execute(subjects.delete().where(subjects.c.id == subject_id))
            conn.execute(jobs.delete().where(jobs.c.id == job_id))
        return 0

    def delete_job(self, job_id: str) -> bool:
        """Delete a job that has ended (its row only; the caller removes its files); False, and
        nothing deleted, while it is queued or running."""
        with self.write() as conn:
            return bool(conn.execute(jobs.delete().where(jobs.c.id == job_id,
                                                         jobs.c.state.in_(FINAL_STATES))).rowcount)

    def count_jobs(self, owner: str, state: JobState) -> int:
        """How many of the owner's jobs are in ``state`` (quotas)."""
        with self.read() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
                jobs.c.owner == owner, jobs.c.state == state)).scalar_one())

    def stored_bytes(self, owner: str) -> int:
        """Bytes the owner's jobs keep in the data dir (inputs and results not yet expired)."""
        with self.read() as conn:
            return int(conn.execute(sa.select(sa.func.coalesce(sa.func.sum(jobs.c.stored_bytes), 0)).where(
                jobs.c.owner == owner, jobs.c.expired_at.is_(None))).scalar_one())

    def expire_jobs(self, finished_before: float, limit: int) -> list[str]:
        """Mark up to ``limit`` dub jobs that ended before ``finished_before`` as expired (their
        result and inputs are to be deleted); returns their ids. Subjects' analysis jobs stay."""
        now = time.time()
        with self.write() as conn:
            ids = list(conn.execute(sa.select(jobs.c.id).where(
                jobs.c.kind == DUB_JOB, jobs.c.state.in_(FINAL_STATES), jobs.c.finished_at < finished_before,
                jobs.c.expired_at.is_(None)).order_by(jobs.c.finished_at).limit(limit)).scalars())
            if ids:
                conn.execute(jobs.update().where(jobs.c.id.in_(ids), jobs.c.expired_at.is_(None)).values(
                    expired_at=now, output_dir=None, artifacts={}))
        return ids

    def expire_idempotency(self, created_before: float, limit: int) -> int:
        """Delete up to ``limit`` idempotency records older than ``created_before``."""
        with self.write() as conn:
            keys = conn.execute(sa.select(idempotency.c.owner, idempotency.c.key).where(
                idempotency.c.created_at < created_before).limit(limit)).all()
            for owner, key in keys:
                conn.execute(idempotency.delete().where(idempotency.c.owner == owner, idempotency.c.key == key))
        return len(keys)
