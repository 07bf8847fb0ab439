"""The HTTP API: :func:`create_app` builds the app from :class:`app.settings.Settings` and includes
the routers of :mod:`app.routers` (FastAPI's bigger-applications layout). The API is a thin layer
over the job store and the queue; the work itself runs in the workers (:mod:`app.worker`), which
call :mod:`rewrite.pipeline`. Run it with ``rewrite serve`` or
``uvicorn --factory app.api:create_app``.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from prometheus_client import CollectorRegistry
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from app import files, validate
from app.auth import KeyRing
from app.dependencies import Service
from app.errors import ApiError
from app.metrics import DiskCollector, HttpMetrics, JobCollector
from app.outages import OUTAGE_ERRORS, RETRY_AFTER_SECONDS, Unavailable, down_dependency
from app.queue import JobQueue
from app.routers import batches, jobs, ops, studio, subjects
from app.settings import Settings
from app.store import Store

log = logging.getLogger("rewrite.api")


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
    app = FastAPI(title="video-rewrite", version="1", docs_url=None,  # /docs: app.routers.studio serves it offline
                  description="Make the person in your footage mouth new audio (Video Rewrite, Bregler et al. "
                              "1997). Upload footage once as a subject, then submit dub jobs with new audio.")
    app.state.service = Service(settings, store, queue, KeyRing(settings),
                                validate.Limits(settings.max_video_seconds, settings.max_audio_seconds),
                                _debug_outputs())
    app.state.registry = registry = CollectorRegistry()
    registry.register(JobCollector(store, queue, live_within=settings.worker_timeout_seconds))
    registry.register(DiskCollector(settings.data_dir))
    app.add_middleware(HttpMetrics(registry).middleware)
    _install_error_handlers(app)
    for router in (ops.router, subjects.router, jobs.router, batches.router, studio.router, studio.pages):
        app.include_router(router)
    studio.mount(app)
    return app


def _debug_outputs() -> tuple[str, ...]:
    """The debug outputs ``dub(debug=...)`` can make (the renderer's list)."""
    from rewrite.composite import DEBUG_KINDS

    return tuple(DEBUG_KINDS)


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


