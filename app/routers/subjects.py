"""``/v1/subjects``: upload footage of a person, see it analysed, delete it."""

from __future__ import annotations

import shutil
import time
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse, Response

from app import files, intake, schemas
from app.dependencies import (ERRORS, IdempotencyKey, OwnerDep, ServiceDep, WaitSeconds, job_of, long_poll,
                              page_args, store_read, subject_json, subject_rows)
from app.errors import ApiError
from app.routers.forms import DUB_OPTIONS, FILES, TEXT, create, multipart
from app.store import subjects as subjects_table

router = APIRouter(prefix="/v1", responses=ERRORS)
"""The subject routes. Their OpenAPI text comes from ``summary`` (the handlers have no docstrings
on purpose: FastAPI would publish them as the operation descriptions); so for every router."""


@router.post("/subjects", status_code=202, response_model=schemas.Subject, tags=["subjects"],
             summary="upload footage of a person and analyse it",
             openapi_extra=multipart({"video": FILES, "transcript": {"type": "array", "items": TEXT},
                                      "alignment": dict(FILES, description="one phone alignment (.TextGrid/.json) "
                                                        "per video, in order, used instead of aligning it"),
                                      "name": TEXT, "webhook_url": DUB_OPTIONS["webhook_url"],
                                      "person": DUB_OPTIONS["person"]}, ["video"]))
async def create_subject(request: Request, service: ServiceDep, owner: OwnerDep,
                         idempotency_key: IdempotencyKey = None) -> JSONResponse:
    return await create(request, service, owner, idempotency_key, file_fields={"video", "alignment"},
                        text_fields={"transcript", "name", "webhook_url", "person"}, plan=intake.plan_subject,
                        render=subject_json)


@router.get("/subjects", response_model=schemas.SubjectPage, tags=["subjects"], summary="your subjects")
def list_subjects(service: ServiceDep, owner: OwnerDep, limit: Annotated[int, Query(ge=1, le=100)] = 20,
                  cursor: str | None = None) -> schemas.SubjectPage:
    rows, next_cursor = service.store.page(subjects_table, owner, **page_args(limit, cursor))
    job_rows = service.store.jobs_by_id([row.job_id for row in rows])
    now = time.time()
    return schemas.SubjectPage(items=[schemas.subject_view(row, job_rows[row.job_id], now, with_coverage=False)
                                      for row in rows], next_cursor=next_cursor)


@router.get("/subjects/{subject_id}", response_model=schemas.Subject, tags=["subjects"],
            summary="a subject: state, its analysis job, coverage report once ready")
async def get_subject(request: Request, subject_id: str, service: ServiceDep, owner: OwnerDep,
                      wait: WaitSeconds = 0) -> dict[str, Any]:
    row, job = await store_read(service, subject_rows, service, owner, subject_id)
    if wait > 0:
        job = await long_poll(request, service, lambda: job_of(service, owner, row.job_id), job, wait)
        row = await store_read(service, service.store.get_subject, owner, subject_id) or row
    return schemas.subject_view(row, job, time.time()).model_dump(mode="json")


@router.delete("/subjects/{subject_id}", status_code=204, tags=["subjects"],
               summary="delete a subject and its footage (its finished dub jobs stay)")
def delete_subject(subject_id: str, service: ServiceDep, owner: OwnerDep) -> Response:
    row, _job_row = subject_rows(service, owner, subject_id)
    active = service.store.delete_subject(subject_id)
    if active:
        raise ApiError(409, "subject_busy", f"{active} job(s) of this subject are queued or running; cancel them "
                                            "(POST /v1/jobs/{id}/cancel) or let them end, then delete")
    shutil.rmtree(files.job_dir(service.settings.data_dir, row.job_id), ignore_errors=True)
    return Response(status_code=204)
