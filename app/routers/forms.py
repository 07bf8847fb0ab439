"""The shared part of the ``POST`` routes that take uploads: the OpenAPI description of their
multipart bodies (parsed by :mod:`app.uploads`, not by FastAPI) and :func:`create`, the HTTP side
of :mod:`app.intake`."""

from __future__ import annotations

import hashlib
import logging
import secrets
from collections.abc import Callable
from typing import Any

from fastapi import Request
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from app import files
from app.auth import key_id
from app.dependencies import Service
from app.intake import Creation, check_queued, check_stored, enqueue_runnable, replay
from app.outages import down_dependency
from app.uploads import Form, receive_form

log = logging.getLogger("rewrite.api")


def multipart(fields: dict[str, dict[str, Any]], required: list[str]) -> dict[str, Any]:
    """OpenAPI description of a multipart body (parsed by :mod:`app.uploads`, not by FastAPI)."""
    return {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
        "type": "object", "properties": fields, "required": required}}}}}


FILE = {"type": "string", "format": "binary"}
FILES = {"type": "array", "items": FILE}
TEXT = {"type": "string"}
DUB_FILES = {"audio", "background", "alignment"}
DUB_FIELDS = {"subject_id", "transcript", "alpha", "debug", "webhook_url", "at", "until", "person", "background_of"}
DUB_OPTIONS = {
    "alpha": {"type": "number", "minimum": 0, "maximum": 1,
              "description": "weight of phoneme context against lip-shape continuity in clip selection"},
    "debug": {"type": "string", "description": "comma-separated debug outputs to add to the artifacts"},
    "background": dict(FILE, description="background video to paste the mouth into (default: the footage)"),
    "webhook_url": {"type": "string", "description": "POSTed (signed) when each job ends"},
    "at": {"type": "number", "description": "insert mode: the line replaces the background edit's dialogue from this "
                                            "time (s); the result is the whole edit. In a batch, one per audio: all "
                                            "lines go into one edit, one job"},
    "until": {"type": "number", "description": "with at: replace up to this time (s) instead of the line's length"},
    "person": {"type": "string", "description": "whose face to follow: auto, largest, center, a face index from the "
                                                "left, or a point x,y@t (pixels of the frame at t s)"},
    "background_of": {"type": "string", "description": "the id of an earlier job of yours whose background video to "
                                                       "reuse (instead of uploading it again)"},
}
ALIGNMENT = dict(FILE, description="phone alignment of the audio made elsewhere (.TextGrid or .json, ARPAbet, TIMIT, "
                                     "SAMPA or IPA), used instead of aligning; not with a transcript")


async def create(request: Request, service: Service, owner: str, key: str | None, *, file_fields: set[str],
                 text_fields: set[str], plan: Callable[[Service, str, Form], Creation],
                 render: Callable[[Service, str, str], Any]) -> JSONResponse:
    """The common path of every upload: receive, dedupe by idempotency key, validate
    (``plan(service, owner, form)``), put the files in place, record, enqueue, and answer with
    ``render(service, owner, id)`` of what was made. Any failure leaves nothing behind."""
    settings = service.settings
    incoming = int(request.headers.get("content-length") or 0)
    files.check_space(settings.data_dir, incoming, settings.min_free_mb)
    if key is None:  # refuse before receiving a body (a retry with a key may be a replay: checked below)
        await run_in_threadpool(check_stored, service, owner, incoming)
    staging = files.uploads_dir(settings.data_dir) / secrets.token_hex(12)
    form = await receive_form(request, staging, file_fields=file_fields, text_fields=text_fields,
                              max_file_bytes=settings.max_upload_bytes, max_files=settings.max_files)
    request_hash = hashlib.sha256(f"{request.url.path}\0{form.digest}".encode()).hexdigest()
    creation: Creation | None = None
    try:
        if key is not None:
            earlier = await run_in_threadpool(replay, service, owner, key, request_hash)
            if earlier is not None:
                return JSONResponse(await run_in_threadpool(render, service, owner, earlier), status_code=202,
                                    headers={"Idempotent-Replayed": "true"})
        creation = await run_in_threadpool(plan, service, owner, form)
        await run_in_threadpool(check_queued, service, owner, creation)
        await run_in_threadpool(check_stored, service, owner, sum(upload.size for upload in form.files))
        await run_in_threadpool(creation.install)
        created = await run_in_threadpool(lambda: service.store.create(
            owner=owner, idempotency_key=key, request_hash=request_hash, resource=creation.resource,
            subject=creation.subject, batch=creation.batch, new_jobs=creation.jobs))
        if not created:  # a concurrent request with the same key won
            creation.remove()
            earlier = await run_in_threadpool(replay, service, owner, key, request_hash)
            return JSONResponse(await run_in_threadpool(render, service, owner, earlier), status_code=202,
                                headers={"Idempotent-Replayed": "true"})
    except BaseException:
        if creation is not None:
            creation.remove()
        raise
    finally:
        form.discard()
    log.info("key %s created %s (%d job(s))", key_id(owner), creation.resource, len(creation.jobs))
    try:
        await run_in_threadpool(enqueue_runnable, service, creation.jobs)
    except Exception as error:  # the jobs are recorded; the workers' sweep sends their messages later
        if down_dependency(error) is None:
            raise
        log.warning("created %s but could not queue it (the %s is unreachable); the sweep will",
                    creation.resource, down_dependency(error))
    return JSONResponse(await run_in_threadpool(render, service, owner, creation.resource), status_code=202)
