"""Operations: liveness (``/healthz``), readiness (``/readyz``) and Prometheus ``/metrics``;
unauthenticated, outside ``/v1``."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from app import schemas
from app.dependencies import ServiceDep
from app.outages import RETRY_AFTER_SECONDS, unreachable

router = APIRouter(tags=["operations"])
"""The operations routes."""


@router.get("/healthz", summary="the process is up")
def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/readyz", summary="the store, the queue and the data dir work", responses={503: {"model": schemas.ErrorBody}})
def readyz(service: ServiceDep) -> JSONResponse:
    settings = service.settings
    down, depth = unreachable(service.store, service.queue, settings.data_dir, settings.min_free_mb)
    if down:  # unauthenticated: name what is down, never its address or the driver's message
        return JSONResponse({"error": {"code": "not_ready", "message": "not ready: " + "; ".join(down.values())},
                             "down": sorted(down)}, status_code=503,
                            headers={"Retry-After": str(RETRY_AFTER_SECONDS)})
    live = service.store.live_workers(settings.worker_timeout_seconds)
    return JSONResponse({"status": "ready", "queue_depth": depth, "workers": len(live)})


@router.get("/metrics", summary="Prometheus metrics")
def metrics(request: Request) -> Response:
    return Response(generate_latest(request.app.state.registry), media_type=CONTENT_TYPE_LATEST)
