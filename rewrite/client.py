"""Python client of the video-rewrite HTTP service. Needs only httpx (tqdm for progress bars,
if installed); it imports nothing of the pipeline, so it is light to install and to import.

>>> from rewrite.client import Client
>>> with Client("http://127.0.0.1:8000", api_key="KEY") as client:       # doctest: +SKIP
...     subject = client.subjects.create(videos=["take1.mp4", "take2.mp4"], name="anna")
...     subject = client.subjects.wait(subject.id)
...     job = client.jobs.create(subject.id, "line1.wav", transcript="hello there")
...     job = client.jobs.wait(job.id, progress=True)
...     client.jobs.download(job.id, "line1.mp4")

Every call retries with exponential backoff on connection errors and 5xx answers. Creating
calls send an ``Idempotency-Key`` (one per call, the same on each retry), so a retry after a
lost answer returns the resource the first attempt created instead of creating it twice.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import random
import sys
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Generic, TypeVar

import httpx

from rewrite.errors import UserError

PathLike = str | os.PathLike[str]
# A transcript: the text itself (str), a file holding it (pathlib.Path), or None.
Transcript = str | Path | None

_RETRY_STATUS = {429, 500, 502, 503, 504}
_LONG_POLL_SECONDS = 25.0  # below the server's 30 s cap and typical proxy timeouts
_FINAL = ("succeeded", "failed", "canceled")


class ApiError(UserError):
    """The service refused the request (4xx), or kept failing (5xx) after all retries."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(f"{message} (HTTP {status}, {code})")
        self.status = status
        self.code = code
        self.message = message


class ServiceUnreachable(UserError):
    """No answer from the service (connection refused, timeouts) after all retries."""

    code = "unreachable"


class WebhookError(UserError):
    """A webhook delivery whose signature or timestamp does not check out."""

    code = "bad_webhook"


class ClientError(UserError):
    """A call that cannot be made as asked (bad URL, transcripts not matching the files, unwritable download)."""

    code = "bad_request"


# --- typed results -------------------------------------------------------------------------------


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


# --- the client ----------------------------------------------------------------------------------


class Client:
    """Talks to one service. ``retries`` more attempts are made after a connection error or a
    5xx, waiting ``backoff * 2**n`` seconds (with jitter) before attempt ``n + 1``."""

    def __init__(self, url: str, api_key: str | None = None, *, timeout: float = 60.0, retries: int = 5,
                 backoff: float = 0.5) -> None:
        if not url.startswith(("http://", "https://")):
            raise ClientError(f"{url!r} is not a service URL; give it as http://HOST:PORT (or https://...)")
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.url = url.rstrip("/")
        self.retries = retries
        self.backoff = backoff
        self._http = httpx.Client(base_url=self.url, headers=headers,
                                  timeout=httpx.Timeout(timeout, read=timeout + _LONG_POLL_SECONDS))
        self.subjects = Subjects(self)
        self.jobs = Jobs(self)
        self.batches = Batches(self)

    def close(self) -> None:
        """Close the connection pool (``with Client(...) as client`` does it for you)."""
        self._http.close()

    def __enter__(self) -> Client:
        """The client itself; leaving the block closes it."""
        return self

    def __exit__(self, *_exc: object) -> None:
        """Close the connection pool."""
        self.close()

    def webhook_secret(self) -> str:
        """The secret your webhooks are signed with (for :func:`verify_webhook`)."""
        return self.request("GET", "/v1/webhook-secret").json()["secret"]

    def ready(self) -> dict[str, Any]:
        """``GET /readyz``: ``{"status": "ready", "queue_depth": ..., "workers": ...}`` once the service can take jobs."""
        return self.request("GET", "/readyz").json()

    def request(self, method: str, path: str, *, params: Mapping[str, Any] | None = None,
                data: Mapping[str, Any] | None = None, upload: Sequence[tuple[str, PathLike]] = (),
                headers: Mapping[str, str] | None = None) -> httpx.Response:
        """One API call with retries; ``upload`` lists ``(field, path)`` files, re-opened (and
        streamed from disk) on every attempt. Raises :class:`ApiError` for an error answer."""
        for attempt in range(self.retries + 1):
            try:
                with ExitStack() as opened:
                    multipart = [(name, (Path(p).name, opened.enter_context(open(p, "rb")), "application/octet-stream"))
                                 for name, p in upload] or None
                    response = self._http.request(method, path, params=params, data=data, files=multipart,
                                                  headers=headers)
                if response.status_code not in _RETRY_STATUS or attempt == self.retries:
                    break
            except httpx.TransportError as error:
                if attempt == self.retries:
                    raise ServiceUnreachable(f"cannot reach {self.url} ({type(error).__name__}: {error}) after "
                                             f"{self.retries + 1} attempts; is the service running?") from None
            self._sleep(attempt)
        if response.is_error:
            raise _api_error(response)
        return response

    def _sleep(self, attempt: int) -> None:
        """Back off before the next attempt; the jitter keeps many clients from retrying in step."""
        time.sleep(self.backoff * 2 ** attempt * random.uniform(0.5, 1.5))

    def download(self, path: str, destination: PathLike) -> Path:
        """Stream a file to ``destination`` (written to ``.part`` then renamed); an interrupted
        transfer resumes with an HTTP Range request instead of starting over."""
        destination = Path(destination)
        partial = destination.with_name(destination.name + ".part")
        try:
            destination.parent.mkdir(parents=True, exist_ok=True)
            partial.unlink(missing_ok=True)
            return self._download(path, destination, partial)
        except OSError as error:
            raise ClientError(f"{destination}: cannot be written ({error.strerror or error}); "
                              "choose another place or free some space") from None
        finally:  # a failed transfer leaves no .part file behind (a finished one was renamed)
            with suppress(OSError):
                partial.unlink(missing_ok=True)

    def _download(self, path: str, destination: Path, partial: Path) -> Path:
        """The transfer of :meth:`download`, resuming into ``partial`` while the ETag is unchanged."""
        etag: str | None = None
        for attempt in range(self.retries + 1):
            have = partial.stat().st_size if partial.exists() else 0
            headers = {"Range": f"bytes={have}-", "If-Range": etag} if have and etag else {}
            try:
                with self._http.stream("GET", path, headers=headers) as response:
                    if response.status_code in _RETRY_STATUS and attempt < self.retries:
                        self._sleep(attempt)
                        continue
                    if response.is_error:
                        response.read()
                        raise _api_error(response)
                    etag = response.headers.get("etag")
                    with partial.open("ab" if response.status_code == 206 else "wb") as out:
                        for chunk in response.iter_bytes(1 << 20):
                            out.write(chunk)
                os.replace(partial, destination)
                return destination
            except httpx.TransportError as error:
                if attempt == self.retries:
                    raise ServiceUnreachable(f"download of {path} failed ({error}); try again") from None
                self._sleep(attempt)
        raise ServiceUnreachable(f"download of {path} kept failing with server errors; try again later")


def _api_error(response: httpx.Response) -> ApiError:
    """The :class:`ApiError` of an error answer (the service's JSON body, or whatever a proxy sent)."""
    try:
        error = response.json()["error"]
        return ApiError(response.status_code, error["code"], error["message"])
    except (ValueError, KeyError, TypeError):
        return ApiError(response.status_code, "http_error", response.text[:200] or response.reason_phrase)


def _transcript_text(transcript: Transcript) -> str:
    """The text of a transcript given as text, as a :class:`~pathlib.Path` to a file, or None."""
    if transcript is None:
        return ""
    if isinstance(transcript, Path):
        try:
            return transcript.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ClientError(f"{transcript}: no such transcript file; check the path") from None
        except UnicodeDecodeError:
            raise ClientError(f"{transcript}: not UTF-8 text; save the transcript as plain UTF-8 text") from None
    return transcript


def _transcript_texts(transcripts: Sequence[Transcript], files: Sequence[PathLike], what: str) -> list[str]:
    """One transcript text per file, in order ('' where a file has none); the counts must match,
    or transcripts would be paired with the wrong files."""
    if len(transcripts) != len(files):
        raise ClientError(f"{len(transcripts)} transcripts for {len(files)} {what}; give one per file, in order")
    return [_transcript_text(t) for t in transcripts]


def _option_fields(options: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, PathLike]]]:
    """Dub options as form fields; ``background`` and ``alignment`` are files, ``debug`` a list of names."""
    fields: dict[str, Any] = {}
    upload: list[tuple[str, PathLike]] = []
    for name, value in options.items():
        if value is None:
            continue
        if name in ("background", "alignment"):
            upload.append((name, value))
        elif name == "debug":
            fields["debug"] = ",".join([value] if isinstance(value, str) else list(value))
        else:
            fields[name] = str(value)
    return fields, upload


def _idempotency(key: str | None) -> dict[str, str]:
    """The Idempotency-Key header: the caller's key, or a fresh one so that retries of this call are safe."""
    return {"Idempotency-Key": key or uuid.uuid4().hex}


class _Resource:
    """What the resource groups (``client.subjects``, ``.jobs``, ``.batches``) share."""

    def __init__(self, client: Client) -> None:
        self._client = client

    def _wait_job(self, job_id: str, *, progress: bool, timeout: float | None) -> Job:
        """Long-poll a job until it ends, drawing a tqdm bar on a terminal if asked."""
        deadline = None if timeout is None else time.monotonic() + timeout
        bar = _progress_bar(job_id) if progress else None
        try:
            while True:
                wait = _LONG_POLL_SECONDS if deadline is None else max(0.0, min(_LONG_POLL_SECONDS,
                                                                                 deadline - time.monotonic()))
                job = Job.from_json(self._client.request("GET", f"/v1/jobs/{job_id}", params={"wait": wait}).json())
                if bar is not None:
                    bar.set_description_str(f"{job_id[:12]} {job.stage or job.state}")
                    bar.update(int(job.progress * 1000) - bar.n)
                if job.done:
                    return job
                if deadline is not None and time.monotonic() >= deadline:
                    raise TimeoutError(f"job {job_id} is still {job.state} after {timeout:g} s")
        finally:
            if bar is not None:
                bar.close()


def _progress_bar(job_id: str) -> Any:
    """A tqdm bar on stderr, or None when stderr is not a terminal (logs stay clean) or tqdm is missing."""
    if not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=1000, desc=job_id[:12], file=sys.stderr, bar_format="{desc:<32} {percentage:3.0f}%|{bar}| {elapsed}")


class Subjects(_Resource):
    """``client.subjects``: footage of a person, analysed once, used by many dubs."""

    def create(self, videos: Sequence[PathLike], transcripts: Sequence[Transcript] | None = None, *,
               alignments: Sequence[PathLike] | None = None, name: str | None = None, webhook_url: str | None = None,
               idempotency_key: str | None = None) -> Subject:
        """Upload footage of one person (one or more videos, each optionally with its transcript,
        or with its phone alignment file, ``.TextGrid``/``.json``, one per video, used instead of
        aligning) and start its analysis."""
        data: dict[str, Any] = {"name": name or "", "webhook_url": webhook_url or ""}
        if transcripts is not None:
            data["transcript"] = _transcript_texts(transcripts, videos, "videos")
        if alignments is not None and len(alignments) != len(videos):
            raise ClientError(f"{len(alignments)} alignments for {len(videos)} videos; give one per video, in order")
        upload = [("video", v) for v in videos] + [("alignment", a) for a in alignments or ()]
        response = self._client.request("POST", "/v1/subjects", data=data, upload=upload,
                                        headers=_idempotency(idempotency_key))
        return Subject.from_json(response.json())

    def get(self, subject_id: str) -> Subject:
        """One of your subjects, with its state and coverage report."""
        return Subject.from_json(self._client.request("GET", f"/v1/subjects/{subject_id}").json())

    def list(self, *, limit: int = 20, cursor: str | None = None) -> Page[Subject]:
        """Your subjects, newest first; pass ``next_cursor`` of a page as ``cursor`` for the next."""
        params = {"limit": limit} | ({"cursor": cursor} if cursor else {})
        data = self._client.request("GET", "/v1/subjects", params=params).json()
        return Page([Subject.from_json(s) for s in data["items"]], data.get("next_cursor"))

    def delete(self, subject_id: str) -> None:
        """Delete a subject and its footage (refused while jobs of it are queued or running)."""
        self._client.request("DELETE", f"/v1/subjects/{subject_id}")

    def wait(self, subject_id: str, *, progress: bool = False, timeout: float | None = None) -> Subject:
        """Wait until the subject's analysis has ended; check ``.ready`` / ``.job.error``."""
        subject = self.get(subject_id)
        self._wait_job(subject.job.id, progress=progress, timeout=timeout)
        return self.get(subject_id)


class Jobs(_Resource):
    """``client.jobs``: dub jobs (and the analysis jobs of subjects)."""

    def create(self, subject_id: str, audio: PathLike, transcript: Transcript = None, *,
               idempotency_key: str | None = None, **options: Any) -> Job:
        """Dub ``audio`` with a subject. Options: ``alpha`` (0..1), ``background`` (a video
        path), ``alignment`` (a ``.TextGrid``/``.json`` phone alignment of the audio, used instead
        of aligning it; not with a transcript), ``debug`` (names of debug outputs), ``webhook_url``."""
        fields, upload = _option_fields(options)
        data = {"subject_id": subject_id, "transcript": _transcript_text(transcript), **fields}
        response = self._client.request("POST", "/v1/jobs", data=data, upload=[("audio", audio), *upload],
                                        headers=_idempotency(idempotency_key))
        return Job.from_json(response.json())

    def get(self, job_id: str) -> Job:
        """One of your jobs, as it is now."""
        return Job.from_json(self._client.request("GET", f"/v1/jobs/{job_id}").json())

    def list(self, *, state: str | Sequence[str] | None = None, kind: str | None = None,
             subject_id: str | None = None, batch_id: str | None = None, limit: int = 20,
             cursor: str | None = None) -> Page[Job]:
        """Your jobs, newest first, filtered; pass ``next_cursor`` of a page as ``cursor`` for the next."""
        params = {"state": state if isinstance(state, str) or state is None else ",".join(state), "kind": kind,
                  "subject_id": subject_id, "batch_id": batch_id, "limit": limit, "cursor": cursor}
        data = self._client.request("GET", "/v1/jobs", params={k: v for k, v in params.items() if v}).json()
        return Page([Job.from_json(j) for j in data["items"]], data.get("next_cursor"))

    def iterate(self, **filters: Any) -> Iterator[Job]:
        """Every job matching the filters of :meth:`list`, following the pages."""
        cursor = None
        while True:
            page = self.list(cursor=cursor, **filters)
            yield from page.items
            if page.next_cursor is None:
                return
            cursor = page.next_cursor

    def wait(self, job_id: str, *, progress: bool = False, timeout: float | None = None) -> Job:
        """Wait until the job ends (long polling); check ``.state`` and ``.error``."""
        return self._wait_job(job_id, progress=progress, timeout=timeout)

    def cancel(self, job_id: str) -> Job:
        """Cancel a job: a queued one is dropped, a running one stops at its next stage boundary."""
        return Job.from_json(self._client.request("POST", f"/v1/jobs/{job_id}/cancel").json())

    def download(self, job_id: str, path: PathLike) -> Path:
        """Save the dubbed mp4 of a succeeded job."""
        return self._client.download(f"/v1/jobs/{job_id}/result", path)

    def artifact(self, job_id: str, name: str, path: PathLike) -> Path:
        """Save a by-product such as ``alignment.TextGrid`` or ``selection.json``."""
        return self._client.download(f"/v1/jobs/{job_id}/artifacts/{name}", path)


class Batches(_Resource):
    """``client.batches``: many dub jobs of one subject in one request."""

    def create(self, subject_id: str, audios: Sequence[PathLike], transcripts: Sequence[Transcript] | None = None,
               *, idempotency_key: str | None = None, **options: Any) -> Batch:
        """Dub many audio files with one subject, one job each, sharing the options of
        :meth:`Jobs.create`."""
        fields, upload = _option_fields(options)
        data: dict[str, Any] = {"subject_id": subject_id, **fields}
        if transcripts is not None:
            data["transcript"] = _transcript_texts(transcripts, audios, "audio files")
        response = self._client.request("POST", "/v1/batches", data=data,
                                        upload=[*(("audio", a) for a in audios), *upload],
                                        headers=_idempotency(idempotency_key))
        return Batch.from_json(response.json())

    def get(self, batch_id: str) -> Batch:
        """One of your batches with its jobs."""
        return Batch.from_json(self._client.request("GET", f"/v1/batches/{batch_id}").json())

    def wait(self, batch_id: str, *, progress: bool = False, timeout: float | None = None) -> Batch:
        """Wait until every job of the batch has ended (``timeout`` seconds for all of them)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        for job in self.get(batch_id).jobs:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            self._wait_job(job.id, progress=progress, timeout=left)
        return self.get(batch_id)


# --- webhooks ------------------------------------------------------------------------------------


def sign_webhook(secret: str, body: bytes, timestamp: int) -> str:
    """The ``Rewrite-Signature`` header value: ``t=<timestamp>,v1=<HMAC-SHA256 of "t.body">``."""
    digest = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256).hexdigest()
    return f"t={timestamp},v1={digest}"


def verify_webhook(secret: str, body: bytes, signature: str, *, tolerance: float = 300.0,
                   now: float | None = None) -> dict[str, Any]:
    """Check a webhook delivery and return its JSON payload.

    ``signature`` is the ``Rewrite-Signature`` header; a delivery older (or newer) than
    ``tolerance`` seconds is refused, so a captured request cannot be replayed later.
    """
    parts = dict(item.split("=", 1) for item in signature.split(",") if "=" in item)
    try:
        timestamp = int(parts["t"])
    except (KeyError, ValueError):
        raise WebhookError("the Rewrite-Signature header has no timestamp") from None
    if abs((time.time() if now is None else now) - timestamp) > tolerance:
        raise WebhookError(f"the webhook timestamp is more than {tolerance:g} s off; refusing a replay")
    if not hmac.compare_digest(sign_webhook(secret, body, timestamp), f"t={timestamp},v1={parts.get('v1', '')}"):
        raise WebhookError("the webhook signature does not match; check the secret (GET /v1/webhook-secret)")
    return json.loads(body)
