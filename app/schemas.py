"""What the API returns (and the webhook posts), as pydantic models: they make the OpenAPI schema,
and the ``*_view`` functions turn job-store rows into them (shared by the API and the workers)."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, Literal

from pydantic import BaseModel, Field

from app import records
from app.store import CANCELED, FAILED, FINAL_STATES, QUEUED, RUNNING, SUCCEEDED

JobState = Literal["queued", "running", "succeeded", "failed", "canceled"]
SubjectState = Literal["queued", "analyzing", "ready", "failed", "canceled"]
_SUBJECT_STATE = {QUEUED: "queued", RUNNING: "analyzing", SUCCEEDED: "ready"}


class ErrorInfo(BaseModel):
    """Why a request or a job failed."""

    code: str = Field(description="stable machine-readable name, e.g. no_face, not_media")
    message: str = Field(description="what is wrong and what to do")


class ErrorBody(BaseModel):
    """The body of every error answer."""

    error: ErrorInfo


class Timings(BaseModel):
    """When a job was created, started and ended, and where its time went."""

    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    queued_seconds: float | None = Field(None, description="from creation to the start of the last run")
    running_seconds: float | None = Field(None, description="from the start to the end (or now)")
    stages: dict[str, float] = Field(default_factory=dict, description="seconds per pipeline stage")


class Webhook(BaseModel):
    """Delivery state of a job's webhook (POSTed when the job ends)."""

    url: str
    state: Literal["pending", "delivered", "failed"] | None
    attempts: int
    last_error: str | None = None


class Job(BaseModel):
    """One unit of work: a subject's analysis or one dub. Poll it (``?wait=`` long-polls) until it ends."""

    id: str
    kind: Literal["subject", "dub"] = Field(description="subject: analyse footage; dub: make new video")
    state: JobState
    stage: str | None = Field(None, description="pipeline stage running now (segment, track, index, select, render)")
    progress: float = Field(description="0..1 over the whole job")
    subject_id: str
    batch_id: str | None = None
    attempts: int = Field(description="runs started (more than 1 after a worker crash)")
    cancel_requested: bool = False
    timings: Timings
    error: ErrorInfo | None = None
    options: dict[str, Any] = Field(default_factory=dict)
    inputs: dict[str, Any] = Field(default_factory=dict, description="what was uploaded, as probed")
    result_url: str | None = Field(None, description="the mp4 (dub jobs that succeeded)")
    artifacts: dict[str, str] = Field(default_factory=dict, description="name -> URL")
    webhook: Webhook | None = None
    expires_at: datetime | None = Field(None, description="when the result and inputs of this ended dub job are "
                                                          "deleted (REWRITE_RETENTION after its end); "
                                                          "afterwards its outputs answer 410")
    expired: bool = Field(False, description="the result and inputs were deleted (retention)")


class Subject(BaseModel):
    """Footage of one person, analysed once and reused by every dub job."""

    id: str
    name: str
    state: SubjectState
    created_at: datetime
    videos: list[dict[str, Any]]
    job: Job = Field(description="the analysis job")
    coverage: dict[str, Any] | None = Field(None, description="coverage report once ready")


class Batch(BaseModel):
    """Many dub jobs of one subject, submitted together."""

    id: str
    subject_id: str
    created_at: datetime
    state: JobState = Field(description="queued until a job starts, running until all have ended, then "
                                        "succeeded if all did, failed if any did, else canceled")
    counts: dict[str, int]
    jobs: list[Job]


class JobPage(BaseModel):
    """One page of jobs, newest first."""

    items: list[Job]
    next_cursor: str | None = Field(None, description="pass as ?cursor= for the next page")


class SubjectPage(BaseModel):
    """One page of subjects, newest first."""

    items: list[Subject]
    next_cursor: str | None = None


class WebhookSecret(BaseModel):
    """The key to check webhook signatures with."""

    secret: str = Field(description="HMAC-SHA256 key of this API key's webhooks")


def _time(value: float | None) -> datetime | None:
    """A store timestamp (epoch seconds) as an aware UTC datetime."""
    return None if value is None else datetime.fromtimestamp(value, tz=timezone.utc)


def job_view(row: records.Job, now: float, *, retention: float | None = None) -> Job:
    """The API's view of a job row; ``now`` ends the running time of a job still running.

    URLs of the result and artifacts are given only once the job succeeded (they 409 before) and
    until it expired; ``expires_at`` is shown for ended dub jobs when ``retention`` (seconds) is given.
    """
    started, finished = row.started_at, row.finished_at
    expired = row.expired_at is not None
    succeeded = row.state == SUCCEEDED and not expired
    keeps = retention is not None and finished is not None and row.kind == "dub"
    return Job(
        id=row.id, kind=row.kind, state=row.state, stage=row.stage, progress=row.progress or 0.0,
        subject_id=row.subject_id, batch_id=row.batch_id, attempts=row.attempt,
        cancel_requested=bool(row.cancel_requested),
        timings=Timings(
            created_at=_time(row.created_at), started_at=_time(started), finished_at=_time(finished),
            queued_seconds=None if started is None else round(started - row.created_at, 3),
            running_seconds=None if started is None else round((finished or now) - started, 3),
            stages=row.stages or {}),
        error=ErrorInfo(code=row.error_code, message=row.error_message or "") if row.error_code else None,
        options=row.options or {}, inputs=row.inputs or {},
        result_url=f"/v1/jobs/{row.id}/result" if succeeded and row.kind == "dub" else None,
        artifacts={name: f"/v1/jobs/{row.id}/artifacts/{name}" for name in (row.artifacts or {})}
        if succeeded else {},
        webhook=Webhook(url=row.webhook_url, state=row.webhook_state, attempts=row.webhook_attempts,
                        last_error=row.webhook_error) if row.webhook_url else None,
        expires_at=_time(finished + retention) if keeps else None, expired=expired,
    )


def subject_view(row: records.Subject, job: records.Job, now: float, *, with_coverage: bool = True) -> Subject:
    """The API's view of a subject row and its analysis job; lists leave the (large) coverage out."""
    return Subject(id=row.id, name=row.name, state=_SUBJECT_STATE.get(job.state, job.state),
                   created_at=_time(row.created_at), videos=row.videos, job=job_view(job, now),
                   coverage=row.report if with_coverage else None)


def batch_state(states: list[str]) -> str:
    """One state for a batch from its jobs' states (see :attr:`Batch.state`)."""
    if all(state == QUEUED for state in states):
        return QUEUED
    if any(state not in FINAL_STATES for state in states):
        return RUNNING
    if all(state == SUCCEEDED for state in states):
        return SUCCEEDED
    return FAILED if FAILED in states else CANCELED


def batch_view(row: records.Batch, job_rows: list[records.Job], now: float, *,
               retention: float | None = None) -> Batch:
    """The API's view of a batch row and its jobs."""
    states = [job.state for job in job_rows]
    return Batch(id=row.id, subject_id=row.subject_id, created_at=_time(row.created_at),
                 state=batch_state(states), counts={s: states.count(s) for s in sorted(set(states))},
                 jobs=[job_view(job, now, retention=retention) for job in job_rows])
