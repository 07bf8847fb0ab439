"""The job store: subjects, jobs, batches, idempotency keys and live workers, in SQLite or
PostgreSQL through SQLAlchemy Core (one code path for both).

The store, not the queue, is the source of truth. A queue message only says "look at job X";
every state change is a single conditional ``UPDATE ... WHERE state = ...`` so that concurrent
workers, sweeps and API calls cannot both win. A running job carries a *lease* (``lease_until``)
that its worker renews; an expired lease means the worker died (huey drops a message once it is
dequeued, so nothing else would notice), and the sweep puts the job back in the queue. The run
number ``attempt`` fences every write of a run, so a worker that lost its lease can no longer
change the job, and exactly one run's result is ever recorded.
"""

from __future__ import annotations

import base64
import secrets
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

# Job states; the last three are final.
QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED = "queued", "running", "succeeded", "failed", "canceled"
JOB_STATES = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED)
FINAL_STATES = (SUCCEEDED, FAILED, CANCELED)
# Job kinds: building a subject from footage, or dubbing new audio with a subject.
SUBJECT_JOB, DUB_JOB = "subject", "dub"

metadata = sa.MetaData()

subjects = sa.Table(
    "subjects", metadata,
    sa.Column("id", sa.String(32), primary_key=True),
    sa.Column("owner", sa.String(32), nullable=False),
    sa.Column("name", sa.String(200), nullable=False),
    sa.Column("job_id", sa.String(32), nullable=False),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("videos", sa.JSON, nullable=False),
    sa.Column("path", sa.String(400)),  # built subject directory, relative to the data dir
    sa.Column("report", sa.JSON),  # the coverage report of the built subject
    sa.Index("ix_subjects_owner_created", "owner", "created_at", "id"),
)

jobs = sa.Table(
    "jobs", metadata,
    sa.Column("id", sa.String(32), primary_key=True),
    sa.Column("owner", sa.String(32), nullable=False),
    sa.Column("kind", sa.String(16), nullable=False),
    sa.Column("subject_id", sa.String(32), nullable=False),
    sa.Column("batch_id", sa.String(32)),
    sa.Column("state", sa.String(16), nullable=False),
    sa.Column("stage", sa.String(32)),
    sa.Column("progress", sa.Float, nullable=False, default=0.0),
    sa.Column("created_at", sa.Float, nullable=False),
    sa.Column("enqueued_at", sa.Float),
    sa.Column("started_at", sa.Float),
    sa.Column("finished_at", sa.Float),
    sa.Column("updated_at", sa.Float, nullable=False),
    sa.Column("stages", sa.JSON, nullable=False, default=dict),  # stage -> seconds spent (this run)
    sa.Column("attempt", sa.Integer, nullable=False, default=0),  # runs started so far
    sa.Column("worker", sa.String(120)),
    sa.Column("lease_until", sa.Float),
    sa.Column("cancel_requested", sa.Boolean, nullable=False, default=False),
    sa.Column("error_code", sa.String(64)),
    sa.Column("error_message", sa.Text),
    sa.Column("options", sa.JSON, nullable=False, default=dict),
    sa.Column("inputs", sa.JSON, nullable=False, default=dict),
    sa.Column("output_dir", sa.String(400)),  # the winning run's output, relative to the data dir
    sa.Column("artifacts", sa.JSON, nullable=False, default=dict),  # name -> file in output_dir
    sa.Column("webhook_url", sa.Text),
    sa.Column("webhook_state", sa.String(16)),  # pending, delivered, failed
    sa.Column("webhook_attempts", sa.Integer, nullable=False, default=0),
    sa.Column("webhook_next_at", sa.Float),
    sa.Column("webhook_error", sa.Text),
    sa.Column("expired_at", sa.Float),  # when retention deleted the job's files (dub jobs)
    sa.Column("stored_bytes", sa.BigInteger),  # its inputs, plus its result once succeeded (quota)
    sa.Index("ix_jobs_owner_created", "owner", "created_at", "id"),
    sa.Index("ix_jobs_state", "state", "lease_until"),
    sa.Index("ix_jobs_subject", "subject_id", "state"),
    sa.Index("ix_jobs_batch", "batch_id"),
    sa.Index("ix_jobs_webhook", "webhook_state", "webhook_next_at"),
)

batches = sa.Table(
    "batches", metadata,
    sa.Column("id", sa.String(32), primary_key=True),
    sa.Column("owner", sa.String(32), nullable=False),
    sa.Column("subject_id", sa.String(32), nullable=False),
    sa.Column("created_at", sa.Float, nullable=False),
)

idempotency = sa.Table(
    "idempotency", metadata,
    sa.Column("owner", sa.String(32), primary_key=True),
    sa.Column("key", sa.String(200), primary_key=True),
    sa.Column("request_hash", sa.String(64), nullable=False),
    sa.Column("resource", sa.String(32), nullable=False),  # id of what the request created
    sa.Column("created_at", sa.Float, nullable=False),
)

workers = sa.Table(
    "workers", metadata,
    sa.Column("id", sa.String(120), primary_key=True),
    sa.Column("host", sa.String(200), nullable=False),
    sa.Column("pid", sa.Integer, nullable=False),
    sa.Column("started_at", sa.Float, nullable=False),
    sa.Column("seen_at", sa.Float, nullable=False),
)

Row = dict[str, Any]


def _ended(now: float) -> dict[str, Any]:
    """Column values of a job reaching a final state; arms its webhook if it has one."""
    return dict(finished_at=now, updated_at=now, lease_until=None, webhook_next_at=now,
                webhook_state=sa.case((jobs.c.webhook_url.is_not(None), "pending"), else_=None))


def new_id(prefix: str) -> str:
    """An unguessable id such as ``job_3f9c2a1b7d4e8f60a1b2`` (80 random bits)."""
    return f"{prefix}_{secrets.token_hex(10)}"


def encode_cursor(row: Row) -> str:
    """The opaque ``?cursor=`` that continues a page after ``row`` (its creation time and id)."""
    return base64.urlsafe_b64encode(f"{row['created_at']!r}|{row['id']}".encode()).decode()


def decode_cursor(cursor: str) -> tuple[float, str]:
    """Inverse of :func:`encode_cursor`; ``ValueError`` for anything else."""
    created, _, ident = base64.urlsafe_b64decode(cursor.encode()).decode().partition("|")
    if not ident:
        raise ValueError(cursor)
    return float(created), ident


def _sqlite_engine(url: str, begin: str) -> Engine:
    """An SQLite engine in WAL mode whose transactions start with ``begin``.

    pysqlite's own transaction handling is switched off so that write transactions can take the
    write lock up front (``BEGIN IMMEDIATE``): a deferred transaction that reads and then writes
    fails at once with "database is locked" under contention instead of waiting its turn.
    """
    engine = sa.create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})

    @sa.event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        for pragma in ("journal_mode=WAL", "busy_timeout=30000", "synchronous=NORMAL", "foreign_keys=ON"):
            cursor.execute(f"PRAGMA {pragma}")
        cursor.close()

    @sa.event.listens_for(engine, "begin")
    def _begin(connection: Connection) -> None:
        connection.exec_driver_sql(begin)

    return engine


class Store:
    """Every query the API and the workers make, as short transactions."""

    def __init__(self, url: str) -> None:
        """Connect to ``url`` (``sqlite:///...`` or ``postgresql://...``); SQLite gets a separate
        engine for writes, which take the write lock at ``BEGIN``."""
        self.url = url
        if url.startswith("sqlite"):
            self._writer = _sqlite_engine(url, "BEGIN IMMEDIATE")
            self._reader = _sqlite_engine(url, "BEGIN")
        else:
            # bounded waits: a database that does not answer is an outage (503), not a hung request
            self._writer = self._reader = sa.create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20,
                                                           pool_timeout=10, connect_args={"connect_timeout": 5})

    def create_schema(self) -> None:
        """Create missing tables and add missing (nullable) columns to existing ones, so a store
        made by an older version keeps working (safe to call from every process at start)."""
        try:
            metadata.create_all(self._writer)
        except sa.exc.IntegrityError:  # another process created them at the same moment
            metadata.create_all(self._writer)
        inspector = sa.inspect(self._writer)
        for table in metadata.tables.values():
            present = {column["name"] for column in inspector.get_columns(table.name)}
            for column in table.columns:
                if column.name not in present and column.nullable:
                    kind = column.type.compile(dialect=self._writer.dialect)
                    try:
                        with self.write() as conn:
                            conn.exec_driver_sql(f'ALTER TABLE {table.name} ADD COLUMN "{column.name}" {kind}')
                    except (sa.exc.OperationalError, sa.exc.ProgrammingError):  # another process added it
                        pass

    @contextmanager
    def write(self) -> Iterator[Connection]:
        """A write transaction (committed on exit, rolled back on an exception)."""
        with self._writer.begin() as conn:
            yield conn

    @contextmanager
    def read(self) -> Iterator[Connection]:
        """A read-only transaction (never waits for SQLite's write lock)."""
        with self._reader.begin() as conn:
            yield conn

    def ping(self) -> None:
        """Raise if the store cannot be reached (``/readyz``)."""
        with self.read() as conn:
            conn.execute(sa.text("SELECT 1"))

    # --- creating work (API) -------------------------------------------------------------------

    def find_idempotent(self, owner: str, key: str) -> Row | None:
        """The idempotency record of the owner's ``key``: the request's hash and the resource it made."""
        with self.read() as conn:
            row = conn.execute(sa.select(idempotency).where(
                idempotency.c.owner == owner, idempotency.c.key == key)).first()
        return dict(row._mapping) if row else None

    def create(self, *, owner: str, idempotency_key: str | None, request_hash: str, resource: str,
               subject: Row | None = None, batch: Row | None = None, new_jobs: Sequence[Row] = ()) -> bool:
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
                    conn.execute(subjects.insert().values(**subject))
                if batch is not None:
                    conn.execute(batches.insert().values(**batch))
                if new_jobs:
                    conn.execute(jobs.insert(), list(new_jobs))
        except sa.exc.IntegrityError:
            if idempotency_key is not None and self.find_idempotent(owner, idempotency_key):
                return False
            raise
        return True

    # --- reading (API) -------------------------------------------------------------------------

    def _get(self, table: sa.Table, owner: str | None, ident: str) -> Row | None:
        """A row by id, or None if it does not exist or belongs to another owner (None = any)."""
        query = sa.select(table).where(table.c.id == ident)
        if owner is not None:
            query = query.where(table.c.owner == owner)
        with self.read() as conn:
            row = conn.execute(query).first()
        return dict(row._mapping) if row else None

    def get_job(self, owner: str | None, job_id: str) -> Row | None:
        """A job by id (``owner`` None: any owner's, for the workers)."""
        return self._get(jobs, owner, job_id)

    def get_subject(self, owner: str | None, subject_id: str) -> Row | None:
        """A subject by id (``owner`` None: any owner's, for the workers)."""
        return self._get(subjects, owner, subject_id)

    def get_batch(self, owner: str, batch_id: str) -> Row | None:
        """The owner's batch by id."""
        return self._get(batches, owner, batch_id)

    def jobs_by_id(self, job_ids: Sequence[str]) -> dict[str, Row]:
        """Several jobs in one query, by id (a page of subjects and their analysis jobs)."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(jobs.c.id.in_(list(job_ids)))).all()
        return {row.id: dict(row._mapping) for row in rows}

    def batch_jobs(self, batch_id: str) -> list[Row]:
        """A batch's jobs in the order they were submitted."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(jobs.c.batch_id == batch_id)
                                .order_by(jobs.c.created_at, jobs.c.id)).all()
        return [dict(row._mapping) for row in rows]

    def page(self, table: sa.Table, owner: str, *, limit: int, cursor: str | None = None,
             **filters: Any) -> tuple[list[Row], str | None]:
        """Newest first, keyset-paginated: ``(rows, next_cursor)``; filters are column equalities
        (a list means "any of")."""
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
            rows = [dict(r._mapping) for r in conn.execute(query).all()]
        more = len(rows) > limit
        rows = rows[:limit]
        return rows, (encode_cursor(rows[-1]) if more else None)

    # --- changing work (API) -------------------------------------------------------------------

    def cancel(self, job_id: str) -> Row | None:
        """Cancel: a queued job ends now; a running one is asked to stop at its next stage."""
        now = time.time()
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id == job_id, jobs.c.state == QUEUED).values(
                state=CANCELED, cancel_requested=True, **_ended(now)))
            conn.execute(jobs.update().where(jobs.c.id == job_id, jobs.c.state == RUNNING).values(
                cancel_requested=True, updated_at=now))
            row = conn.execute(sa.select(jobs).where(jobs.c.id == job_id)).first()
        return dict(row._mapping) if row else None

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

    # --- running work (workers) ----------------------------------------------------------------

    def count_jobs(self, owner: str, state: str) -> int:
        """How many of the owner's jobs are in ``state`` (quotas)."""
        with self.read() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
                jobs.c.owner == owner, jobs.c.state == state)).scalar_one())

    def stored_bytes(self, owner: str) -> int:
        """Bytes the owner's jobs keep in the data dir (inputs and results not yet expired)."""
        with self.read() as conn:
            return int(conn.execute(sa.select(sa.func.coalesce(sa.func.sum(jobs.c.stored_bytes), 0)).where(
                jobs.c.owner == owner, jobs.c.expired_at.is_(None))).scalar_one())

    def claim(self, job_id: str, worker: str, lease_seconds: float,
              running_limit: Callable[[str], int | None] | None = None) -> Row | None:
        """Start a run of a queued job: the returned row has the new ``attempt`` number; None if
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
        return dict(row._mapping) if row else None

    def _run(self, job_id: str, attempt: int) -> sa.ColumnElement[bool]:
        """WHERE clause of a write fenced to one run."""
        return sa.and_(jobs.c.id == job_id, jobs.c.attempt == attempt, jobs.c.state == RUNNING)

    def report_progress(self, job_id: str, attempt: int, *, lease_seconds: float, stage: str | None = None,
                        progress: float | None = None, stages: dict[str, float] | None = None) -> bool | None:
        """Renew the lease (and record progress). Returns whether cancellation was requested, or
        None if this run lost the job (lease expired and it was re-queued, or it ended)."""
        now = time.time()
        values: dict[str, Any] = {"lease_until": now + lease_seconds}
        if stage is not None:
            values.update(stage=stage, progress=progress, stages=stages, updated_at=now)
        with self.write() as conn:
            if not conn.execute(jobs.update().where(self._run(job_id, attempt)).values(**values)).rowcount:
                return None
            return bool(conn.execute(sa.select(jobs.c.cancel_requested).where(jobs.c.id == job_id)).scalar_one())

    def finish(self, job_id: str, attempt: int, state: str, *, subject: Row | None = None, result_bytes: int = 0,
               **values: Any) -> bool:
        """End a run (fenced): state and result fields (``result_bytes`` is added to the job's
        stored bytes), and for a subject's analysis the built subject (``path``, ``report``) in
        the same transaction, so a subject is ready exactly when its job has succeeded."""
        if result_bytes:
            values["stored_bytes"] = sa.func.coalesce(jobs.c.stored_bytes, 0) + result_bytes
        with self.write() as conn:
            ended = conn.execute(jobs.update().where(self._run(job_id, attempt)).values(
                state=state, **_ended(time.time()), **values)).rowcount
            if ended and subject is not None:
                subject_id = conn.execute(sa.select(jobs.c.subject_id).where(jobs.c.id == job_id)).scalar_one()
                conn.execute(subjects.update().where(subjects.c.id == subject_id).values(**subject))
        return bool(ended)

    def release(self, job_id: str, attempt: int) -> bool:
        """Give a job back to the queue (the worker is shutting down)."""
        now = time.time()
        with self.write() as conn:
            return bool(conn.execute(jobs.update().where(self._run(job_id, attempt)).values(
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
                state=FAILED, error_code=code, error_message=message, **_ended(now))).rowcount

    def mark_enqueued(self, job_ids: Sequence[str]) -> None:
        """Record that these jobs were (re-)queued now, so the sweep does not queue them again."""
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id.in_(list(job_ids))).values(enqueued_at=time.time()))

    # --- recovery (sweep) ----------------------------------------------------------------------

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

    def recover(self, job_id: str, attempt: int, max_attempts: int, silent_since: float | None = None) -> str | None:
        """Take an abandoned run back: re-queue it, or end it if canceled meanwhile or out of
        attempts. Returns the new state, or None if someone else already did."""
        now = time.time()
        still_expired = sa.and_(self._run(job_id, attempt), self._abandoned(now, silent_since))
        final = _ended(now)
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

    # --- webhooks (workers) --------------------------------------------------------------------

    def due_webhooks(self, limit: int = 20) -> list[Row]:
        """Jobs with a webhook delivery due now, most overdue first."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(
                jobs.c.webhook_state == "pending", jobs.c.webhook_next_at <= time.time())
                .order_by(jobs.c.webhook_next_at).limit(limit)).all()
        return [dict(r._mapping) for r in rows]

    def claim_webhook(self, job_id: str, attempts: int, hold_seconds: float) -> bool:
        """Take delivery number ``attempts + 1``; others skip it for ``hold_seconds``."""
        now = time.time()
        with self.write() as conn:
            return bool(conn.execute(jobs.update().where(
                jobs.c.id == job_id, jobs.c.webhook_state == "pending", jobs.c.webhook_attempts == attempts,
                jobs.c.webhook_next_at <= now).values(
                webhook_attempts=attempts + 1, webhook_next_at=now + hold_seconds)).rowcount)

    def webhook_outcome(self, job_id: str, *, state: str, error: str | None, next_at: float | None) -> None:
        """Record a delivery's outcome: its state, its error, and when to try again (None: never)."""
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id == job_id).values(
                webhook_state=state, webhook_error=error, webhook_next_at=next_at))

    # --- retention (sweep) ---------------------------------------------------------------------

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

    # --- workers and metrics -------------------------------------------------------------------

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
            if not conn.execute(jobs.update().where(self._run(*run)).values(lease_until=now + lease_seconds)).rowcount:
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
