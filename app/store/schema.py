"""The job store's tables (SQLAlchemy Core, the same on SQLite and PostgreSQL) and the helpers
every part of the store shares: the run fence, a job's end, ids and page cursors."""

from __future__ import annotations

import base64
import secrets
from typing import Any

import sqlalchemy as sa

from app.records import Job, JobState, Subject

QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED = (JobState.QUEUED, JobState.RUNNING, JobState.SUCCEEDED,
                                                JobState.FAILED, JobState.CANCELED)
JOB_STATES = tuple(JobState)


class _State(sa.TypeDecorator):
    """A job's state: stored as its name (``VARCHAR(16)``), read back as a :class:`JobState`."""

    impl = sa.String(16)
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: sa.Dialect) -> str | None:
        """The plain string to store (drivers need not know the enum)."""
        return None if value is None else JobState(value).value

    def process_result_value(self, value: Any, dialect: sa.Dialect) -> JobState | None:
        """The stored name as a :class:`JobState`."""
        return None if value is None else JobState(value)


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
    sa.Column("state", _State, nullable=False),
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
"""A row of a partial or aggregate query (whole rows come back as :mod:`app.records`)."""


def fence(job_id: str, attempt: int) -> sa.ColumnElement[bool]:
    """WHERE clause of a write fenced to one run of a job (see :mod:`app.store`)."""
    return sa.and_(jobs.c.id == job_id, jobs.c.attempt == attempt, jobs.c.state == RUNNING)


def ended(now: float) -> dict[str, Any]:
    """Column values of a job reaching a final state; arms its webhook if it has one."""
    return dict(finished_at=now, updated_at=now, lease_until=None, webhook_next_at=now,
                webhook_state=sa.case((jobs.c.webhook_url.is_not(None), "pending"), else_=None))


def new_id(prefix: str) -> str:
    """An unguessable id such as ``job_3f9c2a1b7d4e8f60a1b2`` (80 random bits)."""
    return f"{prefix}_{secrets.token_hex(10)}"


def encode_cursor(record: Job | Subject) -> str:
    """The opaque ``?cursor=`` that continues a page after ``record`` (its creation time and id)."""
    return base64.urlsafe_b64encode(f"{record.created_at!r}|{record.id}".encode()).decode()


def decode_cursor(cursor: str) -> tuple[float, str]:
    """Inverse of :func:`encode_cursor`; ``ValueError`` for anything else."""
    created, _, ident = base64.urlsafe_b64decode(cursor.encode()).decode().partition("|")
    if not ident:
        raise ValueError(cursor)
    return float(created), ident
