"""The service's JSON records (jobs, subjects, batches, pages of a listing) as frozen dataclasses;
``raw`` keeps the record as sent."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Generic, TypeVar

_FINAL = ("succeeded", "failed", "canceled")


def _time(value: str | None) -> datetime | None:
    """A timestamp of the service's JSON (ISO 8601), or None."""
    return datetime.fromisoformat(value) if value else None


@dataclass(frozen=True)
class JobError:
    """Why a job failed: a stable ``code`` (e.g. ``no_face``) and a message saying what to do."""

    code: str
    message: str


@dataclass(frozen=True)
class Job:
    """A job: ``kind`` is ``subject`` (analysing footage) or ``dub``; ``state`` one of queued,
    running, succeeded, failed, canceled; ``progress`` 0..1 over the whole job."""

    id: str
    kind: str
    state: str
    stage: str | None
    progress: float
    subject_id: str
    batch_id: str | None
    attempts: int
    error: JobError | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    stage_seconds: dict[str, float]
    options: dict[str, Any]
    inputs: dict[str, Any]
    artifacts: list[str]
    webhook: dict[str, Any] | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @property
    def done(self) -> bool:
        """Whether the job has ended (succeeded, failed or canceled)."""
        return self.state in _FINAL

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Job:
        """A job from the service's JSON record (``GET /v1/jobs/{id}``)."""
        timings = data["timings"]
        error = data.get("error")
        return cls(id=data["id"], kind=data["kind"], state=data["state"], stage=data.get("stage"),
                   progress=float(data.get("progress") or 0.0), subject_id=data["subject_id"],
                   batch_id=data.get("batch_id"), attempts=int(data.get("attempts", 0)),
                   error=JobError(error["code"], error["message"]) if error else None,
                   created_at=_time(timings["created_at"]), started_at=_time(timings.get("started_at")),
                   finished_at=_time(timings.get("finished_at")), stage_seconds=dict(timings.get("stages") or {}),
                   options=dict(data.get("options") or {}), inputs=dict(data.get("inputs") or {}),
                   artifacts=sorted(data.get("artifacts") or {}), webhook=data.get("webhook"), raw=data)


@dataclass(frozen=True)
class Subject:
    """Footage of one person, analysed once; ``state`` queued, analyzing, ready, failed, canceled."""

    id: str
    name: str
    state: str
    created_at: datetime
    videos: list[dict[str, Any]]
    job: Job
    coverage: dict[str, Any] | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @property
    def ready(self) -> bool:
        """Whether the footage is analysed and the subject can dub."""
        return self.state == "ready"

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Subject:
        """A subject from the service's JSON record (``GET /v1/subjects/{id}``)."""
        return cls(id=data["id"], name=data["name"], state=data["state"], created_at=_time(data["created_at"]),
                   videos=list(data.get("videos") or []), job=Job.from_json(data["job"]),
                   coverage=data.get("coverage"), raw=data)


@dataclass(frozen=True)
class Batch:
    """Dub jobs of one subject submitted together; ``state`` sums up theirs, ``counts`` by state."""

    id: str
    subject_id: str
    state: str
    counts: dict[str, int]
    jobs: list[Job]
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Batch:
        """A batch from the service's JSON record (``GET /v1/batches/{id}``)."""
        return cls(id=data["id"], subject_id=data["subject_id"], state=data["state"], counts=dict(data["counts"]),
                   jobs=[Job.from_json(job) for job in data["jobs"]], raw=data)


T = TypeVar("T")


@dataclass(frozen=True)
class Page(Generic[T]):
    """One page of a listing; ``next_cursor`` fetches the next (None on the last page)."""

    items: list[T]
    next_cursor: str | None
