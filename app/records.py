"""The job store's records, typed: what :class:`app.store.Store` returns and inserts instead of
plain dicts, so a misspelt field fails where it is written, not as a ``KeyError`` in a request.

Times are Unix seconds; paths (``output_dir``, ``Subject.path``) are relative to the data dir.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class JobState(StrEnum):
    """Where a job is in its life; the last three are final. Members are strings, so they compare
    equal to (and serialise as) the names stored and shown by the API."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELED = "canceled"


FINAL_STATES = (JobState.SUCCEEDED, JobState.FAILED, JobState.CANCELED)

# Job kinds: building a subject from footage, or dubbing new audio with a subject.
SUBJECT_JOB, DUB_JOB = "subject", "dub"


@dataclass
class Job:
    """One row of the ``jobs`` table: a subject's analysis (``kind`` ``subject``) or one dub."""

    id: str
    owner: str
    kind: str
    subject_id: str
    state: JobState
    created_at: float
    updated_at: float
    batch_id: str | None = None
    stage: str | None = None
    progress: float = 0.0
    enqueued_at: float | None = None  # None: waits for its subject's analysis (not in the queue)
    started_at: float | None = None
    finished_at: float | None = None
    stages: dict[str, float] = field(default_factory=dict)  # stage -> seconds spent (this run)
    attempt: int = 0  # runs started so far
    worker: str | None = None
    lease_until: float | None = None
    cancel_requested: bool = False
    error_code: str | None = None
    error_message: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    inputs: dict[str, Any] = field(default_factory=dict)
    output_dir: str | None = None  # the winning run's output
    artifacts: dict[str, str] = field(default_factory=dict)  # name -> file in output_dir
    webhook_url: str | None = None
    webhook_state: str | None = None  # pending, delivered, failed
    webhook_attempts: int = 0
    webhook_next_at: float | None = None
    webhook_error: str | None = None
    expired_at: float | None = None  # when retention deleted the job's files (dub jobs)
    stored_bytes: int | None = None  # its inputs, plus its result once succeeded (quota)


@dataclass
class Subject:
    """One row of the ``subjects`` table: uploaded footage and, once its analysis job has
    succeeded, the built subject (``path``) and its coverage ``report``."""

    id: str
    owner: str
    name: str
    job_id: str
    created_at: float
    videos: list[dict[str, Any]]
    path: str | None = None
    report: dict[str, Any] | None = None


@dataclass
class Batch:
    """One row of the ``batches`` table: dub jobs submitted together for one subject."""

    id: str
    owner: str
    subject_id: str
    created_at: float

