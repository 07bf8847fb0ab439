"""The HTTP API (``/v1``): a thin layer over the job store and the queue; the work itself runs in
the workers (:mod:`app.worker`), which call :mod:`rewrite.pipeline`.

``create_app()`` builds the app from :class:`app.settings.Settings` (environment variables); run
it with ``rewrite serve`` or ``uvicorn --factory app.api:create_app``.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import mimetypes
import os
import secrets
import shutil
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, FastAPI, Header, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from app import files, insert, quotas, schemas, validate
from app.auth import KeyRing, key_id, webhook_secret
from app.errors import ApiError, not_found
from app.metrics import DiskCollector, HttpMetrics, JobCollector
from app.outages import OUTAGE_ERRORS, RETRY_AFTER_SECONDS, Unavailable, down_dependency, unreachable
from app.queue import JobQueue
from app.quotas import RequestRate
from app.settings import Settings
from app.store import (CANCELED, DUB_JOB, FAILED, FINAL_STATES, JOB_STATES, QUEUED, SUBJECT_JOB, SUCCEEDED,
                       Row, Store, decode_cursor, new_id)
from app.store import jobs as jobs_table
from app.store import subjects as subjects_table
from app.uploads import Form, UploadedFile, receive_form

log = logging.getLogger("rewrite.api")

LONG_POLL_MAX_SECONDS = 30.0
_POLL_SECONDS = 0.25
_ERRORS = {status: {"model": schemas.ErrorBody} for status in (401, 404, 409, 410, 413, 415, 422, 429, 503, 507)}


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


@dataclass
class Creation:
    """Rows to insert for one POST, and the input files to put in place first."""

    data_dir: Path
    resource: str
    jobs: list[Row]
    subject: Row | None = None
    batch: Row | None = None
    moves: list[tuple[Path, Path]] = field(default_factory=list)  # staged upload -> input file
    texts: list[tuple[Path, str | None]] = field(default_factory=list)  # transcript files
    links: list[tuple[Path, Path]] = field(default_factory=list)  # an earlier job's input -> input file

    def install(self) -> None:
        """Move the uploads into the jobs' input dirs (an upload used by several jobs, such as a
        batch's background, is hard-linked)."""
        for job in self.jobs:
            files.input_dir(self.data_dir, job["id"]).mkdir(parents=True)
        moved: dict[Path, Path] = {}
        for source, target in self.moves:
            if source in moved:
                os.link(moved[source], target)
            else:
                os.replace(source, target)
                moved[source] = target
        for source, target in self.links:
            os.link(source, target)
        for path, text in self.texts:
            validate.write_text(path, text)
        seen: set[tuple[int, int]] = set()  # an upload hard-linked into several jobs is stored once
        for job in self.jobs:
            job["stored_bytes"] = files.stored_bytes([files.input_dir(self.data_dir, job["id"])], seen)

    def remove(self) -> None:
        """Undo :meth:`install` when the rows could not be inserted: no input files without a job."""
        for job in self.jobs:
            shutil.rmtree(files.job_dir(self.data_dir, job["id"]), ignore_errors=True)


def _service(request: Request) -> Service:
    """The :class:`Service` of the app handling ``request`` (a FastAPI dependency)."""
    return request.app.state.service


def _owner(request: Request, authorization: Annotated[str | None, Header()] = None) -> str:
    """The owner id of the request's API key; 401 without a valid key, 429 over its request rate
    (a FastAPI dependency)."""
    service = _service(request)
    owner = service.keys.owner(authorization)
    service.rate.check(owner, service.keys.quota(owner))
    return owner


ServiceDep = Annotated[Service, Depends(_service)]
OwnerDep = Annotated[str, Depends(_owner)]
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", max_length=200,
                                             description="retries with the same key and body return the "
                                                         "same resource; another body gets 409")]
WaitSeconds = Annotated[float, Query(ge=0, description="long-poll: wait up to this many seconds (at most 30) "
                                                       "for the job to change or end")]


def _multipart(fields: dict[str, dict[str, Any]], required: list[str]) -> dict[str, Any]:
    """OpenAPI description of a multipart body (parsed by :mod:`app.uploads`, not by FastAPI)."""
    return {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
        "type": "object", "properties": fields, "required": required}}}}}


_FILE = {"type": "string", "format": "binary"}
_FILES = {"type": "array", "items": _FILE}
_TEXT = {"type": "string"}
_DUB_FILES = {"audio", "background", "alignment"}
_DUB_FIELDS = {"subject_id", "transcript", "alpha", "debug", "webhook_url", "at", "until", "person", "background_of"}
_DUB_OPTIONS = {
    "alpha": {"type": "number", "minimum": 0, "maximum": 1,
              "description": "weight of phoneme context against lip-shape continuity in clip selection"},
    "debug": {"type": "string", "description": "comma-separated debug outputs to add to the artifacts"},
    "background": dict(_FILE, description="background video to paste the mouth into (default: the footage)"),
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
_ALIGNMENT = dict(_FILE, description="phone alignment of the audio made elsewhere (.TextGrid or .json, ARPAbet, TIMIT, "
                                     "SAMPA or IPA), used instead of aligning; not with a transcript")


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the service's app: the ``/v1`` routes, health, readiness and metrics.

    Creates the store's schema and the uploads dir first, so a misconfigured store, queue or data
    dir fails at startup rather than on the first request.

    Parameters
    ----------
    settings
        The configuration; default: read from the environment (``REWRITE_*``).

    Raises
    ------
    app.settings.ConfigError
        No API keys are configured (and not ``open``), the keys file is unreadable, or a store or
        queue URL is not one the service knows.
    """
    settings = settings or Settings()
    settings.check_auth()
    files.uploads_dir(settings.data_dir).mkdir(parents=True, exist_ok=True)
    store = Store(settings.store_url)
    store.create_schema()
    queue = JobQueue(settings)
    service = Service(settings, store, queue, KeyRing(settings),
                      validate.Limits(settings.max_video_seconds, settings.max_audio_seconds), _debug_outputs())

    app = FastAPI(title="video-rewrite", version="1", docs_url=None,  # /docs: app.studio serves it offline
                  description="Make the person in your footage mouth new audio (Video Rewrite, Bregler et al. "
                              "1997). Upload footage once as a subject, then submit dub jobs with new audio.")
    app.state.service = service
    registry = CollectorRegistry()
    registry.register(JobCollector(store, queue, live_within=settings.worker_timeout_seconds))
    registry.register(DiskCollector(settings.data_dir))
    http_metrics = HttpMetrics(registry)
    app.middleware("http")(http_metrics.middleware)
    _install_error_handlers(app)

    @app.get("/healthz", tags=["operations"], summary="the process is up")
    def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/readyz", tags=["operations"], summary="the store, the queue and the data dir work",
             responses={503: {"model": schemas.ErrorBody}})
    def readyz() -> JSONResponse:
        down = unreachable(store, queue, settings.data_dir, settings.min_free_mb)
        if down:  # unauthenticated: name what is down, never its address or the driver's message
            return JSONResponse({"error": {"code": "not_ready", "message": "not ready: " + "; ".join(down.values())},
                                 "down": sorted(down)}, status_code=503,
                                headers={"Retry-After": str(RETRY_AFTER_SECONDS)})
        live = store.live_workers(settings.worker_timeout_seconds)
        return JSONResponse({"status": "ready", "queue_depth": queue.depth(), "workers": len(live)})

    @app.get("/metrics", tags=["operations"], summary="Prometheus metrics")
    def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    app.include_router(_router())
    from app import studio  # imports this module: only once it is complete

    studio.install(app)
    return app


def _install_error_handlers(app: FastAPI) -> None:
    """Every error answer is ``{"error": {"code", "message"}}``; an unexpected exception is logged
    and answered with a 500 that shows no traceback."""

    @app.exception_handler(ApiError)
    async def api_error(_request: Request, error: ApiError) -> JSONResponse:
        return JSONResponse(error.body(), status_code=error.status, headers=error.headers)

    @app.exception_handler(RequestValidationError)
    async def bad_request(_request: Request, error: RequestValidationError) -> JSONResponse:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or e['loc'][0]}: {e['msg']}"
                             for e in error.errors())
        return JSONResponse({"error": {"code": "bad_request", "message": f"{problems}; see /docs"}}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, error: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(error.status_code, "http_error")
        return JSONResponse({"error": {"code": code, "message": str(error.detail)}}, status_code=error.status_code)

    @app.exception_handler(ClientDisconnect)
    async def disconnected(_request: Request, _error: ClientDisconnect) -> Response:
        return Response(status_code=499)

    async def unavailable(request: Request, error: Exception) -> JSONResponse:
        dependency = error.dependency if isinstance(error, Unavailable) else down_dependency(error)
        if dependency is None:  # another database or Redis error: a bug, answered by `internal`
            raise error
        log.warning("%s %s: the %s is unreachable (%s)", request.method, request.url.path, dependency,
                    type(error).__name__)
        return JSONResponse({"error": {"code": "unavailable", "message": f"the service's {dependency} is "
                                       f"unreachable for a moment; retry in {RETRY_AFTER_SECONDS} s"}},
                            status_code=503, headers={"Retry-After": str(RETRY_AFTER_SECONDS)})

    for kind in OUTAGE_ERRORS:
        app.exception_handler(kind)(unavailable)

    @app.exception_handler(Exception)
    async def internal(request: Request, error: Exception) -> JSONResponse:
        log.exception("internal error on %s %s", request.method, request.url.path)
        return JSONResponse({"error": {"code": "internal", "message": "internal error; the operators have the "
                                                                      "details in the service log"}}, status_code=500)


# --- helpers -------------------------------------------------------------------------------------


def _job(service: Service, owner: str, job_id: str) -> Row:
    """The owner's job ``job_id``; 404 if it does not exist or belongs to someone else."""
    return _found(service.store.get_job(owner, job_id), "job", job_id)


def _found(row: Row | None, what: str, ident: str) -> Row:
    """``row`` if the store found it; else 404, also for another owner's (see :func:`app.errors.not_found`)."""
    if row is None:
        raise not_found(what, ident)
    return row


def _subject_rows(service: Service, owner: str, subject_id: str) -> tuple[Row, Row]:
    """The owner's subject and its analysis job; 404 if the subject is not the owner's."""
    row = _found(service.store.get_subject(owner, subject_id), "subject", subject_id)
    job = service.store.get_job(owner, row["job_id"])
    assert job is not None, "a subject's analysis job is deleted only with the subject"
    return row, job


async def _long_poll(request: Request, load: Callable[[], Row], row: Row, wait: float) -> Row:
    """Return ``row`` reloaded as soon as it changes or is final, or after ``wait`` seconds."""
    deadline = time.monotonic() + min(wait, LONG_POLL_MAX_SECONDS)
    while row["state"] not in FINAL_STATES and time.monotonic() < deadline:
        await asyncio.sleep(min(_POLL_SECONDS, max(0.0, deadline - time.monotonic())))
        if await request.is_disconnected():
            break
        new = await run_in_threadpool(load)
        if (new["updated_at"], new["state"]) != (row["updated_at"], row["state"]):
            return new
    return row


def _new_job(owner: str, kind: str, subject_id: str, now: float, *, inputs: dict[str, Any],
             options: dict[str, Any] | None = None, batch_id: str | None = None,
             webhook_url: str | None = None, runnable: bool = True) -> Row:
    """A new queued job row; not ``runnable`` means it waits for its subject's analysis (not enqueued)."""
    return dict(id=new_id("job"), owner=owner, kind=kind, subject_id=subject_id, batch_id=batch_id, state=QUEUED,
                stage=None if runnable else "waiting_for_subject", progress=0.0, created_at=now,
                enqueued_at=now if runnable else None, updated_at=now, stages={}, attempt=0,
                cancel_requested=False, options=options or {}, inputs=inputs, artifacts={},
                webhook_url=webhook_url, webhook_attempts=0)


def _debug_outputs() -> tuple[str, ...]:
    """The debug outputs ``dub(debug=...)`` can make (the renderer's list)."""
    from rewrite.composite import DEBUG_KINDS

    return tuple(DEBUG_KINDS)


def _ready_subject(service: Service, owner: str, subject_id: str | None) -> tuple[Row, bool]:
    """The subject a dub is for, and whether it is built; 404 unknown, 409 if it never will be."""
    if subject_id is None:
        raise ApiError(422, "bad_option", "subject_id is required: create a subject with POST /v1/subjects first")
    row, job = _subject_rows(service, owner, subject_id)
    if job["state"] in (FAILED, CANCELED):
        reason = f": {job['error_message']}" if job["error_message"] else ""
        what = "failed" if job["state"] == FAILED else "was canceled"
        raise ApiError(409, "subject_failed", f"the analysis of subject {subject_id!r} {what}{reason}; "
                                              "create a new subject")
    return row, job["state"] == SUCCEEDED


def _dub_inputs(service: Service, form: Form, job_id: str, audio: UploadedFile, transcript: str | None,
                background: tuple[UploadedFile, Any, dict[str, Any]] | None,
                creation: Creation, alignment: UploadedFile | None = None) -> dict[str, Any]:
    """Probe one audio upload and plan where its files go; returns the job's ``inputs``."""
    info, described = validate.check_media(audio, validate.AUDIO, service.limits)
    validate.check_transcript(transcript, info.duration, audio.filename)
    folder = files.input_dir(service.settings.data_dir, job_id)
    creation.moves.append((audio.path, folder / validate.stored_name("audio", info)))
    creation.texts.append((folder / "transcript.txt", transcript))
    inputs: dict[str, Any] = {"audio": described, "transcript": transcript is not None}
    if alignment is not None:
        if transcript is not None:
            raise ApiError(422, "bad_option", "send a transcript or an alignment of the audio, not both: the alignment's "
                                              "timing is used as it is, the transcript is aligned by the service")
        suffix, inputs["alignment"] = validate.check_alignment(alignment, info.duration, audio.filename)
        creation.moves.append((alignment.path, folder / f"alignment{suffix}"))
    if background is not None:
        inputs["background"] = _place_background(creation, background, folder)
    return inputs


def _place_background(creation: Creation, background: tuple[UploadedFile | Path, Any, dict[str, Any]],
                      folder: Path) -> dict[str, Any]:
    """Plan the background into the job's inputs: an upload is moved there, an earlier job's
    background (``background_of``) hard-linked; returns its description."""
    source, info, described = background
    target = folder / validate.stored_name("background", info)
    if isinstance(source, Path):
        creation.links.append((source, target))
    else:
        creation.moves.append((source.path, target))
    return described


def _dub_form(service: Service, owner: str, form: Form, *, single: bool
              ) -> tuple[Row, bool, list[UploadedFile], dict[str, Any], str | None]:
    """What ``POST /v1/jobs`` (``single``: exactly one audio) and ``POST /v1/batches`` (one or
    more) share, checked in this order: the subject and whether it is built, the audio files,
    the options and the webhook URL."""
    subject, ready = _ready_subject(service, owner, form.value("subject_id"))
    audios = form.files_named("audio")
    if single and len(audios) != 1:
        raise ApiError(422, "bad_option", f"send exactly one 'audio' file (got {len(audios)}); "
                                          "POST /v1/batches takes many")
    if not audios:
        raise ApiError(422, "bad_option", "send one or more 'audio' files")
    webhook_url = validate.parse_webhook_url(form.value("webhook_url"), service.settings.webhook_allow_private)
    return subject, ready, audios, _dub_options(service, form), webhook_url


def _dub_options(service: Service, form: Form) -> dict[str, Any]:
    """The validated ``alpha`` and ``debug`` fields of a dub form, as the job's ``options``."""
    options: dict[str, Any] = {}
    alpha = validate.parse_alpha(form.value("alpha"))
    if alpha is not None:
        options["alpha"] = alpha
    debug = form.values("debug")
    if any(value.strip() for value in debug):
        options["debug"] = validate.parse_debug(debug, service.debug_outputs)
    person = insert.person_option(form)
    if person is not None:
        options["person"] = person
    return options


def _insert_options(form: Form, options: dict[str, Any], audios: list[UploadedFile], service: Service,
                    background: tuple[UploadedFile, Any, dict[str, Any]] | None) -> list[dict[str, Any]] | None:
    """The lines' ``at``/``until`` of a dub form, checked against the edit (422), or None (no insert)."""
    times = insert.insert_times(form, len(audios), background is not None)
    if times is None:
        return None
    seconds = [validate.check_media(audio, validate.AUDIO, service.limits)[0].duration for audio in audios]
    insert.check_windows(times, seconds, background[1])
    if options.get("debug"):
        raise ApiError(422, "bad_option", "debug outputs are not available in insert mode (at)")
    return times


def _lines_inputs(service: Service, job_id: str, audios: list[UploadedFile], transcripts: list[str | None],
                  background: tuple[UploadedFile, Any, dict[str, Any]], creation: Creation) -> dict[str, Any]:
    """Inputs of a job putting several lines into one edit: ``line-N.*``, ``transcript-N.txt``, the background."""
    folder = files.input_dir(service.settings.data_dir, job_id)
    lines = []
    for n, (audio, transcript) in enumerate(zip(audios, transcripts)):
        info, described = validate.check_media(audio, validate.AUDIO, service.limits)
        validate.check_transcript(transcript, info.duration, audio.filename)
        creation.moves.append((audio.path, folder / validate.stored_name(f"line-{n}", info)))
        creation.texts.append((folder / f"transcript-{n}.txt", transcript))
        lines.append({"audio": described, "transcript": transcript is not None})
    return {"lines": lines, "background": _place_background(creation, background, folder)}


def _background(service: Service, form: Form) -> tuple[UploadedFile, Any, dict[str, Any]] | None:
    """The optional background video of a dub form, probed once (a batch shares it): (upload,
    probe, description), or None."""
    uploads = form.files_named("background")
    if len(uploads) > 1:
        raise ApiError(422, "bad_option", "send at most one background video")
    if not uploads:
        return None
    info, described = validate.check_media(uploads[0], validate.BACKGROUND, service.limits)
    return uploads[0], info, described


def _any_background(service: Service, owner: str, form: Form) -> tuple[UploadedFile | Path, Any, dict[str, Any]] | None:
    """The dub's background: an upload, or (``background_of``: a job id) that earlier job's, so a
    long edit is uploaded once and reused by every later job."""
    uploaded = _background(service, form)
    earlier = form.value("background_of")
    if earlier is None or not earlier.strip():
        return uploaded
    if uploaded is not None:
        raise ApiError(422, "bad_option", "send a background video or background_of, not both")
    row = _job(service, owner, earlier.strip())
    stored = sorted(files.input_dir(service.settings.data_dir, row["id"]).glob("background.*"))
    if not (row["inputs"] or {}).get("background"):
        raise ApiError(422, "bad_option", f"job {row['id']!r} has no background video to reuse; upload it")
    if not stored:
        raise ApiError(409, "background_gone", f"the background of job {row['id']!r} is no longer stored; "
                                               "upload it again")
    from rewrite.media import probe

    return stored[0], probe(stored[0]), row["inputs"]["background"]


async def _create(request: Request, service: Service, owner: str, key: str | None, *, file_fields: set[str],
                  text_fields: set[str], plan: Callable[[Form], Creation],
                  render: Callable[[str], Awaitable[Any] | Any]) -> JSONResponse:
    """The common path of every upload: receive, dedupe by idempotency key, validate, put the
    files in place, record, enqueue. Any failure leaves nothing behind."""
    settings = service.settings
    incoming = int(request.headers.get("content-length") or 0)
    files.check_space(settings.data_dir, incoming, settings.min_free_mb)
    if key is None:  # refuse before receiving a body (a retry with a key may be a replay: checked below)
        await run_in_threadpool(_check_stored, service, owner, incoming)
    staging = files.uploads_dir(settings.data_dir) / secrets.token_hex(12)
    form = await receive_form(request, staging, file_fields=file_fields, text_fields=text_fields,
                              max_file_bytes=settings.max_upload_bytes, max_files=settings.max_files)
    request_hash = hashlib.sha256(f"{request.url.path}\0{form.digest}".encode()).hexdigest()
    creation: Creation | None = None
    try:
        if key is not None:
            replay = await run_in_threadpool(_replay, service, owner, key, request_hash)
            if replay is not None:
                return JSONResponse(await run_in_threadpool(render, replay), status_code=202,
                                    headers={"Idempotent-Replayed": "true"})
        creation = await run_in_threadpool(plan, form)
        await run_in_threadpool(_check_queued, service, owner, creation)
        await run_in_threadpool(_check_stored, service, owner, sum(upload.size for upload in form.files))
        await run_in_threadpool(creation.install)
        created = await run_in_threadpool(lambda: service.store.create(
            owner=owner, idempotency_key=key, request_hash=request_hash, resource=creation.resource,
            subject=creation.subject, batch=creation.batch, new_jobs=creation.jobs))
        if not created:  # a concurrent request with the same key won
            creation.remove()
            replay = await run_in_threadpool(_replay, service, owner, key, request_hash)
            return JSONResponse(await run_in_threadpool(render, replay), status_code=202,
                                headers={"Idempotent-Replayed": "true"})
    except BaseException:
        if creation is not None:
            creation.remove()
        raise
    finally:
        form.discard()
    log.info("key %s created %s (%d job(s))", key_id(owner), creation.resource, len(creation.jobs))
    try:
        await run_in_threadpool(_enqueue_runnable, service, creation.jobs)
    except Exception as error:  # the jobs are recorded; the workers' sweep sends their messages later
        if down_dependency(error) is None:
            raise
        log.warning("created %s but could not queue it (the %s is unreachable); the sweep will",
                    creation.resource, down_dependency(error))
    return JSONResponse(await run_in_threadpool(render, creation.resource), status_code=202)


def _check_queued(service: Service, owner: str, creation: Creation) -> None:
    """429 if the new jobs would put the owner over its quota of waiting jobs."""
    quota = service.keys.quota(owner)
    if quota.queued is not None:
        quotas.check_queued(owner, quota, service.store.count_jobs(owner, QUEUED), len(creation.jobs))


def _check_stored(service: Service, owner: str, adding: int) -> None:
    """413 if keeping ``adding`` more bytes would put the owner over its quota of stored bytes."""
    quota = service.keys.quota(owner)
    if quota.stored_mb is not None:
        quotas.check_stored(owner, quota, service.store.stored_bytes(owner), adding)


def _replay(service: Service, owner: str, key: str, request_hash: str) -> str | None:
    """The resource id an earlier request with this idempotency key created, or None if none did;
    409 if that request had another body (a reused key must not silently return something else)."""
    found = service.store.find_idempotent(owner, key)
    if found is None:
        return None
    if found["request_hash"] != request_hash:
        raise ApiError(409, "idempotency_conflict", f"Idempotency-Key {key!r} was already used for a different "
                                                    "request; use a new key for a new request")
    return found["resource"]


def _enqueue_runnable(service: Service, new_jobs: list[Row]) -> None:
    """Queue the jobs that can run now. Dub jobs wait for their subject; the worker that finishes
    the subject queues them, and re-checking here closes the race with that worker."""
    runnable = [job["id"] for job in new_jobs if job["enqueued_at"] is not None]
    waiting = [job for job in new_jobs if job["enqueued_at"] is None]
    if waiting:
        subject = service.store.get_subject(None, waiting[0]["subject_id"])
        if subject is not None and subject["path"] is not None:
            runnable += [job["id"] for job in waiting]
            service.store.mark_enqueued([job["id"] for job in waiting])
    for job_id in runnable:
        service.queue.enqueue(job_id)


def _job_json(service: Service, owner: str, job_id: str) -> dict[str, Any]:
    """The owner's job as the API shows it (what a POST answers with, also on replay)."""
    return _job_view(service, _job(service, owner, job_id)).model_dump(mode="json")


def _job_view(service: Service, row: Row, now: float | None = None) -> schemas.Job:
    """:func:`app.schemas.job_view` with this service's retention (for ``expires_at``)."""
    return schemas.job_view(row, time.time() if now is None else now, retention=service.settings.retention_seconds)


def _subject_json(service: Service, owner: str, subject_id: str) -> dict[str, Any]:
    """The owner's subject as the API shows it."""
    row, job = _subject_rows(service, owner, subject_id)
    return schemas.subject_view(row, job, time.time()).model_dump(mode="json")


def _batch_json(service: Service, owner: str, batch_id: str) -> dict[str, Any]:
    """The owner's batch with its jobs as the API shows it; 404 if not the owner's."""
    row = _found(service.store.get_batch(owner, batch_id), "batch", batch_id)
    return schemas.batch_view(row, service.store.batch_jobs(batch_id), time.time(),
                              retention=service.settings.retention_seconds).model_dump(mode="json")


def _page_args(limit: int, cursor: str | None) -> dict[str, Any]:
    """Paging arguments for :meth:`app.store.Store.page`; a cursor we did not issue is a 422, not a 500."""
    if cursor is not None:
        try:
            decode_cursor(cursor)
        except ValueError:
            raise ApiError(422, "bad_cursor", "cursor is not one this API returned; start again without it") from None
    return {"limit": limit, "cursor": cursor}


# --- routes --------------------------------------------------------------------------------------


def _router() -> APIRouter:
    """The ``/v1`` routes. Their OpenAPI text comes from ``summary`` (the handlers have no
    docstrings on purpose: FastAPI would publish them as the operation descriptions)."""
    router = APIRouter(prefix="/v1", responses=_ERRORS)

    @router.post("/subjects", status_code=202, response_model=schemas.Subject, tags=["subjects"],
                 summary="upload footage of a person and analyse it",
                 openapi_extra=_multipart({"video": _FILES, "transcript": {"type": "array", "items": _TEXT},
                                           "alignment": dict(_FILES, description="one phone alignment (.TextGrid/.json) "
                                                             "per video, in order, used instead of aligning it"),
                                           "name": _TEXT, "webhook_url": _DUB_OPTIONS["webhook_url"],
                                           "person": _DUB_OPTIONS["person"]}, ["video"]))
    async def create_subject(request: Request, service: ServiceDep, owner: OwnerDep,
                             idempotency_key: IdempotencyKey = None) -> JSONResponse:
        def plan(form: Form) -> Creation:
            videos = form.files_named("video")
            if not videos:
                raise ApiError(422, "bad_option", "send at least one 'video' file of the person talking")
            transcripts = validate.transcripts_for(videos, form.values("transcript"), "video")
            alignments = validate.alignments_for(videos, form.files_named("alignment"), "video")
            now = time.time()
            subject_id = new_id("sub")
            webhook_url = validate.parse_webhook_url(form.value("webhook_url"), service.settings.webhook_allow_private)
            person = insert.person_option(form)
            job = _new_job(owner, SUBJECT_JOB, subject_id, now, inputs={}, options={"person": person} if person else None,
                           webhook_url=webhook_url)
            creation = Creation(service.settings.data_dir, subject_id, [job])
            folder = files.input_dir(service.settings.data_dir, job["id"])
            described_videos = []
            for index, (upload, transcript, alignment) in enumerate(zip(videos, transcripts, alignments)):
                info, described = validate.check_media(upload, validate.FOOTAGE, service.limits)
                validate.check_transcript(transcript, info.duration, upload.filename)
                creation.moves.append((upload.path, folder / validate.stored_name(f"video-{index}", info)))
                creation.texts.append((folder / f"transcript-{index}.txt", transcript))
                described_videos.append(dict(described, transcript=transcript is not None))
                if alignment is not None:
                    suffix, described_videos[-1]["alignment"] = validate.check_alignment(alignment, info.duration, upload.filename)
                    creation.moves.append((alignment.path, folder / f"alignment-{index}{suffix}"))
            job["inputs"] = {"videos": described_videos}
            creation.subject = dict(id=subject_id, owner=owner, job_id=job["id"], created_at=now,
                                    name=validate.parse_name(form.value("name"), videos[0].filename),
                                    videos=described_videos)
            return creation

        return await _create(request, service, owner, idempotency_key, file_fields={"video", "alignment"},
                             text_fields={"transcript", "name", "webhook_url", "person"}, plan=plan,
                             render=lambda ident: _subject_json(service, owner, ident))

    @router.get("/subjects", response_model=schemas.SubjectPage, tags=["subjects"], summary="your subjects")
    def list_subjects(service: ServiceDep, owner: OwnerDep, limit: Annotated[int, Query(ge=1, le=100)] = 20,
                      cursor: str | None = None) -> schemas.SubjectPage:
        rows, next_cursor = service.store.page(subjects_table, owner, **_page_args(limit, cursor))
        job_rows = service.store.jobs_by_id([row["job_id"] for row in rows])
        now = time.time()
        return schemas.SubjectPage(items=[schemas.subject_view(row, job_rows[row["job_id"]], now, with_coverage=False)
                                          for row in rows], next_cursor=next_cursor)

    @router.get("/subjects/{subject_id}", response_model=schemas.Subject, tags=["subjects"],
                summary="a subject: state, its analysis job, coverage report once ready")
    async def get_subject(request: Request, subject_id: str, service: ServiceDep, owner: OwnerDep,
                          wait: WaitSeconds = 0) -> dict[str, Any]:
        row, job = await run_in_threadpool(_subject_rows, service, owner, subject_id)
        if wait > 0:
            job = await _long_poll(request, lambda: _job(service, owner, row["job_id"]), job, wait)
            row = await run_in_threadpool(service.store.get_subject, owner, subject_id) or row
        return schemas.subject_view(row, job, time.time()).model_dump(mode="json")

    @router.delete("/subjects/{subject_id}", status_code=204, tags=["subjects"],
                   summary="delete a subject and its footage (its finished dub jobs stay)")
    def delete_subject(subject_id: str, service: ServiceDep, owner: OwnerDep) -> Response:
        row, _job_row = _subject_rows(service, owner, subject_id)
        active = service.store.delete_subject(subject_id)
        if active:
            raise ApiError(409, "subject_busy", f"{active} job(s) of this subject are queued or running; cancel them "
                                                "(POST /v1/jobs/{id}/cancel) or let them end, then delete")
        shutil.rmtree(files.job_dir(service.settings.data_dir, row["job_id"]), ignore_errors=True)
        return Response(status_code=204)

    @router.post("/jobs", status_code=202, response_model=schemas.Job, tags=["jobs"],
                 summary="dub new audio with a subject",
                 openapi_extra=_multipart({"subject_id": _TEXT, "audio": _FILE, "transcript": _TEXT, "alignment": _ALIGNMENT,
                                           **_DUB_OPTIONS},
                                          ["subject_id", "audio"]))
    async def create_job(request: Request, service: ServiceDep, owner: OwnerDep,
                         idempotency_key: IdempotencyKey = None) -> JSONResponse:
        def plan(form: Form) -> Creation:
            subject, ready, audios, options, webhook_url = _dub_form(service, owner, form, single=True)
            background = _any_background(service, owner, form)
            times = _insert_options(form, options, audios, service, background)
            if times is not None:
                options.update(times[0])
            job = _new_job(owner, DUB_JOB, subject["id"], time.time(), inputs={}, options=options,
                           webhook_url=webhook_url, runnable=ready)
            creation = Creation(service.settings.data_dir, job["id"], [job])
            alignment = validate.alignments_for(audios, form.files_named("alignment"), "audio")[0]
            job["inputs"] = _dub_inputs(service, form, job["id"], audios[0], form.value("transcript"),
                                        background, creation, alignment)
            return creation

        return await _create(request, service, owner, idempotency_key, file_fields=_DUB_FILES,
                             text_fields=_DUB_FIELDS, plan=plan,
                             render=lambda ident: _job_json(service, owner, ident))

    @router.post("/batches", status_code=202, response_model=schemas.Batch, tags=["batches"],
                 summary="dub many audio files with one subject (one job each; with at, one job placing them all in the edit)",
                 openapi_extra=_multipart({"subject_id": _TEXT, "audio": _FILES,
                                           "transcript": {"type": "array", "items": _TEXT},
                                           "alignment": dict(_FILES, description="one phone alignment per audio file, "
                                                             "in order, used instead of aligning it"), **_DUB_OPTIONS},
                                          ["subject_id", "audio"]))
    async def create_batch(request: Request, service: ServiceDep, owner: OwnerDep,
                           idempotency_key: IdempotencyKey = None) -> JSONResponse:
        def plan(form: Form) -> Creation:
            subject, ready, audios, options, webhook_url = _dub_form(service, owner, form, single=False)
            transcripts = validate.transcripts_for(audios, form.values("transcript"), "audio")
            alignments = validate.alignments_for(audios, form.files_named("alignment"), "audio")
            background = _any_background(service, owner, form)
            now = time.time()
            batch_id = new_id("bat")
            creation = Creation(service.settings.data_dir, batch_id, [], batch=dict(id=batch_id, owner=owner, subject_id=subject["id"],
                                                         created_at=now))
            times = _insert_options(form, options, audios, service, background)
            if times is not None:  # every line into the one edit: one job, one output
                if any(alignment is not None for alignment in alignments):
                    raise ApiError(422, "bad_option", "alignment files are not taken with 'at' (lines put into one "
                                                      "edit) yet: send transcripts, or send each line as its own job")
                job = _new_job(owner, DUB_JOB, subject["id"], now, inputs={}, options={**options, "lines": times},
                               batch_id=batch_id, webhook_url=webhook_url, runnable=ready)
                creation.jobs.append(job)
                job["inputs"] = _lines_inputs(service, job["id"], audios, transcripts, background, creation)
                return creation
            for audio, transcript, alignment in zip(audios, transcripts, alignments):
                job = _new_job(owner, DUB_JOB, subject["id"], now, inputs={}, options=options, batch_id=batch_id,
                               webhook_url=webhook_url, runnable=ready)
                creation.jobs.append(job)
                job["inputs"] = _dub_inputs(service, form, job["id"], audio, transcript, background, creation, alignment)
            return creation

        return await _create(request, service, owner, idempotency_key, file_fields=_DUB_FILES,
                             text_fields=_DUB_FIELDS, plan=plan,
                             render=lambda ident: _batch_json(service, owner, ident))

    @router.get("/batches/{batch_id}", response_model=schemas.Batch, tags=["batches"], summary="a batch and its jobs")
    def get_batch(batch_id: str, service: ServiceDep, owner: OwnerDep) -> dict[str, Any]:
        return _batch_json(service, owner, batch_id)

    @router.get("/jobs", response_model=schemas.JobPage, tags=["jobs"], summary="your jobs, newest first")
    def list_jobs(service: ServiceDep, owner: OwnerDep,
                  state: Annotated[str | None, Query(description="comma-separated states")] = None,
                  kind: Annotated[str | None, Query(pattern="^(subject|dub)$")] = None,
                  subject_id: str | None = None, batch_id: str | None = None,
                  limit: Annotated[int, Query(ge=1, le=100)] = 20, cursor: str | None = None) -> schemas.JobPage:
        states = [s.strip() for s in state.split(",") if s.strip()] if state else None
        if states and (unknown := [s for s in states if s not in JOB_STATES]):
            raise ApiError(422, "bad_option", f"unknown state(s) {unknown}; choose from {list(JOB_STATES)}")
        rows, next_cursor = service.store.page(jobs_table, owner, **_page_args(limit, cursor), state=states,
                                               kind=kind, subject_id=subject_id, batch_id=batch_id)
        now = time.time()
        return schemas.JobPage(items=[_job_view(service, row, now) for row in rows], next_cursor=next_cursor)

    @router.get("/jobs/{job_id}", response_model=schemas.Job, tags=["jobs"],
                summary="a job: state, stage, progress, timings, error")
    async def get_job(request: Request, job_id: str, service: ServiceDep, owner: OwnerDep,
                      wait: WaitSeconds = 0) -> dict[str, Any]:
        row = await run_in_threadpool(_job, service, owner, job_id)
        if wait > 0:
            row = await _long_poll(request, lambda: _job(service, owner, job_id), row, wait)
        return _job_view(service, row).model_dump(mode="json")

    @router.post("/jobs/{job_id}/cancel", status_code=202, response_model=schemas.Job, tags=["jobs"],
                 summary="cancel: a queued job ends now, a running one at its next stage")
    def cancel_job(job_id: str, service: ServiceDep, owner: OwnerDep) -> dict[str, Any]:
        row = _job(service, owner, job_id)
        if row["state"] not in FINAL_STATES:
            row = service.store.cancel(job_id) or row
            if row["kind"] == SUBJECT_JOB and row["state"] == CANCELED:
                service.store.fail_waiting(row["subject_id"], "subject_failed",
                                           "the subject's analysis was canceled; create a new subject")
        return _job_view(service, row).model_dump(mode="json")

    @router.get("/jobs/{job_id}/result", tags=["jobs"], summary="the dubbed mp4 (HTTP Range supported)",
                response_class=FileResponse, responses={200: {"content": {"video/mp4": {}}}})
    def get_result(job_id: str, service: ServiceDep, owner: OwnerDep) -> FileResponse:
        row = _job(service, owner, job_id)
        return FileResponse(_output_file(service, row, "result"), media_type="video/mp4", filename=f"{job_id}.mp4")

    @router.get("/jobs/{job_id}/artifacts/{name}", tags=["jobs"],
                summary="a by-product: alignment.TextGrid, selection.json, debug outputs")
    def get_artifact(job_id: str, name: str, service: ServiceDep, owner: OwnerDep) -> FileResponse:
        row = _job(service, owner, job_id)
        path = _output_file(service, row, name)
        return FileResponse(path, media_type=mimetypes.guess_type(path.name)[0] or "text/plain", filename=path.name)

    @router.get("/webhook-secret", response_model=schemas.WebhookSecret, tags=["webhooks"],
                summary="the key your webhooks are signed with (HMAC-SHA256 over 'TIMESTAMP.BODY')")
    def get_webhook_secret(service: ServiceDep, owner: OwnerDep) -> schemas.WebhookSecret:
        return schemas.WebhookSecret(secret=webhook_secret(service.settings, owner))

    return router


def _output_file(service: Service, row: Row, name: str) -> Path:
    """A file of a job's winning run: ``result`` (the mp4) or an artifact by name; 404/409/410 else."""
    if row["expired_at"] is not None:
        raise _expired(service, row)
    if row["state"] != SUCCEEDED:
        raise ApiError(409, "not_ready", f"job {row['id']} is {row['state']}; the output exists once it has "
                                         "succeeded (GET /v1/jobs/{id}?wait=30 to wait)")
    names = dict(row["artifacts"] or {})
    if row["kind"] == DUB_JOB:
        names["result"] = "result.mp4"
    if name not in names:
        raise ApiError(404, "not_found", f"job {row['id']} has no output {name!r}; it has {sorted(names)}")
    path = service.settings.data_dir / row["output_dir"] / names[name]
    if not path.exists():  # retention deleted it between reading the row and here
        raise _expired(service, row)
    return path


def _expired(service: Service, row: Row) -> ApiError:
    """410: the job's outputs were deleted by retention."""
    return ApiError(410, "expired", f"job {row['id']}'s outputs were deleted: results are kept "
                                    f"{service.settings.retention} after a job ends (REWRITE_RETENTION); "
                                    "submit the job again")
