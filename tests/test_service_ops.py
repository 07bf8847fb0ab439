"""Operating the service in the open (issue 16), without starting a server: webhook targets,
API key hashes and quotas, retention and the disk floor, on a real SQLite store, real sockets
and the real app in-process."""

from __future__ import annotations

import hashlib
import os
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa

from app import webhooks
from app.auth import KeyRing, Quota, key_id, owner_id
from app.errors import ApiError
from app.quotas import RequestRate
from app.records import Job, Subject
from app.settings import ConfigError, Settings
from app.store import QUEUED, SUCCEEDED, Store, idempotency, new_id
from app.validate import parse_webhook_url

_INTERNAL = ("http://127.0.0.1:9/hook", "http://localhost/x", "http://10.1.2.3/", "http://192.168.0.10:8080/",
             "http://172.16.5.4/", "http://169.254.169.254/latest/meta-data/", "http://[::1]/",
             "http://[fe80::1]/", "http://224.0.0.1/", "http://0.0.0.0/", "http://[::ffff:127.0.0.1]/",
             "http://100.64.0.1/")


@pytest.mark.parametrize("url", _INTERNAL)
def test_webhooks_to_internal_addresses_are_refused(url: str) -> None:
    with pytest.raises(ApiError) as refused:
        parse_webhook_url(url, allow_private=False)
    assert refused.value.status == 422 and refused.value.code == "unsafe_webhook"
    assert "REWRITE_WEBHOOK_ALLOW_PRIVATE" in refused.value.message
    assert parse_webhook_url(url, allow_private=True) == url  # the operator's choice, for local use


def test_webhook_checks_and_pins_the_address() -> None:
    assert webhooks.checked_addresses("https://8.8.8.8/hook", allow_private=False) == ["8.8.8.8"]
    with pytest.raises(webhooks.UnsafeTarget, match="does not resolve"):
        webhooks.checked_addresses("http://no-such-host.invalid/hook", allow_private=False)
    with pytest.raises(ApiError, match="http:// or https://"):
        parse_webhook_url("http://example.com:notaport/", allow_private=False)
    assert webhooks._pinned("https://user@hooks.example.com:8443/p?q=1", "93.184.216.34") == (
        "https://93.184.216.34:8443/p?q=1", {"Host": "hooks.example.com:8443"}, {"sni_hostname": "hooks.example.com"})
    assert webhooks._pinned("http://example.com/p", "2001:db8::1")[0] == "http://[2001:db8::1]/p"


class _Receiver(BaseHTTPRequestHandler):
    hits: list[str] = []

    def do_POST(self) -> None:  # noqa: N802 - the http.server API
        self.rfile.read(int(self.headers["Content-Length"]))
        _Receiver.hits.append(self.headers["Host"])
        self.send_response(204)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def _finished_job_with_webhook(store: Store, url: str) -> str:
    now = time.time()
    job_id = new_id("job")
    store.create(owner="o", idempotency_key=None, request_hash="", resource=job_id, new_jobs=[Job(
        id=job_id, owner="o", kind="dub", subject_id="sub_x", state=SUCCEEDED, progress=1.0, created_at=now,
        updated_at=now, attempt=1, webhook_url=url, webhook_state="pending", webhook_next_at=0.0)])
    return job_id


def test_delivery_rechecks_the_target(tmp_path: Path) -> None:
    """A URL accepted earlier (or whose DNS now answers differently) is re-checked at delivery: a
    private target gets no request; with private targets allowed, the receiver gets the delivery
    with its own Host header, on the address that was checked."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Receiver)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://localhost:{server.server_port}/hook"
    try:
        for allow, expected in ((False, "pending"), (True, "delivered")):
            settings = Settings(data_dir=tmp_path, webhook_allow_private=allow, webhook_secret="s")
            store = Store(settings.store_url)
            store.create_schema()
            job_id = _finished_job_with_webhook(store, url)
            with httpx.Client() as client:
                webhooks.deliver(settings, store, store.get_job(None, job_id), client)
            row = store.get_job(None, job_id)
            assert row.webhook_state == expected, row.webhook_error
            if not allow:
                assert "loopback" in row.webhook_error and not _Receiver.hits
        assert _Receiver.hits == [f"localhost:{server.server_port}"]
    finally:
        server.shutdown()


def test_keys_file_holds_hashes_and_quotas(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    digest = hashlib.sha256(b"team-a-key").hexdigest()
    keys.write_text(f"# team a, by hash\nsha256:{digest} running=2 queued=5 rpm=3 stored_mb=40\nplain-key\n")
    ring = KeyRing(Settings(data_dir=tmp_path, api_keys_file=keys, quota_queued=7))
    owner = ring.owner("Bearer team-a-key")
    assert owner == owner_id("team-a-key") and key_id(owner) == owner[:8]
    assert ring.quota(owner) == Quota(running=2, queued=5, requests_per_minute=3, stored_mb=40)
    assert ring.quota(ring.owner("Bearer plain-key")) == Quota(queued=7)  # the service defaults
    with pytest.raises(ApiError):
        ring.owner(f"Bearer sha256:{digest}")  # the hash is not a key
    for bad in (f"sha256:{digest[:-1]}", "key speed=9", "key running=-1"):
        keys.write_text(bad + "\n")
        os.utime(keys, (time.time() + 5, time.time() + 5))
        with pytest.raises(ConfigError):
            KeyRing(Settings(data_dir=tmp_path, api_keys_file=keys))


def test_request_rate_quota_answers_429_with_retry_after() -> None:
    rate = RequestRate(window_seconds=0.5)
    quota = Quota(requests_per_minute=3)
    for _ in range(3):
        rate.check("o", quota)
    with pytest.raises(ApiError) as limited:
        rate.check("o", quota)
    assert limited.value.status == 429 and int(limited.value.headers["Retry-After"]) >= 1
    rate.check("other", quota)  # per key
    time.sleep(0.6)
    rate.check("o", quota)  # the window moved on


def test_running_quota_holds_jobs_back_until_one_ends(tmp_path: Path) -> None:
    store = Store(Settings(data_dir=tmp_path).store_url)
    store.create_schema()
    first, second = (_queued_job(store, "o") for _ in range(2))
    other = _queued_job(store, "p")
    one_each = lambda owner: 1  # noqa: E731
    assert store.claim(first, "w1", 30, running_limit=one_each).attempt == 1
    assert store.claim(second, "w2", 30, running_limit=one_each) is None  # held back, still queued
    assert store.get_job(None, second).state == QUEUED
    assert store.claim(other, "w2", 30, running_limit=one_each) is not None  # another key is not held back
    assert store.finish(first, 1, SUCCEEDED)
    assert store.claim(second, "w2", 30, running_limit=one_each).attempt == 1


def _queued_job(store: Store, owner: str) -> str:
    now = time.time()
    job_id = new_id("job")
    store.create(owner=owner, idempotency_key=None, request_hash="", resource=job_id, new_jobs=[Job(
        id=job_id, owner=owner, kind="dub", subject_id="sub_x", state=QUEUED, created_at=now, enqueued_at=now,
        updated_at=now)])
    return job_id


def test_queued_quota_refuses_new_jobs_with_429(tmp_path: Path) -> None:
    """The real app in-process, on SQLite: a key with ``queued=1`` gets its first subject, then 429."""
    from fastapi.testclient import TestClient

    from app.api import create_app
    from test_service_harness import video

    settings = Settings(data_dir=tmp_path, api_keys="k queued=1,other")
    clip = video("bgwb7a").read_bytes()
    with TestClient(create_app(settings)) as client:
        post = lambda key: client.post("/v1/subjects", headers={"Authorization": f"Bearer {key}"},  # noqa: E731
                                       files=[("video", ("take.mp4", clip))])
        assert post("k").status_code == 202
        refused = post("k")
        assert refused.status_code == 429 and refused.json()["error"]["code"] == "quota_queued"
        assert refused.headers["Retry-After"] == "30"
        assert post("other").status_code == 202
    assert len(list((tmp_path / "jobs").iterdir())) == 2 and not any((tmp_path / "uploads").iterdir())


def _ended_dub(store: Store, owner: str, finished_at: float, data_dir: Path, kind: str = "dub") -> str:
    job_id = new_id("job")
    output = data_dir / "jobs" / job_id / "out-1"
    output.mkdir(parents=True)
    (output / "result.mp4").write_bytes(b"mp4")
    (data_dir / "jobs" / job_id / "input").mkdir()
    store.create(owner=owner, idempotency_key=None, request_hash="", resource=job_id, new_jobs=[Job(
        id=job_id, owner=owner, kind=kind, subject_id="sub_x", state=SUCCEEDED, progress=1.0, created_at=finished_at,
        started_at=finished_at, finished_at=finished_at, updated_at=finished_at, attempt=1,
        output_dir=f"jobs/{job_id}/out-1")])
    return job_id


def test_retention_deletes_old_results_in_batches_and_answers_410(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.api import create_app
    from app.worker import Worker

    settings = Settings(data_dir=tmp_path, api_keys="k", retention="60s")
    app = create_app(settings)
    store, owner = Store(settings.store_url), owner_id("k")
    old = _ended_dub(store, owner, time.time() - 120, tmp_path)
    fresh = _ended_dub(store, owner, time.time() - 10, tmp_path)
    analysis = _ended_dub(store, owner, time.time() - 120, tmp_path, kind="subject")  # subjects stay
    store.create(owner=owner, idempotency_key="old-key", request_hash="h", resource=old)
    with store.write() as conn:
        conn.execute(sa.update(idempotency).values(created_at=time.time() - 120))
    Worker(settings).expire()
    assert not (tmp_path / "jobs" / old).exists()
    assert (tmp_path / "jobs" / fresh / "out-1" / "result.mp4").exists() and (tmp_path / "jobs" / analysis).exists()
    assert store.find_idempotent(owner, "old-key") is None
    with TestClient(app) as client:
        auth = {"Authorization": "Bearer k"}
        gone = client.get(f"/v1/jobs/{old}/result", headers=auth)
        assert gone.status_code == 410 and "REWRITE_RETENTION" in gone.json()["error"]["message"]
        view = client.get(f"/v1/jobs/{old}", headers=auth).json()
        assert view["expired"] and view["result_url"] is None
        kept = client.get(f"/v1/jobs/{fresh}", headers=auth).json()
        assert not kept["expired"] and kept["expires_at"] is not None
        assert client.get(f"/v1/jobs/{fresh}/result", headers=auth).content == b"mp4"
        assert "rewrite_data_dir_free_bytes" in client.get("/metrics").text


def test_answers_say_how_long_the_app_took(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.api import create_app

    with TestClient(create_app(Settings(data_dir=tmp_path, api_keys="k"))) as client:
        for path, status in (("/healthz", 200), ("/v1/jobs/job_missing", 404), ("/v1/jobs", 401)):
            start = time.perf_counter()
            answer = client.get(path, headers={"Authorization": "Bearer k"} if status != 401 else {})
            elapsed_ms = 1000 * (time.perf_counter() - start)
            name, _, duration = answer.headers["server-timing"].partition(";dur=")
            assert answer.status_code == status and name == "app" and 0 < float(duration) <= elapsed_ms


def test_disk_floor_refuses_uploads_with_507_and_fails_readiness(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.api import create_app

    settings = Settings(data_dir=tmp_path, api_keys="k", min_free_mb=1e12)  # more than any disk has
    with TestClient(create_app(settings)) as client:
        refused = client.post("/v1/subjects", headers={"Authorization": "Bearer k"},
                              files=[("video", ("take.mp4", b"x" * 1000))])
        assert refused.status_code == 507 and refused.json()["error"]["code"] == "insufficient_storage"
        ready = client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["down"] == ["disk"]
    assert not any((tmp_path / "uploads").iterdir())


def test_schema_gains_new_columns_on_an_old_store(tmp_path: Path) -> None:
    url = Settings(data_dir=tmp_path).store_url
    engine = sa.create_engine(url)
    with engine.begin() as conn:  # a jobs table from before retention
        conn.exec_driver_sql("CREATE TABLE jobs (id VARCHAR(32) PRIMARY KEY, owner VARCHAR(32))")
    Store(url).create_schema()
    assert "expired_at" in {c["name"] for c in sa.inspect(engine).get_columns("jobs")}


def test_transcripts_no_one_could_speak_are_refused() -> None:
    from app.validate import check_transcript

    check_transcript("bin blue at f two now", 3.0, "line.wav")  # a GRID sentence
    check_transcript(None, 3.0, "line.wav")
    for text in ("a" * 20_000, "bin blue " * 100):  # a 20,000-letter word (found by the fuzz); 900 chars in 3 s
        with pytest.raises(ApiError) as refused:
            check_transcript(text, 3.0, "line.wav")
        assert refused.value.status == 422 and refused.value.code == "bad_transcript"


def test_stored_bytes_quota_counts_uploads_and_results_and_answers_413(tmp_path: Path) -> None:
    """The real app in-process, on SQLite: a key with ``stored_mb=1`` keeps four 200 KB takes; two
    more are refused with 413 and nothing is kept; a result counts too; deleting the subject frees
    its bytes. Another key (the ``REWRITE_QUOTA_STORED_MB`` default, none) is not affected."""
    from fastapi.testclient import TestClient

    from app.api import create_app
    from test_service_harness import video

    settings = Settings(data_dir=tmp_path, api_keys="k stored_mb=1,other")
    clip = video("bgwb7a").read_bytes()
    store, owner = Store(settings.store_url), owner_id("k")
    with TestClient(create_app(settings)) as client:
        post = lambda key, n: client.post("/v1/subjects", headers={"Authorization": f"Bearer {key}"},  # noqa: E731
                                          files=[("video", (f"take{i}.mp4", clip)) for i in range(n)])
        accepted = post("k", 4)
        assert accepted.status_code == 202
        assert store.stored_bytes(owner) == 4 * len(clip)
        refused = post("k", 2)
        assert refused.status_code == 413 and refused.json()["error"]["code"] == "quota_storage"
        assert "1 MB" in refused.json()["error"]["message"]
        assert post("other", 2).status_code == 202
        subject = accepted.json()
        job_id = subject["job"]["id"]
        assert store.claim(job_id, "w1", 30).attempt == 1
        assert store.finish(job_id, 1, SUCCEEDED, result_bytes=100_000)
        assert store.stored_bytes(owner) == 4 * len(clip) + 100_000
        assert post("k", 1).status_code == 413  # the result now counts: 904 KB + 201 KB > 1 MB
        assert client.delete(f"/v1/subjects/{subject['id']}", headers={"Authorization": "Bearer k"}).status_code == 204
        assert store.stored_bytes(owner) == 0 and post("k", 1).status_code == 202
    assert not any((tmp_path / "uploads").iterdir())


def _failed_dub(tmp_path: Path, subject_source: Path | None, audio: bytes, inputs: dict) -> Job:
    """Run one dub job through a real worker, in-process, on the subject copied from
    ``subject_source`` (an empty directory when None) and a WAV file of ``audio``'s samples."""
    import shutil
    import wave

    from app.worker import Worker

    settings = Settings(data_dir=tmp_path / "data", api_keys="k")
    settings.data_dir.mkdir()
    store, owner, now = Store(settings.store_url), owner_id("k"), time.time()
    store.create_schema()
    subject_dir = settings.data_dir / "jobs" / "job_s" / "out-1" / "subject"
    if subject_source is None:
        subject_dir.mkdir(parents=True)
    else:
        shutil.copytree(subject_source, subject_dir)
    subject = Subject(id="sub_s", owner=owner, name="s", job_id="job_s", created_at=now, videos=[],
                      path="jobs/job_s/out-1/subject")
    job = Job(id=new_id("job"), owner=owner, kind="dub", subject_id="sub_s", state=QUEUED, created_at=now,
              enqueued_at=now, updated_at=now, inputs=inputs)
    folder = settings.data_dir / "jobs" / job.id / "input"
    folder.mkdir(parents=True)
    with wave.open(str(folder / "audio.wav"), "wb") as handle:
        handle.setnchannels(1), handle.setsampwidth(2), handle.setframerate(16000)
        handle.writeframes(audio)
    store.create(owner=owner, idempotency_key=None, request_hash="", resource=job.id, subject=subject, new_jobs=[job])
    cwd = os.getcwd()
    Worker(settings).run_job(job.id)
    assert os.getcwd() == cwd
    ended = store.get_job(owner, job.id)
    assert str(tmp_path) not in ended.error_message
    return ended


def test_a_failed_run_names_no_data_dir_path(tmp_path: Path) -> None:
    """The worker runs the pipeline in the job's directory on relative paths, so an error the
    library raises about an input (here: a subject directory without a manifest) names it
    relative to the job, never by the data dir's absolute path."""
    ended = _failed_dub(tmp_path, None, os.urandom(32000), {})
    assert (ended.state, ended.error_code) == ("failed", "bad_subject"), ended.error_message
    assert ended.error_message.startswith("../job_s/out-1/subject: not a subject directory")


def test_a_failed_run_names_the_file_the_client_uploaded(sample_subject_dir: Path, tmp_path: Path) -> None:
    """An error about an input names the server's copy and, beside it, the client's own file name."""
    ended = _failed_dub(tmp_path, sample_subject_dir, b"", {"audio": {"filename": "take 3.wav"}})
    assert ended.state == "failed" and ended.error_code != "internal", ended.error_message
    assert "input/audio.wav ('take 3.wav')" in ended.error_message, ended.error_message
