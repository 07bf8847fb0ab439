"""The web studio at ``/`` and an offline ``/docs``, plus the read-only JSON the studio's pages need.

The studio is plain HTML, CSS and JavaScript in ``app/static/`` (no build step, nothing fetched from
another host): it talks to the same ``/v1`` API with the same keys. ``/docs`` is FastAPI's Swagger
UI with its script and styles served from the ``swagger-ui-bundle`` package instead of a CDN, so
both work in a closed network.

Endpoints added here (same auth and error style as the other routers):

- ``GET /v1/jobs/{id}/timeline``: a finished dub's words, phones, viseme classes, the footage clip
  each phone's mouth came from and the selection's costs, as one JSON document (from the job's
  ``alignment.TextGrid`` and ``selection.json``).
- ``GET /v1/subjects/{id}/footage/{video}``: a subject's footage video (HTTP Range), to play the
  clip a phone came from.
- ``DELETE /v1/jobs/{id}``: remove a dub job that has ended, with its files.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles
from swagger_ui_bundle import swagger_ui_path

from app import files
from app.dependencies import ERRORS, OwnerDep, ServiceDep, job_of, output_file, subject_rows
from app.errors import ApiError
from app.store import DUB_JOB, SUBJECT_JOB, SUCCEEDED

STATIC = Path(__file__).resolve().parent.parent / "static"
_VIDEO_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,120}$")
# The page loads nothing from another host (also a guard against injected markup); media play from
# blob URLs; the timeline positions its segments with style attributes.
_STUDIO_HEADERS = {"Cache-Control": "no-cache",
                   "Content-Security-Policy": "default-src 'self'; media-src 'self' blob:; img-src 'self' data: blob:; "
                                              "style-src 'self' 'unsafe-inline'; frame-ancestors 'none'"}


def mount(app: FastAPI) -> None:
    """Serve the studio's assets under ``/studio/`` and Swagger UI's under ``/docs-assets/``
    (mounts belong to the app, not to a router)."""
    app.mount("/studio", StaticFiles(directory=STATIC), name="studio")
    app.mount("/docs-assets", StaticFiles(directory=swagger_ui_path), name="docs-assets")


pages = APIRouter(include_in_schema=False)
"""The studio at ``/`` and ``/docs`` offline; the app must be made with ``docs_url=None``."""


@pages.get("/")
def studio() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers=_STUDIO_HEADERS)


@pages.get("/docs")
def docs(request: Request) -> HTMLResponse:
    app = request.app
    return get_swagger_ui_html(openapi_url=app.openapi_url or "/openapi.json", title=f"{app.title} API",
                               swagger_js_url="/docs-assets/swagger-ui-bundle.js",
                               swagger_css_url="/docs-assets/swagger-ui.css",
                               swagger_favicon_url="/studio/favicon.svg")


router = APIRouter(prefix="/v1", responses=ERRORS)
"""The read-only views the studio needs, and job deletion."""


@router.get("/jobs/{job_id}/timeline", tags=["jobs"],
            summary="a finished dub's words, phones, viseme classes, source clips and selection costs")
def get_timeline(job_id: str, service: ServiceDep, owner: OwnerDep) -> dict[str, Any]:
    row = job_of(service, owner, job_id)
    if row.kind != DUB_JOB:
        raise ApiError(404, "not_found", f"job {job_id} analyses a subject; only dub jobs have a timeline")
    return timeline(output_file(service, row, "alignment.TextGrid"), output_file(service, row, "selection.json"))


@router.get("/subjects/{subject_id}/footage/{video_id}", tags=["subjects"],
            summary="one of a ready subject's footage videos (HTTP Range supported)",
            response_class=FileResponse, responses={200: {"content": {"video/mp4": {}}}})
def get_footage(subject_id: str, video_id: str, service: ServiceDep, owner: OwnerDep) -> FileResponse:
    row, job = subject_rows(service, owner, subject_id)
    if job.state != SUCCEEDED or row.path is None:
        raise ApiError(409, "not_ready", f"subject {subject_id} is not ready; its footage is served once the "
                                         "analysis has succeeded")
    folder = service.settings.data_dir / row.path / "footage"
    found = sorted(folder.glob(f"{video_id}.*")) if _VIDEO_ID.match(video_id) else []
    if not found:
        known = sorted(path.stem for path in folder.glob("*"))
        raise ApiError(404, "not_found", f"subject {subject_id} has no footage {video_id!r}; it has {known}")
    return FileResponse(found[0], media_type="video/mp4")


@router.delete("/jobs/{job_id}", status_code=204, tags=["jobs"],
               summary="delete a dub job that has ended, with its files (a subject's analysis goes with "
                       "DELETE /v1/subjects/{id})")
def delete_job(job_id: str, service: ServiceDep, owner: OwnerDep) -> Response:
    row = job_of(service, owner, job_id)
    if row.kind == SUBJECT_JOB:
        raise ApiError(409, "subject_job", f"job {job_id} is the analysis of subject {row.subject_id}; "
                                           "delete the subject instead (DELETE /v1/subjects/{id})")
    if not service.store.delete_job(job_id):
        raise ApiError(409, "job_active", f"job {job_id} is {row.state}; cancel it "
                                          "(POST /v1/jobs/{id}/cancel) and delete it once it has ended")
    shutil.rmtree(files.job_dir(service.settings.data_dir, job_id), ignore_errors=True)
    return Response(status_code=204)


def timeline(alignment: Path, selection: Path) -> dict[str, Any]:
    """One dub's timeline: ``words``; ``phones``, each with its viseme class and the footage clip
    (video, frames, costs) its mouth came from; the selection's weights, total and mean costs and
    the warnings. The selection has one row per phone of the alignment, in order."""
    from rewrite.audio.segmentation import read
    from rewrite.subject.visemes import VISEME_CLASSES, VISEME_OF

    segmentation = read(alignment)
    report = json.loads(selection.read_text(encoding="utf-8"))
    rows = report["selection"]
    phones = []
    for index, phone in enumerate(segmentation.phones):
        label = "sil" if phone.label == "sp" else phone.label
        viseme = VISEME_CLASSES[VISEME_OF[label] - 1]
        phones.append({"phone": phone.label, "start": phone.start, "end": phone.end,
                       "viseme": viseme.number, "viseme_name": viseme.name, "viseme_kind": viseme.kind,
                       "source": _source(rows[index]) if index < len(rows) else None})
    summary = {key: report[key] for key in ("alpha", "beta", "gamma", "cost", "mean_d_p", "mean_d_s", "mean_d_t",
                                            "mean_d_c", "triphones", "fallbacks", "forced_fallbacks",
                                            "fallback_triphones", "guessed_words")}
    return {"duration": segmentation.duration,
            "words": [{"word": w.label, "start": w.start, "end": w.end} for w in segmentation.words],
            "phones": phones, "selection": summary, "warnings": report.get("warnings", [])}


def _source(row: dict[str, Any]) -> dict[str, Any]:
    """Where one phone's mouth came from: the footage video, its frames, the clip's triphone, costs."""
    return {key: row[key] for key in ("triphone", "clip", "clip_triphone", "video", "frames", "d_p", "d_s", "d_t",
                                      "d_c", "fallback", "available")}
