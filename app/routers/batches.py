"""``/v1/batches``: dub many audio files with one subject."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from app import intake, schemas
from app.dependencies import ERRORS, IdempotencyKey, OwnerDep, ServiceDep, batch_json
from app.routers.forms import DUB_FIELDS, DUB_FILES, DUB_OPTIONS, FILES, TEXT, create, multipart

router = APIRouter(prefix="/v1", responses=ERRORS)
"""The batch routes."""


@router.post("/batches", status_code=202, response_model=schemas.Batch, tags=["batches"],
             summary="dub many audio files with one subject (one job each; with at, one job placing them all in the edit)",
             openapi_extra=multipart({"subject_id": TEXT, "audio": FILES,
                                      "transcript": {"type": "array", "items": TEXT},
                                      "alignment": dict(FILES, description="one phone alignment per audio file, "
                                                        "in order, used instead of aligning it"), **DUB_OPTIONS},
                                     ["subject_id", "audio"]))
async def create_batch(request: Request, service: ServiceDep, owner: OwnerDep,
                       idempotency_key: IdempotencyKey = None) -> JSONResponse:
    return await create(request, service, owner, idempotency_key, file_fields=DUB_FILES,
                        text_fields=DUB_FIELDS, plan=intake.plan_batch, render=batch_json)


@router.get("/batches/{batch_id}", response_model=schemas.Batch, tags=["batches"], summary="a batch and its jobs")
def get_batch(batch_id: str, service: ServiceDep, owner: OwnerDep) -> dict[str, Any]:
    return batch_json(service, owner, batch_id)
