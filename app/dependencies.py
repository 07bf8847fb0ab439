"""What the ``/v1`` routers share: the :class:`Service` (settings, store, queue, keys), the FastAPI
dependencies that authenticate a request and apply its key's request rate, the lookups that turn
an id into the owner's record (404 otherwise), and the records as the API shows them."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar

from fastapi import Depends, Header, Query, Request
from starlette.concurrency import run_in_threadpool

from app import schemas, validate
from app.auth import KeyRing
from app.errors import ApiError, not_found
from app.queue import JobQueue
from app.quotas import RequestRate
from app.settings import Settings
from app.records import Batch, Job, Subject
from app.store import DUB_JOB, FINAL_STATES, SUCCEEDED, Store, decode_cursor

LONG_POLL_MAX_SECONDS = 30.0
_POLL_SECONDS = 0.25
ERRORS = {status: {"model": schemas.ErrorBody} for status in (401, 404, 409, 410, 413, 415, 422, 429, 503, 507)}
"""The error answers every ``/v1`` route may give, for OpenAPI."""
R = TypeVar("R", Job, Subject, Batch)  # a record the store may not find
T = TypeVar("T")


@dataclass
class Service:
    """What the request handlers share."""

    settings: Settings
    store: Store
    queue: JobQueue
    keys: KeyRing
    limits: validate.Limits
    debug_outputs: tuple[str, ...]  # what dub(debug=...) can make
    rate: RequestRate = field(default_factory=RequestRate)


async def get_service(request: Request) -> Service:
    """The :class:`Service` of the app handling ``request`` (a FastAPI dependency; async because
    FastAPI runs a plain function dependency in a worker thread, a costly hop for a lookup)."""
    return request.app.state.service


async def get_owner(request: Request, authorization: Annotated[str | None, Header()] = None) -> str:
    """The owner id of the request's API key; 401 without a valid key, 429 over its request rate
    (a FastAPI dependency; async like :func:`get_service`: a hash, a ``stat`` and a counter, no
    blocking I/O)."""
    service: Service = request.app.state.service
    owner, quota = service.keys.authenticate(authorization)
    service.rate.check(owner, quota)
    return owner


ServiceDep = Annotated[Service, Depends(get_service)]
OwnerDep = Annotated[str, Depends(get_owner)]
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", max_length=200,
                                              description="retries with the same key and body return the "
                                                          "same resource; another body gets 409")]
WaitSeconds = Annotated[float, Query(ge=0, description="long-poll: wait up to this many seconds (at most 30) "
                                                       "for the job to change or end")]


def job_of(service: Service, owner: str, job_id: str) -> Job:
    """The owner's job ``job_id``; 404 if it does not exist or belongs to someone else."""
    return found(service.store.get_job(owner, job_id), "job", job_id)


def found(row: R | None, what: str, ident: str) -> R:
    """``row`` if the store found it; else 404, also for another owner's (see :func:`app.errors.not_found`)."""
    if row is None:
        raise not_found(what, ident)
    return row


def subject_rows(service: Service, owner: str, subject_id: str) -> tuple[Subject, Job]:
    """The owner's subject and its analysis job; 404 if the subject is not the owner's."""
    row = found(service.store.get_subject(owner, subject_id), "subject", subject_id)
    job = service.store.get_job(owner, row.job_id)
    assert job is not None, "a subject's analysis job is deleted only with the subject"
    return row, job


async def store_read(service: Service, read: Callable[..., T], *args: Any) -> T:
    """``read(*args)``, a short store read of a request handler: in place on a local SQLite store,
    in a worker thread on PostgreSQL. A WAL read of a local file never waits for a lock, and on a
    loaded machine the hop to a thread and back (two more wake-ups, each waiting for a CPU) cost
    more than the query; a PostgreSQL read is a network round trip that an outage may stall, which
    must not stop the event loop."""
    if service.store.local:
        return read(*args)
    return await run_in_threadpool(read, *args)


async def long_poll(request: Request, service: Service, load: Callable[[], Job], row: Job, wait: float) -> Job:
    """Return ``row`` reloaded as soon as it changes or is final, or after ``wait`` seconds."""
    deadline = time.monotonic() + min(wait, LONG_POLL_MAX_SECONDS)
    while row.state not in FINAL_STATES and time.monotonic() < deadline:
        await asyncio.sleep(min(_POLL_SECONDS, max(0.0, deadline - time.monotonic())))
        if await request.is_disconnected():
            break
        new = await store_read(service, load)
        if (new.updated_at, new.state) != (row.updated_at, row.state):
            return new
    return row


def job_json(service: Service, owner: str, job_id: str) -> dict[str, Any]:
    """The owner's job as the API shows it (what a POST answers with, also on replay)."""
    return job_view(service, job_of(service, owner, job_id)).model_dump(mode="json")


def job_view(service: Service, row: Job, now: float | None = None) -> schemas.Job:
    """:func:`app.schemas.job_view` with this service's retention (for ``expires_at``)."""
    return schemas.job_view(row, time.time() if now is None else now, retention=service.settings.retention_seconds)


def subject_json(service: Service, owner: str, subject_id: str) -> dict[str, Any]:
    """The owner's subject as the API shows it."""
    row, job = subject_rows(service, owner, subject_id)
    return schemas.subject_view(row, job, time.time()).model_dump(mode="json")


def batch_json(service: Service, owner: str, batch_id: str) -> dict[str, Any]:
    """The owner's batch with its jobs as the API shows it; 404 if not the owner's."""
    row = found(service.store.get_batch(owner, batch_id), "batch", batch_id)
    return schemas.batch_view(row, service.store.batch_jobs(batch_id), time.time(),
                              retention=service.settings.retention_seconds).model_dump(mode="json")


def page_args(limit: int, cursor: str | None) -> dict[str, Any]:
    """Paging arguments for :meth:`app.store.Store.page`; a cursor we did not issue is a 422, not a 500."""
    if cursor is not None:
        try:
            decode_cursor(cursor)
        except ValueError:
            raise ApiError(422, "bad_cursor", "cursor is not one this API returned; start again without it") from None
    return {"limit": limit, "cursor": cursor}


def output_file(service: Service, row: Job, name: str) -> Path:
    """A file of a job's winning run: ``result`` (the mp4) or an artifact by name; 404/409/410 else."""
    if row.expired_at is not None:
        raise expired(service, row)
    if row.state != SUCCEEDED:
        raise ApiError(409, "not_ready", f"job {row.id} is {row.state}; the output exists once it has "
                                         "succeeded (GET /v1/jobs/{id}?wait=30 to wait)")
    names = dict(row.artifacts or {})
    if row.kind == DUB_JOB:
        names["result"] = "result.mp4"
    if name not in names:
        raise ApiError(404, "not_found", f"job {row.id} has no output {name!r}; it has {sorted(names)}")
    path = service.settings.data_dir / row.output_dir / names[name]
    if not path.exists():  # retention deleted it between reading the row and here
        raise expired(service, row)
    return path


def expired(service: Service, row: Job) -> ApiError:
    """410: the job's outputs were deleted by retention."""
    return ApiError(410, "expired", f"job {row.id}'s outputs were deleted: results are kept "
                                    f"{service.settings.retention} after a job ends (REWRITE_RETENTION); "
                                    "submit the job again")

