"""Dependency outages in the scale-out mode, on private Redis and PostgreSQL servers
(``tests/service_outages.py``): a killed worker's job is taken over within the worker timeout,
not the lease; while the queue or the store is down the API answers 503 with ``Retry-After``
(or 202 when the job is safely recorded), creates nothing when it answers an error, and
``/readyz`` names what is down without its address; everything recovers by itself.
``bench/service_outages.py`` measures the same on batches of real jobs."""

from __future__ import annotations

import os
import shutil
import signal
import time
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa

from app.store import jobs
from service_outages import private_servers
from support import wait_for
from test_service_harness import KEY_A, SUBJECT_CLIPS, Service, transcript, video

AUTH = {"Authorization": f"Bearer {KEY_A}"}
# The lease is long on purpose: a takeover within seconds must come from the worker heartbeat.
SETTINGS = {"REWRITE_LEASE_SECONDS": "60", "REWRITE_WORKER_TIMEOUT_SECONDS": "2", "REWRITE_WARM_UP": "0"}


def _create_subject(http: httpx.Client, url: str) -> httpx.Response:
    clip = SUBJECT_CLIPS[0]
    return http.post(f"{url}/v1/subjects", headers=AUTH, files=[("video", (f"{clip}.mp4", video(clip).read_bytes()))],
                     data={"transcript": transcript(clip).read_text()})


def _job(http: httpx.Client, url: str, job_id: str) -> dict:
    response = http.get(f"{url}/v1/jobs/{job_id}", headers=AUTH)
    assert response.status_code == 200, response.text
    return response.json()


def test_outages_answer_503_create_nothing_and_recover(tmp_path: Path) -> None:
    with private_servers() as servers:
        backend = servers.backend()
        backend.env.update(SETTINGS)
        service = Service(backend, tmp_path / "data", workers=2)
        http = httpx.Client(timeout=30)
        try:
            service.start()
            url = service.url
            # a killed worker: its job is running again on the other worker within seconds
            first = _create_subject(http, url).json()["job"]["id"]
            running = wait_for(lambda: (row := _job(http, url, first))["state"] == "running" and row, 120,
                                "the subject job runs")
            killed_at = time.monotonic()
            with service.store().read() as conn:
                worker = conn.execute(sa.select(jobs.c.worker).where(jobs.c.id == first)).scalar_one()
            os.kill(int(worker.split(":")[1]), signal.SIGKILL)
            wait_for(lambda: (row := _job(http, url, first))["attempts"] == 2 and row["state"] == "running", 20,
                      "the job is taken over")
            takeover = time.monotonic() - killed_at
            assert takeover < 10, takeover  # the lease (60 s) would take a minute
            assert running["attempts"] == 1
            http.post(f"{url}/v1/jobs/{first}/cancel", headers=AUTH)

            # the queue is down: reads work, a new job is recorded (202) and queued once Redis is back
            servers.stop_redis()
            ready = http.get(f"{url}/readyz")
            assert ready.status_code == 503 and ready.json()["down"] == ["queue"], ready.text
            assert str(servers.redis_port) not in ready.text and "127.0.0.1" not in ready.text
            assert _job(http, url, first)["state"] in ("running", "canceled")
            during = _create_subject(http, url)
            assert during.status_code == 202, during.text
            servers.start_redis()
            second = during.json()["job"]["id"]
            wait_for(lambda: _job(http, url, second)["state"] == "running", 60, "the job recorded during the outage runs")
            http.post(f"{url}/v1/jobs/{second}/cancel", headers=AUTH)

            # the store is down: 503 with Retry-After, fast, and nothing created
            with service.store().read() as conn:
                before = conn.execute(sa.select(sa.func.count()).select_from(jobs)).scalar_one()
            servers.stop_postgres()
            started = time.monotonic()
            down = http.get(f"{url}/v1/jobs/{first}", headers=AUTH)
            assert down.status_code == 503 and down.headers["Retry-After"], down.text
            assert "job store" in down.json()["error"]["message"]
            assert _create_subject(http, url).status_code == 503
            ready = http.get(f"{url}/readyz")
            assert ready.status_code == 503 and ready.json()["down"] == ["store"]
            assert str(servers.pg_port) not in ready.text and "127.0.0.1" not in ready.text
            assert time.monotonic() - started < 20
            servers.start_postgres()
            wait_for(lambda: http.get(f"{url}/v1/jobs/{first}", headers=AUTH).status_code == 200, 30, "the API recovers")
            with service.store().read() as conn:
                assert conn.execute(sa.select(sa.func.count()).select_from(jobs)).scalar_one() == before

            # every connection cut: the next requests reconnect
            assert servers.terminate_connections() > 0
            assert [http.get(f"{url}/v1/jobs/{first}", headers=AUTH).status_code for _ in range(3)] == [200] * 3
            wait_for(lambda: http.get(f"{url}/readyz").json().get("workers") == 1, 30, "the live worker checks in")
        finally:
            http.close()
            service.stop()


def test_full_disk_fails_the_job_cleanly_and_the_worker_goes_on(tmp_path: Path) -> None:
    """The data dir on a real 48 MB tmpfs, filled up to just past the upload: the subject job fails
    with ``disk_full``, keeps no partial output, and the same worker builds the next subject once
    the space is back. Skipped where mounting is not permitted (not root, or no CAP_SYS_ADMIN)."""
    import subprocess

    from test_service_harness import backend

    data = tmp_path / "data"
    data.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48m", "tmpfs", str(data)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    http = httpx.Client(timeout=30)
    try:
        with backend("redis+postgres") as chosen:  # the store and queue elsewhere: only the data dir fills
            chosen.env.update({"REWRITE_WARM_UP": "0", "REWRITE_MIN_FREE_MB": "0"})
            service = Service(chosen, data, workers=1)
            try:
                service.start()
                upload = video(SUBJECT_CLIPS[0]).stat().st_size
                ballast = data / "ballast"
                ballast.write_bytes(b"\0" * (shutil.disk_usage(data).free - upload - 300_000))
                full = _create_subject(http, service.url)
                assert full.status_code == 202, full.text
                job_id = full.json()["job"]["id"]
                ended = wait_for(lambda: (row := _job(http, service.url, job_id))["state"] in ("failed", "succeeded")
                                  and row, 60, "the job on the full disk ends")
                assert ended["state"] == "failed" and ended["error"]["code"] == "disk_full", ended
                assert "disk space" in ended["error"]["message"]
                assert sorted(p.name for p in (data / "jobs" / job_id).iterdir()) == ["input"]  # no partial output
                ballast.unlink()
                again = _create_subject(http, service.url).json()["job"]["id"]
                done = wait_for(lambda: (row := _job(http, service.url, again))["state"] in ("failed", "succeeded")
                                 and row, 120, "the next job ends")
                assert done["state"] == "succeeded", done
                assert len(service.worker_pids()) == 1
            finally:
                service.stop()
    finally:
        http.close()
        subprocess.run(["umount", "-l", str(data)], check=False)
