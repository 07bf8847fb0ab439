"""The HTTP service end to end: a real `rewrite serve` (and `rewrite worker`) in subprocesses
running the real pipeline on the bundled GRID sample, against the embedded default (SQLite +
SqliteHuey) and against Redis + PostgreSQL. One subject is built per backend and reused.

The reliability cases of issue 7: a worker killed with SIGKILL mid-job, an API restart, many
jobs from many threads, bad input of every kind, isolation between API keys.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa

from app.store import jobs as jobs_table
from rewrite.client import ApiError, Client, verify_webhook
from rewrite.media import probe
from test_service_harness import (HELD_OUT, KEY_A, KEY_B, REWRITE, SAMPLE, SUBJECT_CLIPS, FlakyProxy, Service,
                                  running_service, transcript, video, write_wav)

HTTP = httpx.Client(timeout=60)  # raw calls: generous, the machine is shared
LOAD_JOBS = int(os.environ.get("REWRITE_TEST_LOAD_JOBS", "20"))  # bench/service.py runs 200
LOAD_THREADS = 20


@dataclass
class Env:
    service: Service
    a: Client  # two API keys: a owns everything below, b must see none of it
    b: Client
    subject_id: str
    tmp: Path


@pytest.fixture(scope="module", params=["embedded", "redis+postgres"])
def env(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Env]:
    root = tmp_path_factory.mktemp(request.param.replace("+", "_"))
    with running_service(request.param, root) as service:
        a, b = Client(service.url, KEY_A), Client(service.url, KEY_B)
        # Start the (only) subject build now; the tests that do not need it run meanwhile.
        subject = a.subjects.create([video(c) for c in SUBJECT_CLIPS], [transcript(c) for c in SUBJECT_CLIPS],
                                    name="grid s1")
        try:
            yield Env(service, a, b, subject.id, root)
        finally:
            a.close()
            b.close()


@pytest.fixture(scope="module")
def subject(env: Env) -> str:
    """The id of the module's subject once built; here in place of conftest's ``subject`` (the
    loaded sample subject), which no service test uses."""
    built = env.a.subjects.wait(env.subject_id, timeout=300)
    assert built.ready, f"{built.job.error}\n{env.service.log_tail()}"
    return built.id


def _no_leftovers(service: Service) -> tuple[int, list[str]]:
    """What a rejected request must not change: stored jobs and the data dir's contents."""
    uploads = service.data_dir / "uploads"
    assert not any(uploads.iterdir()), f"upload leftovers: {list(uploads.iterdir())}"
    jobs_dir = service.data_dir / "jobs"
    with service.store().read() as conn:
        count = conn.execute(sa.select(sa.func.count()).select_from(jobs_table)).scalar_one()
    return count, sorted(p.name for p in jobs_dir.iterdir()) if jobs_dir.exists() else []


# --- operations, auth, bad input (no built subject needed) ---------------------------------------


def test_health_readiness_metrics_and_openapi(env: Env) -> None:
    url = env.service.url
    assert HTTP.get(f"{url}/healthz").json() == {"status": "ok"}
    # whatever ran before: a worker killed with SIGKILL still counts until it has been silent for
    # the worker timeout (10 s), so wait for the count to come down to the two that run
    deadline = time.monotonic() + 60
    while (ready := HTTP.get(f"{url}/readyz").json()).get("workers") != 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ready["status"] == "ready" and ready["workers"] == 2
    metrics = HTTP.get(f"{url}/metrics").text
    for name in ("rewrite_queue_depth", "rewrite_jobs{", "rewrite_job_duration_seconds_bucket",
                 "rewrite_http_request_duration_seconds_bucket", "rewrite_workers 2.0"):
        assert name in metrics, name
    schema = HTTP.get(f"{url}/openapi.json").json()
    for path in ("/v1/subjects", "/v1/subjects/{subject_id}", "/v1/jobs", "/v1/jobs/{job_id}",
                 "/v1/jobs/{job_id}/cancel", "/v1/jobs/{job_id}/result", "/v1/jobs/{job_id}/artifacts/{name}",
                 "/v1/batches", "/v1/batches/{batch_id}"):
        assert path in schema["paths"], path
    upload = schema["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert {"subject_id", "audio", "transcript", "alpha", "debug", "webhook_url"} <= set(upload["properties"])


def test_api_keys_are_required_and_isolate_owners(env: Env) -> None:
    url = env.service.url
    for headers in ({}, {"Authorization": "Bearer nope"}, {"Authorization": f"Basic {KEY_A}"}):
        answer = HTTP.get(f"{url}/v1/jobs", headers=headers)
        assert answer.status_code == 401 and answer.json()["error"]["code"] == "unauthorized"
        assert answer.headers["www-authenticate"] == "Bearer"
    mine = env.a.subjects.get(env.subject_id)
    assert env.subject_id in {s.id for s in env.a.subjects.list().items}  # and any that other tests made
    assert env.b.subjects.list().items == [] and env.b.jobs.list().items == []
    for call in (lambda: env.b.subjects.get(env.subject_id), lambda: env.b.jobs.get(mine.job.id),
                 lambda: env.b.jobs.cancel(mine.job.id), lambda: env.b.subjects.delete(env.subject_id),
                 lambda: env.b.jobs.download(mine.job.id, env.tmp / "stolen.mp4"),
                 lambda: env.b.jobs.create(env.subject_id, video(HELD_OUT[0]))):
        with pytest.raises(ApiError) as refused:
            call()
        assert refused.value.status == 404 and refused.value.code == "not_found"
    assert env.a.webhook_secret() != env.b.webhook_secret()


def _post(url: str, path: str, files: list, data: dict | None = None) -> httpx.Response:
    return HTTP.post(f"{url}{path}", files=files, data=data or {}, headers={"Authorization": f"Bearer {KEY_A}"})


_SUBJECT = "<subject>"
"""Stands for the module's subject id in :data:`BAD_UPLOADS`' form fields."""

BAD_UPLOADS = [
    # expected status, expected code, path, files as (form field, filename, a :func:`bad_files` key), form fields
    pytest.param(415, "not_multipart", "/v1/jobs", None, None, id="json-body"),
    pytest.param(415, "not_media", "/v1/jobs", [("audio", "line.mp4", "text")], {"subject_id": _SUBJECT},
                 id="job-audio-is-text"),
    pytest.param(415, "not_media", "/v1/subjects", [("video", "take.mp4", "text")], None, id="subject-video-is-text"),
    pytest.param(422, "empty_media", "/v1/jobs", [("audio", "empty.wav", "empty")], {"subject_id": _SUBJECT},
                 id="job-audio-empty"),
    pytest.param(422, "corrupt_media", "/v1/subjects", [("video", "cut.mp4", "truncated")], None,
                 id="subject-video-truncated"),
    pytest.param(413, "file_too_large", "/v1/subjects", [("video", "huge.mp4", "oversized")], None,
                 id="subject-video-over-the-size-limit"),
    pytest.param(413, "too_long", "/v1/jobs", [("audio", "long.wav", "long_audio")], {"subject_id": _SUBJECT},
                 id="job-audio-over-the-length-limit"),
    pytest.param(404, "not_found", "/v1/jobs", [("audio", "a.mp4", "clip")], {"subject_id": "sub_0000"},
                 id="job-unknown-subject"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip")], None, id="job-without-subject"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip")], {"subject_id": _SUBJECT, "alpha": "2"},
                 id="job-alpha-out-of-range"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip")], {"subject_id": _SUBJECT, "alpha": "abc"},
                 id="job-alpha-not-a-number"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip")],
                 {"subject_id": _SUBJECT, "debug": "x-ray"}, id="job-unknown-debug-output"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip")],
                 {"subject_id": _SUBJECT, "webhook_url": "file:///etc/passwd"}, id="job-webhook-not-http"),
    pytest.param(422, "bad_field", "/v1/jobs", [("audio", "a.mp4", "clip")], {"subject_id": _SUBJECT, "rm": "-rf"},
                 id="job-unknown-field"),
    pytest.param(422, "bad_option", "/v1/jobs", [("audio", "a.mp4", "clip"), ("audio", "b.mp4", "clip")],
                 {"subject_id": _SUBJECT}, id="job-two-audio-files"),
    pytest.param(422, "bad_option", "/v1/subjects", [("video", "a.mp4", "clip")], {"transcript": ["one", "two"]},
                 id="subject-more-transcripts-than-videos"),
    pytest.param(422, "bad_option", "/v1/batches", [("background", "bg.mp4", "clip")], {"subject_id": _SUBJECT},
                 id="batch-background-without-lines"),
]


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """The uploads of :data:`BAD_UPLOADS`: a real clip, and what users send instead of one."""
    clip = video(HELD_OUT[0]).read_bytes()
    return {
        "clip": clip,
        "text": b"this is not a video\n" * 50,
        "empty": b"",
        "truncated": clip[: len(clip) // 2],
        "oversized": b"".join(video(c).read_bytes() for c in SUBJECT_CLIPS + HELD_OUT),  # > the 1 MB test limit
        "long_audio": write_wav(tmp_path_factory.mktemp("bad") / "long.wav", HELD_OUT).read_bytes(),  # 12 s > 10 s
    }


def _settled_leftovers(service: Service) -> tuple[int, list[str]]:
    """:func:`_no_leftovers` once the uploads of requests that ended have been removed (10 s at most)."""
    deadline = time.monotonic() + 10
    while any((service.data_dir / "uploads").iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _no_leftovers(service)


@pytest.mark.parametrize(("status", "code", "path", "files", "fields"), BAD_UPLOADS)
def test_bad_upload_gets_a_clear_4xx_and_leaves_nothing(env: Env, bad_files: dict[str, bytes], status: int, code: str,
                                                        path: str, files: list | None, fields: dict | None) -> None:
    url = env.service.url
    before = _no_leftovers(env.service)
    if files is None:
        answer = HTTP.post(f"{url}{path}", json={"subject_id": env.subject_id},
                           headers={"Authorization": f"Bearer {KEY_A}"})
    else:
        form = {name: env.subject_id if value == _SUBJECT else value for name, value in (fields or {}).items()}
        answer = _post(url, path, [(field, (filename, bad_files[key])) for field, filename, key in files], form)
    assert (answer.status_code, answer.json()["error"]["code"]) == (status, code), (path, fields, answer.text)
    message = answer.json()["error"]["message"]
    assert len(message) > 20 and str(env.service.data_dir) not in message, message
    assert _settled_leftovers(env.service) == before


def test_bodies_cut_short_get_a_400_and_leave_nothing(env: Env) -> None:
    """A body first complete but without its closing boundary, then a client that disconnects
    half-way through its upload."""
    clip = video(HELD_OUT[0]).read_bytes()
    before = _no_leftovers(env.service)
    head = (b'--XyZ\r\nContent-Disposition: form-data; name="audio"; filename="a.mp4"\r\n\r\n' + clip)
    answer = HTTP.post(f"{env.service.url}/v1/jobs", content=head, headers={
        "Authorization": f"Bearer {KEY_A}", "Content-Type": "multipart/form-data; boundary=XyZ"})
    assert (answer.status_code, answer.json()["error"]["code"]) == (400, "bad_body")
    with socket.create_connection(("127.0.0.1", env.service.port)) as raw:
        raw.sendall(f"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {KEY_A}\r\n"
                    f"Content-Type: multipart/form-data; boundary=XyZ\r\nContent-Length: {2 * len(head)}\r\n\r\n"
                    .encode() + head)
        time.sleep(0.5)
    assert _settled_leftovers(env.service) == before


@pytest.mark.parametrize("query", ["/v1/jobs/job_x?wait=abc", "/v1/jobs/job_x?wait=-1", "/v1/jobs?state=done",
                                   "/v1/jobs?limit=1000", "/v1/jobs?cursor=garbage", "/v1/jobs?kind=other"])
def test_bad_query_parameters_are_422(env: Env, query: str) -> None:
    answer = HTTP.get(f"{env.service.url}{query}", headers={"Authorization": f"Bearer {KEY_A}"})
    assert answer.status_code == 422, answer.text


def test_client_filenames_are_never_paths(env: Env) -> None:
    """A path-traversal filename is stored under a server-chosen name; only its last component
    is kept, for display."""
    outside = env.service.data_dir.parent / "escaped.mp4"
    answer = _post(env.service.url, "/v1/jobs", [("audio", ("../../escaped.mp4", video(HELD_OUT[1]).read_bytes()))],
                   {"subject_id": env.subject_id})
    assert answer.status_code == 202, answer.text
    job = answer.json()
    assert job["inputs"]["audio"]["filename"] == "escaped.mp4"
    assert not outside.exists()
    stored = sorted(p.name for p in (env.service.data_dir / "jobs" / job["id"] / "input").iterdir())
    assert stored == ["audio.mp4", "transcript.txt"] or stored == ["audio.mp4"]
    env.a.jobs.cancel(job["id"])


# --- the pipeline through the service -------------------------------------------------------------


class _Receiver(BaseHTTPRequestHandler):
    """A webhook receiver that refuses its first delivery (500), to exercise the retry."""

    deliveries: list[tuple[dict[str, str], bytes]] = []

    def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
        body = self.rfile.read(int(self.headers["Content-Length"]))
        type(self).deliveries.append((dict(self.headers), body))
        self.send_response(500 if len(type(self).deliveries) == 1 else 204)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def test_subject_analysis_and_coverage_report(env: Env, subject: str) -> None:
    built = env.a.subjects.get(subject)
    assert [v["filename"] for v in built.videos] == [f"{c}.mp4" for c in SUBJECT_CLIPS]
    assert all(v["transcript"] and v["width"] == 360 and v["height"] == 288 and v["fps"] == 25.0
               and abs(v["duration"] - 3.0) < 0.05 for v in built.videos)
    assert built.job.kind == "subject" and set(built.job.stage_seconds) == {"segment", "track", "index"}
    coverage = built.coverage
    assert coverage["videos"] == len(SUBJECT_CLIPS) and coverage["usable_clips"] > 20
    assert 0 < sum(coverage["phonemes"].values()) <= coverage["usable_clips"]
    report = env.a.jobs.artifact(built.job.id, "report.json", env.tmp / "report.json").read_text()
    assert json.loads(report) == coverage and str(env.service.data_dir) not in report
    assert env.a.subjects.list().items[0].coverage is None  # lists stay small


def test_dub_result_range_artifacts_and_signed_webhook(env: Env, subject: str) -> None:
    _Receiver.deliveries = []
    receiver = ThreadingHTTPServer(("127.0.0.1", 0), _Receiver)
    threading.Thread(target=receiver.serve_forever, daemon=True).start()
    try:
        clip = HELD_OUT[0]
        job = env.a.jobs.create(subject, video(clip), transcript(clip), debug=["contact_sheet"],
                                webhook_url=f"http://127.0.0.1:{receiver.server_port}/hook")
        assert job.state == "queued" and job.kind == "dub"
        job = env.a.jobs.wait(job.id, timeout=120)
        assert job.state == "succeeded", job.error
        assert set(job.stage_seconds) >= {"segment", "select", "render"} and job.progress == 1.0
        assert job.started_at is not None and job.finished_at >= job.started_at
        result = env.a.jobs.download(job.id, env.tmp / "dub.mp4")
        info = probe(result)
        assert info.video is not None and info.audio and abs(info.duration - 3.0) < 0.1
        first = HTTP.get(f"{env.service.url}/v1/jobs/{job.id}/result", headers={
            "Authorization": f"Bearer {KEY_A}", "Range": "bytes=100-299"})
        assert first.status_code == 206 and first.content == result.read_bytes()[100:300]
        assert first.headers["content-range"] == f"bytes 100-299/{result.stat().st_size}"
        assert set(job.artifacts) == {"alignment.TextGrid", "selection.json", "contact_sheet.png"}
        grid = env.a.jobs.artifact(job.id, "alignment.TextGrid", env.tmp / "dub.TextGrid").read_text()
        assert "ooTextFile" in grid and '"phones"' in grid
        selection = env.a.jobs.artifact(job.id, "selection.json", env.tmp / "sel.json").read_text()
        assert str(env.service.data_dir) not in selection
        report = json.loads(selection)
        assert report["triphones"] == len(report["selection"]) > 5
        sheet = env.a.jobs.artifact(job.id, "contact_sheet.png", env.tmp / "sheet.png").read_bytes()
        assert sheet.startswith(b"\x89PNG")
        deadline = time.monotonic() + 20
        while env.a.jobs.get(job.id).webhook["state"] == "pending" and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        receiver.shutdown()
    hook = env.a.jobs.get(job.id).webhook
    assert hook["state"] == "delivered" and hook["attempts"] == 2, hook
    (headers1, body1), (headers2, body2) = _Receiver.deliveries
    assert headers1["Rewrite-Delivery"] == headers2["Rewrite-Delivery"] == f"{job.id}.succeeded"
    payload = verify_webhook(env.a.webhook_secret(), body2, headers2["Rewrite-Signature"])
    assert payload["event"] == "job.succeeded" and payload["job"]["id"] == job.id
    with pytest.raises(Exception, match="signature"):
        verify_webhook(env.b.webhook_secret(), body2, headers2["Rewrite-Signature"])


def test_idempotency_key(env: Env, subject: str) -> None:
    clip = HELD_OUT[1]
    first = env.a.jobs.create(subject, video(clip), transcript(clip), idempotency_key="line-7")
    again = env.a.jobs.create(subject, video(clip), transcript(clip), idempotency_key="line-7")
    assert again.id == first.id
    with pytest.raises(ApiError) as conflict:
        env.a.jobs.create(subject, video(clip), "a different line", idempotency_key="line-7")
    assert conflict.value.status == 409 and conflict.value.code == "idempotency_conflict"
    assert env.a.jobs.wait(first.id, timeout=120).state == "succeeded"


def test_long_poll_cancel_and_delete(env: Env, subject: str) -> None:
    """A dub waiting for its subject stays queued (long poll returns after the wait), is dropped
    by cancel; a running analysis stops at its next stage; a canceled subject takes no jobs."""
    # 36 s of footage: an analysis long enough to be caught waiting and running (with warmed-up
    # workers 12 s were sometimes analysed before the cancel reached the last stage boundary)
    clips = [row.split("\t")[0] for row in (SAMPLE / "manifest.tsv").read_text().splitlines()[1:]
             if row.split("\t")[1] == "subject"][:12]
    other = env.a.subjects.create([video(c) for c in clips], name="to cancel")
    waiting = env.a.jobs.create(other.id, video(HELD_OUT[2]))
    assert waiting.state == "queued" and waiting.stage == "waiting_for_subject"
    start = time.monotonic()
    polled = env.a.request("GET", f"/v1/jobs/{waiting.id}", params={"wait": 1.0}).json()
    assert polled["state"] == "queued" and 0.9 <= time.monotonic() - start < 5
    assert env.a.jobs.cancel(waiting.id).state == "canceled"
    deadline = time.monotonic() + 60
    while (analysis := env.a.jobs.get(other.job.id)).state == "queued" and time.monotonic() < deadline:
        time.sleep(0.05)
    assert analysis.state == "running"
    env.a.jobs.cancel(analysis.id)
    ended = env.a.jobs.wait(analysis.id, timeout=60)
    assert ended.state == "canceled"
    assert env.a.subjects.get(other.id).state == "canceled"
    with pytest.raises(ApiError) as refused:
        env.a.jobs.create(other.id, video(HELD_OUT[2]))
    assert refused.value.status == 409 and refused.value.code == "subject_failed"
    env.a.subjects.delete(other.id)
    with pytest.raises(ApiError) as gone:
        env.a.subjects.get(other.id)
    assert gone.value.status == 404
    assert not (env.service.data_dir / "jobs" / other.job.id).exists()
    # A long poll on a finished job returns at once (the canceled dub stays, its subject is gone).
    start = time.monotonic()
    assert env.a.request("GET", f"/v1/jobs/{waiting.id}", params={"wait": 10}).json()["state"] == "canceled"
    assert time.monotonic() - start < 1.0


def test_batch_filters_and_pagination(env: Env, subject: str) -> None:
    clips = HELD_OUT[:3]
    batch = env.a.batches.create(subject, [video(c) for c in clips], [transcript(c) for c in clips], alpha=0.5)
    assert len(batch.jobs) == 3 and all(job.batch_id == batch.id for job in batch.jobs)
    batch = env.a.batches.wait(batch.id, timeout=180)
    assert batch.state == "succeeded" and batch.counts == {"succeeded": 3}
    assert all(job.options == {"alpha": 0.5} for job in batch.jobs)
    page = env.a.jobs.list(batch_id=batch.id, limit=2)
    assert len(page.items) == 2 and page.next_cursor
    rest = env.a.jobs.list(batch_id=batch.id, limit=2, cursor=page.next_cursor)
    assert len(rest.items) == 1 and rest.next_cursor is None
    assert {j.id for j in page.items + rest.items} == {j.id for j in batch.jobs}
    kinds = {j.kind for j in env.a.jobs.iterate(kind="subject")}
    assert kinds == {"subject"}
    states = {j.state for j in env.a.jobs.iterate(state=["succeeded", "canceled"])}
    assert states <= {"succeeded", "canceled"} and "succeeded" in states


def test_client_retries_are_safe_with_idempotency_keys(env: Env, subject: str) -> None:
    """The answer to a create is lost after the server acted on it, then a gateway answers 502:
    the client retries both, and the retried create returns the job the first attempt made."""
    before = {job.id for job in env.a.jobs.iterate(subject_id=subject)}
    proxy = FlakyProxy(env.service.port, ["drop", "502"])
    try:
        with Client(proxy.url, KEY_A, backoff=0.05) as client:
            job = client.jobs.create(subject, video(HELD_OUT[3]), transcript(HELD_OUT[3]))
            assert client.jobs.get(job.id).id == job.id
    finally:
        proxy.close()
    after = {job.id for job in env.a.jobs.iterate(subject_id=subject)}
    assert after - before == {job.id}
    assert env.a.jobs.wait(job.id, timeout=120).state == "succeeded"


def _remote(env: Env, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([REWRITE, "remote", "--url", env.service.url, "--api-key", KEY_A, *args],
                          capture_output=True, text=True, timeout=180)


def test_remote_cli(env: Env, subject: str) -> None:
    out = env.tmp / "remote.mp4"
    clip = HELD_OUT[2]
    done = _remote(env, "dub", subject, str(video(clip)), "--transcript", str(transcript(clip)), "-o", str(out))
    assert done.returncode == 0, done.stderr
    job = json.loads(done.stdout)
    assert job["state"] == "succeeded" and probe(out).video is not None
    listed = _remote(env, "job", "list", "--limit", "1")
    assert json.loads(listed.stdout)["items"][0]["id"] == job["id"]
    refused = _remote(env, "dub", "sub_unknown", str(video(clip)))
    assert refused.returncode == 2
    assert refused.stderr.startswith("rewrite: error: no subject 'sub_unknown'") and len(refused.stderr.splitlines()) == 1
    keyless = subprocess.run([REWRITE, "remote", "--url", env.service.url, "subject", "list"], capture_output=True,
                             text=True, timeout=60, env={k: v for k, v in os.environ.items() if k != "REWRITE_API_KEY"})
    assert keyless.returncode == 2 and "--api-key KEY or set REWRITE_API_KEY" in keyless.stderr


def _only_output(service: Service, job_id: str) -> list[str]:
    return sorted(p.name for p in (service.data_dir / "jobs" / job_id).iterdir() if p.name != "input")


def test_worker_killed_mid_job_completes_once(env: Env, subject: str) -> None:
    audio = write_wav(env.tmp / "nine-seconds.wav", HELD_OUT[:3])
    job = env.a.jobs.create(subject, audio, " ".join(transcript(c).read_text().strip() for c in HELD_OUT[:3]))
    store = env.service.store()
    deadline = time.monotonic() + 60
    while (row := store.get_job(None, job.id)).state != "running" or row.stage is None:
        assert time.monotonic() < deadline, "the job never started"
        time.sleep(0.02)
    victim = int(row.worker.split(":")[1])
    assert victim in env.service.worker_pids()
    env.service.signal_worker(victim, signal.SIGKILL)
    if env.service.backend.split:
        env.service.start_worker()  # "after a restart"; embedded workers are restarted by `rewrite serve`
    done = env.a.jobs.wait(job.id, timeout=180)
    assert done.state == "succeeded", done.error
    assert done.attempts == 2
    assert _only_output(env.service, job.id) == ["out-2"]
    info = probe(env.a.jobs.download(job.id, env.tmp / "recovered.mp4"))
    assert abs(info.duration - 9.0) < 0.1
    env.service.wait_ready()


def test_sigterm_hands_the_running_job_back(env: Env, subject: str) -> None:
    clip = HELD_OUT[1]
    job = env.a.jobs.create(subject, video(clip), transcript(clip))
    store = env.service.store()
    deadline = time.monotonic() + 60
    while (row := store.get_job(None, job.id)).state != "running":
        assert time.monotonic() < deadline, "the job never started"
        time.sleep(0.02)
    worker = int(row.worker.split(":")[1])
    env.service.signal_worker(worker, signal.SIGTERM)
    assert f"job {job.id} handed back to the queue" in env.service.log_tail(200)
    if env.service.backend.split:
        env.service.start_worker()  # embedded: `rewrite serve` starts a new one
    done = env.a.jobs.wait(job.id, timeout=120)
    # a second attempt finished it; under heavy load (3 s test leases) a lease may also expire
    # once more and give a third: either way exactly one result, the last run's
    assert done.state == "succeeded" and done.attempts >= 2
    assert _only_output(env.service, job.id) == [f"out-{done.attempts}"]
    env.service.wait_ready()  # the replacement worker has checked in, for the tests after this one


def test_many_jobs_from_many_threads(env: Env, subject: str) -> None:
    """LOAD_JOBS dubs submitted from LOAD_THREADS threads, two workers: all complete, each ran
    exactly once; the status-call latency under that load is printed (docs/BENCHMARKS.md has
    the 200-job figure from bench/service.py)."""
    latencies: list[float] = []
    lock = threading.Lock()

    def submit_and_follow(i: int) -> str:
        clip = HELD_OUT[i % 2]
        with Client(env.service.url, KEY_A) as client:
            job = client.jobs.create(subject, video(clip), transcript(clip), idempotency_key=f"load-{i}")
            while True:
                start = time.perf_counter()
                state = client.jobs.get(job.id).state
                with lock:
                    latencies.append(time.perf_counter() - start)
                if state in ("succeeded", "failed", "canceled"):
                    return job.id
                time.sleep(0.25)

    start = time.monotonic()
    with ThreadPoolExecutor(LOAD_THREADS) as pool:
        ids = list(pool.map(submit_and_follow, range(LOAD_JOBS)))
    elapsed = time.monotonic() - start
    assert len(set(ids)) == LOAD_JOBS
    rows = env.service.store().jobs_by_id(ids)
    assert len(rows) == LOAD_JOBS
    assert {row.state for row in rows.values()} == {"succeeded"}
    assert {row.attempt for row in rows.values()} == {1}
    assert all(_only_output(env.service, job_id) == ["out-1"] for job_id in ids)
    latencies.sort()
    p50, p99 = latencies[len(latencies) // 2], latencies[int(len(latencies) * 0.99)]
    print(f"\n{env.service.backend.name}: {LOAD_JOBS} jobs in {elapsed:.1f} s, {len(latencies)} status calls, "
          f"p50 {p50 * 1000:.1f} ms, p99 {p99 * 1000:.1f} ms")
    assert p99 < 5.0  # a blocked event loop or a locked store would show up here


def test_api_restart_keeps_every_record_and_result(env: Env, subject: str) -> None:
    def snapshot() -> dict[str, tuple]:
        records = {}
        for job in env.a.jobs.iterate(limit=100):
            digest = None
            if job.state == "succeeded" and job.kind == "dub":
                digest = hashlib.sha256(env.a.jobs.download(job.id, env.tmp / "r.mp4").read_bytes()).hexdigest()
            records[job.id] = (job.state, job.attempts, job.finished_at, digest)
        return records

    # records this test does not owe to the tests before it: the subject's analysis and a dub of its own
    clip = HELD_OUT[2]
    own = env.a.jobs.wait(env.a.jobs.create(subject, video(clip), transcript(clip)).id, timeout=120)
    assert own.state == "succeeded", own.error
    before = snapshot()
    assert {own.id, env.a.subjects.get(subject).job.id} <= before.keys() and before[own.id][3] is not None
    embedded_workers = [] if env.service.backend.split else env.service.worker_pids()
    env.service.stop_api()
    for pid in embedded_workers:  # they stop with the API
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    env.service.start_api()
    env.service.wait_ready()
    assert snapshot() == before
    assert env.a.subjects.get(subject).ready


def test_insert_batch_puts_every_line_into_one_edit(env: Env, subject: str, tmp_path: Path) -> None:
    """A batch with ``at``: one job, one output of the edit's length with each line in place;
    overlapping lines and a bad person are 422 before anything is stored."""
    from support import joined_edit

    edit = joined_edit([video("bbbm1s"), video("pgbrzn")], tmp_path / "edit.mp4")  # 6 s
    lines = [write_wav(tmp_path / f"{c}.wav", (c,)) for c in HELD_OUT[:2]]
    texts = [transcript(c) for c in HELD_OUT[:2]]
    for options, code in (({"at": [0.5, 2.0]}, "bad_window"), ({"at": [0.5, 3.2], "person": "left"}, "bad_option"),
                          ({"at": [0.5]}, "bad_option")):
        with pytest.raises(ApiError) as refused:
            env.a.batches.create(subject, lines, texts, background=edit, **options)
        assert refused.value.status == 422 and refused.value.code == code, refused.value
    assert "overlaps line 1" in _post(env.service.url, "/v1/batches", [
        ("audio", ("a.wav", lines[0].read_bytes())), ("audio", ("b.wav", lines[1].read_bytes())),
        ("background", ("edit.mp4", edit.read_bytes()))], {"subject_id": subject, "at": ["0.5", "2"]}).text
    batch = env.a.batches.create(subject, lines, texts, background=edit, at=[0.1, 3.1], until=[3.0, 5.9],
                                 person="0")
    assert len(batch.jobs) == 1
    job = env.a.jobs.wait(batch.jobs[0].id, timeout=180)
    assert job.state == "succeeded", job.error
    assert job.options["lines"] == [{"at": 0.1, "until": 3.0}, {"at": 3.1, "until": 5.9}]
    result = env.a.jobs.download(job.id, tmp_path / "fixed.mp4")
    assert probe(result).video.frame_count == probe(edit).video.frame_count
    report = json.loads(env.a.jobs.artifact(job.id, "selection.json", tmp_path / "sel.json").read_text())
    windows = report["insert"]["windows"]
    assert [w["start"] for w in windows] == [0.1, 3.1] and windows[1]["fit"] == "trimmed"
    assert report["insert"]["person"] == "0" and len(report["lines"]) == 2
    assert str(env.service.data_dir) not in json.dumps(report)
    # the edit is uploaded once: a later job reuses the batch job's stored background
    with pytest.raises(ApiError) as unknown:
        env.a.jobs.create(subject, lines[0], texts[0], background_of="job_nope", at=1.0)
    assert unknown.value.status == 404
    again = env.a.jobs.create(subject, lines[0], texts[0], background_of=job.id, at=1.0, person="auto")
    assert again.inputs["background"] == job.inputs["background"] and again.options["at"] == 1.0
    again = env.a.jobs.wait(again.id, timeout=180)
    assert again.state == "succeeded", again.error
    reused = env.a.jobs.download(again.id, tmp_path / "again.mp4")
    assert probe(reused).video.frame_count == probe(edit).video.frame_count
