"""``/v1/jobs``: dub new audio with a subject, follow the job, fetch its result and artifacts."""

from __future__ import annotations

import mimetypes
import time
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, JSONResponse

from app import intake, schemas
from app.auth import webhook_secret
from app.dependencies import (ERRORS, IdempotencyKey, OwnerDep, ServiceDep, WaitSeconds, job_json, job_of, job_view,
                              long_poll, output_file, page_args, store_read)
from app.errors import ApiError
from app.routers.forms import ALIGNMENT, DUB_FIELDS, DUB_FILES, DUB_OPTIONS, FILE, TEXT, create, multipart
from app.store import CANCELED, FINAL_STATES, JOB_STATES, SUBJECT_JOB
from app.store import jobs as jobs_table

router = APIRouter(prefix="/v1", responses=ERRORS)
"""The job routes (and the webhook key their deliveries are signed with)."""


@router.post("/jobs", status_code=202, response_model=schemas.Job, tags=["jobs"],
             summary="dub new audio with a subject",
             openapi_extra=multipart({"subject_id": TEXT, "audio": FILE, "transcript": TEXT, "alignment": ALIGNMENT,
                                      **DUB_OPTIONS}, ["subject_id", "audio"]))
async def create_job(request: Request, service: ServiceDep, owner: OwnerDep,
                     idempotency_key: IdempotencyKey = None) -> JSONResponse:
    return await create(request, service, owner, idempotency_key, file_fields=DUB_FILES,
                        text_fields=DUB_FIELDS, plan=intake.plan_job, render=job_json)


@router.get("/jobs", response_model=schemas.JobPage, tags=["jobs"], summary="your jobs, newest first")
def list_jobs(service: ServiceDep, owner: OwnerDep,
              state: Annotated[str | None, Query(description="comma-separated states")] = None,
              kind: Annotated[str | None, Query(pattern="^(subject|dub)$")] = None,
              subject_id: str | None = None, batch_id: str | None = None,
              limit: Annotated[int, Query(ge=1, le=100)] = 20, cursor: str | None = None) -> schemas.JobPage:
    states = [s.strip() for s in state.split(",") if s.strip()] if state else None
    if states and (unknown := [s for s in states if s not in JOB_STATES]):
        raise ApiError(422, "bad_option", f"unknown state(s) {unknown}; choose from {list(JOB_STATES)}")
    rows, next_cursor = service.store.page(jobs_table, owner, **page_args(limit, cursor), state=states,
                                           kind=kind, subject_id=subject_id, batch_id=batch_id)
    now = time.time()
    return schemas.JobPage(items=[job_view(service, row, now) for row in rows], next_cursor=next_cursor)


@router.get("/jobs/{job_id}", response_model=schemas.Job, tags=["jobs"],
            summary="a job: state, stage, progress, timings, error")
async def get_job(request: Request, job_id: str, service: ServiceDep, owner: OwnerDep,
                  wait: WaitSeconds = 0) -> schemas.Job:
    # the model itself, not its dump: FastAPI would validate a dict into the model again
    row = await store_read(service, job_of, service, owner, job_id)
    if wait > 0:
        row = await long_poll(request, service, lambda: job_of(service, owner, job_id), row, wait)
    return job_view(service, row)


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=schemas.Job, tags=["jobs"],
             summary="cancel: a queued job ends now, a running one at its next stage")
def cancel_job(job_id: str, service: ServiceDep, owner: OwnerDep) -> dict[str, Any]:
    row = job_of(service, owner, job_id)
    if row.state not in FINAL_STATES:
        row = service.store.cancel(job_id) or row
        if row.kind == SUBJECT_JOB and row.state == CANCELED:
            service.store.fail_waiting(row.subject_id, "subject_failed",
                                       "the subject's analysis was canceled; create a new subject")
    return job_view(service, row).model_dump(mode="json")


@router.get("/jobs/{job_id}/result", tags=["jobs"], summary="the dubbed mp4 (HTTP Range supported)",
            response_class=FileResponse, responses={200: {"content": {"video/mp4": {}}}})
def get_result(job_id: str, service: ServiceDep, owner: OwnerDep) -> FileResponse:
    row = job_of(service, owner, job_id)
    return FileResponse(output_file(service, row, "result"), media_type="video/mp4", filename=f"{job_id}.mp4")


@router.get("/jobs/{job_id}/artifacts/{name}", tags=["jobs"],
            summary="a by-product: alignment.TextGrid, selection.json, debug outputs")
def get_artifact(job_id: str, name: str, service: ServiceDep, owner: OwnerDep) -> FileResponse:
    row = job_of(service, owner, job_id)
    path = output_file(service, row, name)
    return FileResponse(path, media_type=mimetypes.guess_type(path.name)[0] or "text/plain", filename=path.name)


@router.get("/webhook-secret", response_model=schemas.WebhookSecret, tags=["webhooks"],
            summary="the key your webhooks are signed with (HMAC-SHA256 over 'TIMESTAMP.BODY')")
def get_webhook_secret(service: ServiceDep, owner: OwnerDep) -> schemas.WebhookSecret:
    return schemas.WebhookSecret(secret=webhook_secret(service.settings, owner))
